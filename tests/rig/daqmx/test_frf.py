"""``hydromodal frf --rig daqmx-twin``: the FRF measured through the DAQmx code path on
the fake driver is the twin's own (issue 12: ``--rig`` on ``frf``)."""

import json

import pytest

from hydromodal.cli import main


def _frf(capsys, *extra):
    rc = main(["frf", "--freqs", "2,5", "--records", "2", "--record-s", "1", "--json",
               *extra])
    assert rc == 0
    return json.loads(capsys.readouterr().out)


@pytest.mark.slow  # ~1.5 s
def test_frf_through_the_fake_driver_equals_the_twins(capsys):
    sim = _frf(capsys)
    hw = _frf(capsys, "--rig", "daqmx-twin")
    for a, b in zip(sim["controlled"], hw["controlled"], strict=True):
        assert b["magnitude_db"] == pytest.approx(a["magnitude_db"], abs=1e-9)
        assert b["phase_deg"] == pytest.approx(a["phase_deg"], abs=1e-7)
    for a, b in zip(sim["servo_hydraulic"], hw["servo_hydraulic"], strict=True):
        assert b["magnitude_db"] == pytest.approx(a["magnitude_db"], abs=1e-9)


def test_frf_with_a_bad_channel_map_is_refused_before_anything_runs(tmp_path, capsys):
    bad = tmp_path / "rig.toml"
    bad.write_text("[daqmx]\ntopology = \"direct\"\n[daqmx.lvdt]\nchannel = \"Nowhere/ai0\"\n")
    rc = main(["frf", "--freqs", "2", "--rig", "daqmx-twin", "--config", str(bad)])
    assert rc == 2
    err = capsys.readouterr().err
    assert "rig.toml" in err and "Traceback" not in err
