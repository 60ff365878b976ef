import json
import math
from pathlib import Path

import numpy as np
import pytest

from hydromodal.analysis.frf import fourier_coefficient
from hydromodal.cli import main
from hydromodal.config import load_config
from hydromodal.control.params import Signal
from hydromodal.errors import ConfigError
from hydromodal.plant.structure import load_structure
from hydromodal.rig.base import N_RECORD
from hydromodal.rig.simulated import SimulatedRig
from hydromodal.runtime.controller import Controller


def test_default_structure_is_a_footbridge():
    st = load_structure()
    f = [m.frequency_hz for m in st.modes]
    assert len(f) >= 3 and all(1 <= v <= 10 for v in f)
    assert all(0.005 <= m.damping_ratio <= 0.03 for m in st.modes)
    assert all(1e4 <= m.modal_mass_kg <= 1e5 for m in st.modes)
    assert st.shape_matrix().shape == (6, 4)


@pytest.mark.parametrize(("text", "needle"), [
    ("name='x'\n", "exciter_point"),
    ("exciter_point='X'\n[[sensor]]\nname='S'\n", "[[mode]]"),
    ("exciter_point='X'\n[[sensor]]\nname='S'\n[[mode]]\nfrequency_hz=2\ndamping_ratio=0.6\n"
     "modal_mass_kg=1\nshape={X=1,S=1}\n", "damping_ratio"),
    ("exciter_point='X'\n[[sensor]]\nname='S'\n[[mode]]\nfrequency_hz=2\ndamping_ratio=0.01\n"
     "modal_mass_kg=1\nshape={X=1}\n", "shape lacks S"),
])
def test_bad_structure_files_refused(tmp_path, text, needle):
    p = tmp_path / "s.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=needle.replace("[", r"\[").replace("]", r"\]")):
        load_structure(p)


def test_coupled_twin_reproduces_the_structure_accelerance():
    """Reaction-mass exciter on the footbridge: measured FRF = modal model at 1.85 Hz."""
    cfg = load_config("450kg")
    st = load_structure()
    ctl = Controller(cfg, rig=SimulatedRig(cfg, structure=st))
    ctl.advance(0.05)
    ctl.start_motion()
    ctl.advance(0.1)
    f = 2.6
    ctl.set_signal(Signal("sine", 0.015, f))
    ctl.start_signal()
    ctl.advance(40.0)
    ctl.start_capture()
    ctl.advance(10.0)
    d = ctl.stop_capture()
    force = fourier_coefficient(d[N_RECORD], 5000.0, f)
    h = np.array([fourier_coefficient(d[N_RECORD + 1 + k], 5000.0, f) / force
                  for k in range(6)])
    np.testing.assert_allclose(h, st.accelerance([f])[:, 0], rtol=0.01)
    # the force is the reaction of the moving mass: |F| ~ M w^2 x
    x = abs(fourier_coefficient(d[1], 5000.0, f))
    assert abs(force) == pytest.approx(459.0 * (2 * math.pi * f) ** 2 * x, rel=0.15)


def test_ema_run_finds_every_mode(capsys, tmp_path):
    out = tmp_path / "ema"
    code = main(["ema", "run", "--out", str(out), "--json", "--quiet"])
    d = json.loads(capsys.readouterr().out)
    assert code == 0 and d["trips"] == []
    st = load_structure()
    assert len(d["modes"]) == len(st.modes)
    for m in d["modes"]:
        assert abs(m["frequency_error_pct"]) <= 0.2
        assert abs(m["damping_error_pct"]) <= 5.0
        assert m["mac_vs_truth"] >= 0.98
        assert m["confidence"] == "high"
        assert abs(m["dwell_phase_deg"] + 90.0) < 15.0  # phase resonance, single exciter
        # the LSCF (sdypy-EMA) cross-check on the uniform multisine grid agrees
        assert m["lscf_frequency_hz"] == pytest.approx(m["frequency_hz"], rel=0.01)
    assert d["unexplained"] == []
    # the budget: the footbridge in <= 15 minutes of rig time
    assert d["survey_rig_time_s"] <= 900
    off = np.array(d["mac_matrix"]) - np.eye(len(d["modes"]))
    assert np.max(np.abs(off)) < 0.1
    # the dwells run uncompensated (docs/model-notes.md §26): the plan's amplitude
    # within 20 %, the phase-resonance check passed, the refined frequency agrees
    assert all(x["status"] == "ok" and abs(x["main_harmonic_error_pct"]) <= 20.0
               for x in d["dwells"])
    for m in d["modes"]:
        assert m["dwell_status"] == "ok", m["dwell_reason"]
        if m["refined_frequency_hz"] is not None:
            assert m["refined_frequency_hz"] == pytest.approx(m["frequency_hz"], rel=5e-4)
        assert m["mpd_deg"] < 1.0  # proportional damping: normal modes
    # issue 19: dwells settled from the identified poles (261 s of dwells before)
    dwell_s = sum(s["rig_time_s"] for s in d["stages"] if s["stage"] == "dwells")
    assert dwell_s <= 90.0
    for name in ("report.md", "frf.png", "mode-shapes.png", "frf.csv", "stabilisation.png",
                 "dwell-plan.txt", "dwells.h5", "ema.h5", "ema.uff"):
        assert (out / name).stat().st_size > 100
    from hydromodal.runtime.run_reader import read_run

    run = read_run(out / "dwells.h5")
    assert len(run["modes"]) == 4 and run["samples"] > 100_000
    # the whole survey is in ema.h5: identify again from the file alone, same modes
    code = main(["ema", "identify", str(out), "--json"])
    again = json.loads(capsys.readouterr().out)
    assert code == 0 and len(again["modes"]) == 4
    for a, b in zip(again["modes"], d["modes"], strict=True):
        assert a["frequency_hz"] == pytest.approx(b["frequency_hz"], rel=1e-6)
        assert a["damping_ratio"] == pytest.approx(b["damping_pct"] / 100, rel=1e-4)
    # ... and from the UFF export alone (no noise in it: estimated), issue 19
    code = main(["ema", "identify", str(out / "ema.uff"), "--json"])
    uff = json.loads(capsys.readouterr().out)
    assert code == 0 and uff["source"] == "uff" and len(uff["modes"]) == 4
    for a, b in zip(uff["modes"], d["modes"], strict=True):
        assert a["frequency_hz"] == pytest.approx(b["frequency_hz"], rel=1e-4)
        assert a["damping_ratio"] == pytest.approx(b["damping_pct"] / 100, rel=0.01)
    import h5py

    with h5py.File(out / "ema.h5", "r") as f:
        raw = f["raw/force"]
        assert raw.attrs["rate_hz"] == 200.0
        # the whole test is there: survey, refinements and dwells, at 200 Hz
        assert raw.shape[0] / 200.0 == pytest.approx(d["simulated_s"], abs=2.0)
    # a second run into the same folder is refused without --overwrite
    assert main(["ema", "run", "--out", str(out), "--quiet"]) == 2
    assert "--overwrite" in capsys.readouterr().err


def test_mode_just_outside_the_range_is_named_in_report_json_and_file(capsys, tmp_path):
    """Issue 19: a 0.92 Hz lateral mode below the 1-10 Hz range appeared only inside
    ema.h5 (as a residual pole); the report and --json now name it."""
    out = tmp_path / "ema"
    st = Path(__file__).resolve().parents[1] / "data" / "structure-footbridge-lateral.toml"
    code = main(["ema", "run", "--structure", str(st), "--survey", "multisine",
                 "--no-dwell", "--out", str(out), "--json", "--quiet"])
    d = json.loads(capsys.readouterr().out)
    assert code == 0
    assert [round(m["frequency_hz"], 2) for m in d["modes"]] == [1.85, 3.4, 6.9, 8.7]
    (o,) = d["outside_range"]
    assert o["frequency_hz"] == pytest.approx(0.92, rel=2e-3)
    assert o["damping_pct"] == pytest.approx(0.43, rel=0.05)
    report = (out / "report.md").read_text()
    assert "a mode at 0.92 Hz" in report and "lies outside the range" in report
    assert "widen it to identify it" in report
    import h5py

    with h5py.File(out / "ema.h5", "r") as f:
        fit = json.loads(f.attrs["fit"])
    assert [round(p["frequency_hz"], 2) for p in fit["outside_range_modes"]] == [0.92]
    # and the text output says so too
    code = main(["ema", "identify", str(out)])
    assert code == 0 and "a mode at 0.92 Hz" in capsys.readouterr().out


def test_dwell_budget_leaves_costly_dwells_out_and_names_them(capsys, tmp_path):
    """Issue 19: dwells only within their budget (a share of the test before them); a
    mode left out says so, with its cost, in --json and the report."""
    with pytest.raises(SystemExit) as exc:  # argparse: usage line and exit 2
        main(["ema", "run", "--dwell-budget", "-1", "--out", str(tmp_path / "x")])
    assert exc.value.code == 2 and "--dwell-budget" in capsys.readouterr().err
    out = tmp_path / "ema"
    code = main(["ema", "run", "--out", str(out), "--json", "--quiet",
                 "--dwell-budget", "0.01"])
    d = json.loads(capsys.readouterr().out)
    assert code == 0 and len(d["modes"]) == 4
    for m in d["modes"]:  # 0.01 x ~420 s: no dwell of the footbridge fits in 4 s
        assert m["dwell_status"] == "skipped"
        assert "--dwell-budget" in m["dwell_reason"] and "≈" in m["dwell_reason"]
    dwell_s = sum(s["rig_time_s"] for s in d["stages"] if s["stage"] == "dwells")
    assert dwell_s < 1.0
    assert "Modes not dwelled" in (out / "report.md").read_text()
