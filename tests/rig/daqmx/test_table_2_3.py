"""The Table 2.3 plan on the DAQmx path (fake driver, twin behind it), direct and outer
loop: every mode within 0.05 % main-harmonic error and the results of ``--rig sim``
within 0.01 % (slow: three whole runs of 91 s of controller time)."""

import json

import pytest

from hydromodal.cli.main import main


def _run(capsys, *extra):
    assert main(["modal", "run", "--quiet", "--json", *extra]) == 0
    return json.loads(capsys.readouterr().out)


def _config(topology):
    """The outer loop's cDAQ runs at 5120 S/s (NI 9234: 51.2 kS/s / n): its example."""
    from hydromodal.rig.daqmx import EXAMPLE_MAPS

    return ["--config", str(EXAMPLE_MAPS["outer"])] if topology == "outer" else []


@pytest.fixture(scope="module", params=["direct", "outer"])
def topology(request):
    return request.param


@pytest.fixture(scope="module")
def sim_modes(topology):
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["modal", "run", "--quiet", "--json", *_config(topology)]) == 0
    return json.loads(buf.getvalue())["modes"]


def test_table_2_3_on_the_daqmx_path(capsys, sim_modes, topology):
    out = _run(capsys, "--rig", "daqmx-twin", "--topology", topology, *_config(topology))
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
