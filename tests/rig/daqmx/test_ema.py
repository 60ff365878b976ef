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


#: the outer loop's cDAQ runs at 5120 S/s (NI 9234: 51.2 kS/s / n), the 450 kg load
CDAQ_450KG = "[load]\nmass_kg = 450.0\n\n[controller]\nrate_hz = 5120.0\n"


@pytest.mark.slow
@pytest.mark.parametrize("topology", ["direct", "outer"])
def test_ema_through_the_daqmx_twin_finds_the_modes_of_the_simulated_rig(
        capsys, structure, sim_modes, tmp_path, topology):
    extra = []
    if topology == "outer":
        (tmp_path / "rig.toml").write_text(CDAQ_450KG)
        extra = ["--config", str(tmp_path / "rig.toml")]
    code, d = _ema(capsys, structure, tmp_path / "ema", "--rig", "daqmx-twin",
                   "--topology", topology, *extra)
    assert code == 0 and d["trips"] == [] and d["rig"]["kind"] == "daqmx-twin"
    delay = d["input_delay"]
    assert delay["corrected"] and delay["delay_s"]["force"] == 0.0
    if topology == "outer":  # the accelerometers on NI 9234s: 7.503 ms late
        assert delay["delay_s"]["S1"] == pytest.approx(38.4 / 5120 + 3e-6)
        ph = delay["phase_error_at_modes"][0]
        assert ph["phase_deg"]["S1"] == pytest.approx(360 * ph["frequency_hz"] * 0.007503)
    assert len(d["modes"]) == len(sim_modes) == 2
    for m, s in zip(d["modes"], sim_modes, strict=True):
        assert m["frequency_hz"] == pytest.approx(s["frequency_hz"], rel=1e-3)
        assert m["damping_pct"] == pytest.approx(s["damping_pct"], rel=0.03)
        assert abs(m["frequency_error_pct"]) < 0.1 and abs(m["damping_error_pct"]) < 3.0
        assert m["mac_vs_truth"] > 0.99
    # the recording holds the force and the accelerometers of the structure's sensors
    from hydromodal.runtime.run_reader import read_run

    run = read_run(tmp_path / "ema" / "dwells.h5", samples=slice(0, 0))
    assert list(run["data"])[-3:] == ["force", "acc_S1", "acc_S2"]
    assert json.loads(run["attrs"]["meta"])["rig"] == "daqmx-twin"


@pytest.mark.slow
def test_without_the_delay_correction_the_report_shows_the_phase_error(
        capsys, structure, tmp_path):
    """The 9234's 7.5 ms left in the FRF phase: the stored FRFs lag the structure's true
    accelerance by 360 f tau (8.6 deg at 3.2 Hz), and the report says so at each mode.
    (A delay common to every sensor leaves frequencies, damping and MAC nearly alone:
    the corrected run above is what makes the phases right.)"""
    import numpy as np

    from hydromodal.ema.store import load_frf
    from hydromodal.plant.structure import load_structure

    (tmp_path / "rig.toml").write_text(CDAQ_450KG)
    code, d = _ema(capsys, structure, tmp_path / "ema", "--rig", "daqmx-twin", "--topology",
                   "outer", "--config", str(tmp_path / "rig.toml"), "--no-delay-correction")
    assert code == 0 and not d["input_delay"]["corrected"]
    report = (tmp_path / "ema" / "report.md").read_text()
    assert "## Input delays" in report and "NOT corrected" in report
    assert "7.503 ms behind the force" in report
    frf = load_frf(tmp_path / "ema")
    truth = load_structure(structure).accelerance(frf["frequency_hz"])
    big = np.abs(truth) > 0.2 * np.abs(truth).max(axis=1, keepdims=True)
    lag = np.degrees(np.angle(frf["h"] / truth))[big]
    want = (-360 * frf["frequency_hz"] * 0.007503 * np.ones_like(truth.real))[big]
    np.testing.assert_allclose(lag, want, atol=0.5)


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
