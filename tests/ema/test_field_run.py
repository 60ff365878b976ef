"""The whole automatic EMA on the footbridge in field conditions, through the CLI."""

import json
import subprocess
import sys
from pathlib import Path

import h5py
import pytest

DATA = Path(__file__).parent.parent / "data"


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("field")
    p = subprocess.run([sys.executable, "-m", "hydromodal.cli", "ema", "run", "--structure",
                        str(DATA / "structure-footbridge-faults.toml"), "--out", str(out),
                        "--json", "--quiet"], capture_output=True, text=True, timeout=1800)
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout), out


@pytest.mark.slow
def test_every_fault_is_named_and_nothing_else(run):
    js, out = run
    flags = {(f["kind"], f["subject"]) for f in js["field"]["flags"]}
    for want in [("sensor-polarity", "A2"), ("sensor-clipped", "A3"), ("sensor-hum", "B1"),
                 ("sensor-dead", "B3"), ("amplitude-dependent", "mode 1")]:
        assert want in flags
    # the drift (-1.5 %/h) is seen, the linear modes are not called amplitude-dependent
    assert any(k == "drift" for k, _ in flags)
    assert not {s for k, s in flags if k == "amplitude-dependent"} - {"mode 1"}
    assert not {s for k, s in flags if k.startswith("sensor-")} - {"A2", "A3", "B1", "B3"}
    assert set(js["field"]["excluded_sensors"]) == {"A3", "B3"}
    assert len(js["modes"]) == 4
    with h5py.File(out / "ema.h5") as f:
        stored = json.loads(f.attrs["field_checks"])
    assert stored["flags"] == js["field"]["flags"]
    assert "## Field checks" in (out / "report.md").read_text()


@pytest.mark.slow
def test_the_modes_are_found_within_their_intervals(run):
    js, _ = run
    rows = sorted(js["modes"], key=lambda r: r["frequency_hz"])
    for r, f_true in zip(rows[1:], (3.40, 6.90, 8.70), strict=True):
        # linear modes: the truth drifts by -1.5 %/h; over the survey (20 s at rest, then
        # 402 s of multisine) its mean is the value at 221 s
        f_mean = f_true * (1 - 0.015 * 221 / 3600)
        assert abs(r["frequency_hz"] - f_mean) <= 3 * r["frequency_std_hz"]
