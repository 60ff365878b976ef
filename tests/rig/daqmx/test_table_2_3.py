"""The Table 2.3 plan on the DAQmx path (fake driver, twin behind it), direct and outer
loop: every mode within 0.05 % main-harmonic error and the results of ``--rig sim``
within 0.01 % (slow: three whole runs of 91 s of controller time)."""

import json

import pytest

from hydromodal.cli.main import main


def _run(capsys, *extra):
    assert main(["modal", "run", "--quiet", "--json", *extra]) == 0
    return json.loads(capsys.readouterr().out)


@pytest.fixture(scope="module")
def sim_modes():
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["modal", "run", "--quiet", "--json"]) == 0
    return json.loads(buf.getvalue())["modes"]


@pytest.mark.parametrize("topology", ["direct", "outer"])
def test_table_2_3_on_the_daqmx_path(capsys, sim_modes, topology):
    out = _run(capsys, "--rig", "daqmx-twin", "--topology", topology)
    assert out["trips"] == [] and out["rig"]["kind"] == "daqmx-twin"
    modes = out["modes"]
    assert len(modes) == len(sim_modes) == 17
    for m, s in zip(modes, sim_modes, strict=True):
        assert m["status"] == "ok"
        assert abs(m["main_harmonic_error_pct"]) < 0.05
        rel = abs(m["achieved_amplitude_mm"] - s["achieved_amplitude_mm"]) \
            / s["achieved_amplitude_mm"] * 100
        assert rel < 0.01, (m["mode"], rel)
        if topology == "direct":  # the same samples as the twin: the same results
            assert m["main_harmonic_error_pct"] == pytest.approx(
                s["main_harmonic_error_pct"], abs=1e-9)
    if topology == "direct":
        assert out["rig"]["late_samples"] == 0
