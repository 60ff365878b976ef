"""``hydromodal ema run`` on a structure of several exciter points: the multi-input test
(issue 22, docs/model-notes.md §45)."""

import json
from pathlib import Path

import pytest

from hydromodal.cli import main
from hydromodal.plant.structure import default_structure_path

TWO_X = default_structure_path().with_name("structure-footbridge-2x.toml")
DRIVING = Path(__file__).parents[1] / "ema" / "data" / "structure-footbridge-2x-driving.toml"


@pytest.mark.parametrize(("extra", "needle"), [
    (["--survey", "stepped"], "--survey stepped"),
    (["--rig", "daqmx"], "needs one with [daqmx.exciters]"),  # no group map
    (["--mimo-periods", "1"], "--mimo-periods 1"),
    (["--linearity-budget", "0.5"], "--linearity-budget"),
    (["--dwell-budget", "0.5", "--max-survey", "900"], "--max-survey, --dwell-budget"),
    (["--range", "1:1.1"], "survey lines"),
])
def test_bad_input_refused_before_any_output(capsys, tmp_path, extra, needle):
    out = tmp_path / "o"
    code = main(["ema", "run", "--structure", str(TWO_X), "--out", str(out), "--quiet",
                 *extra])
    err = capsys.readouterr().err
    assert code == 2 and needle in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
    assert not out.exists()


@pytest.mark.slow
def test_ema_run_with_two_exciters_json_report_and_file(capsys, tmp_path):
    out = tmp_path / "ema"
    # 0.05 Hz lines: 40 s periods, a short test (the modes' sigma is what suffers)
    code = main(["ema", "run", "--structure", str(DRIVING), "--line-spacing", "0.05",
                 "--out", str(out), "--json", "--quiet"])
    d = json.loads(capsys.readouterr().out)
    assert code == 0 and d["trips"] == [] and d["exciters"] == ["X", "XB"]
    assert [m["true_mode"] for m in d["modes"]] == ["bending 1", "torsion 1", "bending 2",
                                                     "torsion 2"]
    for m in d["modes"]:
        assert abs(m["frequency_error_pct"]) < 0.1
        assert abs(m["damping_error_pct"]) < 5.0
        assert m["mac_vs_truth"] > 0.999
        assert set(m["participation"]) == {"X", "XB"}
        assert set(m["shape"]) == {"A1", "A2", "A3", "B1", "B2", "B3", "AX", "BX"}
    assert d["survey"]["design"] == "hadamard" and d["survey"]["blocks"] == 2
    assert d["survey"]["condition_max"] < 10
    rec = d["checks"]["reciprocity"]
    assert len(rec) == 4 and all(c["ok"] and c["relative_difference"] < 0.02 for c in rec)
    assert [c["exciter"] for c in d["checks"]["driving_point"]] == ["X", "XB"]
    assert [dw["status"] for dw in d["dwells"]] == ["ok"] * 4
    assert min(dw["mif"] for dw in d["dwells"]) >= 0.95
    for name in ("report.md", "cmif.png", "ema.h5"):
        assert (out / name).stat().st_size > 100
    text = (out / "report.md").read_text()
    assert "| L X | L XB |" in text and "reciprocity" in text
    assert "## Appropriated dwells" in text and "| F X | F XB |" in text
    # the first exciter's column is identified again as a one-reference survey
    code = main(["ema", "identify", str(out), "--json"])
    again = json.loads(capsys.readouterr().out)
    assert code == 0 and len(again["modes"]) >= 3
    # a second run into the same folder is refused without --overwrite
    assert main(["ema", "run", "--structure", str(DRIVING), "--out", str(out),
                 "--quiet"]) == 2
    assert "--overwrite" in capsys.readouterr().err
