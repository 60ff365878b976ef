"""``ema run --rig``: the whole automatic modal test through the NI-DAQmx backends on the
fake driver, whose twin is the exciter on the structure; the modes it finds are those
of ``--rig sim`` (slow: the survey is 82 s of rig time, about 20 s through the fake)."""

import json

import pytest

from hydromodal.cli.main import main

STRUCTURE = """\
name = "two-modes"
exciter_point = "X"

[[mode]]
name = "m1"
frequency_hz = 3.2
damping_ratio = 0.02
modal_mass_kg = 20000.0
shape = { X = 0.9, S1 = 1.0, S2 = 0.6 }

[[mode]]
name = "m2"
frequency_hz = 4.6
damping_ratio = 0.025
modal_mass_kg = 15000.0
shape = { X = 0.8, S1 = -0.7, S2 = 1.0 }

[[sensor]]
name = "S1"
noise_density_m_s2_rthz = 1.0e-5
range_m_s2 = 50.0

[[sensor]]
name = "S2"
noise_density_m_s2_rthz = 1.0e-5
range_m_s2 = 50.0
"""


@pytest.fixture(scope="module")
def structure(tmp_path_factory):
    p = tmp_path_factory.mktemp("st") / "two-modes.toml"
    p.write_text(STRUCTURE)
    return p


def _ema(capsys, structure, out, *extra):
    code = main(["ema", "run", "--structure", str(structure), "--range", "2.5:5.5",
                 "--survey", "multisine", "--line-spacing", "0.1", "--no-dwell", "--out",
                 str(out), "--quiet", "--json", *extra])
    return code, json.loads(capsys.readouterr().out)


@pytest.fixture(scope="module")
def sim_modes(structure, tmp_path_factory):
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["ema", "run", "--structure", str(structure), "--range", "2.5:5.5",
                     "--survey", "multisine", "--line-spacing", "0.1", "--no-dwell",
                     "--out", str(tmp_path_factory.mktemp("sim")), "--quiet", "--json"])
    assert code == 0
    return json.loads(buf.getvalue())["modes"]


@pytest.mark.slow
@pytest.mark.parametrize("topology", ["direct", "outer"])
def test_ema_through_the_daqmx_twin_finds_the_modes_of_the_simulated_rig(
        capsys, structure, sim_modes, tmp_path, topology):
    code, d = _ema(capsys, structure, tmp_path / "ema", "--rig", "daqmx-twin",
                   "--topology", topology)
    assert code == 0 and d["trips"] == [] and d["rig"]["kind"] == "daqmx-twin"
    assert len(d["modes"]) == len(sim_modes) == 2
    for m, s in zip(d["modes"], sim_modes, strict=True):
        assert m["frequency_hz"] == pytest.approx(s["frequency_hz"], rel=1e-3)
        assert m["damping_pct"] == pytest.approx(s["damping_pct"], rel=0.03)
        assert abs(m["frequency_error_pct"]) < 0.1 and abs(m["damping_error_pct"]) < 3.0
        assert m["mac_vs_truth"] > 0.99
    # the recording holds the force and the accelerometers of the structure's sensors
    from hydromodal.runtime.recorder import read_run

    run = read_run(tmp_path / "ema" / "dwells.h5", samples=slice(0, 0))
    assert list(run["data"])[-3:] == ["force", "acc_S1", "acc_S2"]
    assert json.loads(run["attrs"]["meta"])["rig"] == "daqmx-twin"


def test_ema_run_daqmx_needs_a_map(capsys, structure, tmp_path):
    code = main(["ema", "run", "--structure", str(structure), "--out", str(tmp_path / "o"),
                 "--rig", "daqmx"])
    assert code == 2 and "no [daqmx] channel map" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_ema_run_refuses_a_map_without_the_structure_sensors(capsys, structure, tmp_path):
    from hydromodal.rig.daqmx import EXAMPLE_MAPS

    cfg = tmp_path / "rig.toml"
    cfg.write_text(EXAMPLE_MAPS["outer"].read_text())  # one accelerometer, "load"
    code = main(["ema", "run", "--structure", str(structure), "--config", str(cfg),
                 "--out", str(tmp_path / "o"), "--rig", "daqmx-twin"])
    err = capsys.readouterr().err
    assert code == 2
    assert "[[daqmx.accelerometers]] #1 (sensor 'load') sensor = 'load': not a sensor of " \
           "structure 'two-modes'" in err
    assert not (tmp_path / "o").exists()
