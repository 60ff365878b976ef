"""Every way out of a run on the DAQmx path — normal end, trip, exception in a block,
Ctrl-C, SIGTERM — writes AO 0 V and DO low, then stops and closes every task, the
watchdog last (the fake records the calls; the order is checked)."""

import json
import os
import signal

import pytest

import hydromodal.rig.daqmx as daqmx
from hydromodal.cli.main import main
from hydromodal.cli.runtime import EXIT_TRIPPED
from hydromodal.rig.daqmx.fake import FakeHardware

FREE = ["free", "sine", "--frequency", "4", "--amplitude", "4", "--duration", "1",
        "--rig", "daqmx-twin", "--json"]
TASKS = ("hydromodal-ai", "hydromodal-ao", "hydromodal-di", "hydromodal-do",
         "hydromodal-watchdog")


@pytest.fixture
def captured(monkeypatch):
    """The fake hardware of the run."""
    box = {}
    make = daqmx.make_rig

    def spy(*a, **kw):
        rig, hw = make(*a, **kw)
        box["hw"], box["rig"] = hw, rig
        return rig, hw

    monkeypatch.setattr(daqmx, "make_rig", spy)
    old = signal.getsignal(signal.SIGTERM)
    yield box
    signal.signal(signal.SIGTERM, old)


def _once_at(monkeypatch, k_at, action):
    step = FakeHardware.step
    done = []

    def patched(self):
        if self.k == k_at and not done:
            done.append(1)
            action()
        step(self)

    monkeypatch.setattr(FakeHardware, "step", patched)


def _first_close(log):
    return min(i for i, e in enumerate(log) if e[0] in ("stop", "close") and e[1] in TASKS)


def assert_safe_then_closed(hw, ao="Dev1/ao0", do="Dev1/port0/line0"):
    log = hw.log
    first_close = _first_close(log)
    last = {e[2]: e[3] for e in log[:first_close] if e[0] == "write"}
    expired = any(e[0] == "watchdog_expired" for e in log[:first_close])
    if not expired:  # else the expiration states hold them and writes are refused
        assert last[ao] == 0.0 and last[do] == 0.0  # safe before anything closes
    closes = [e[1] for e in log if e[0] == "close"]
    assert set(TASKS) <= set(closes) and closes[-1] == "hydromodal-watchdog"
    assert hw.outputs[ao] == 0.0 and hw.outputs[do] == 0.0
    assert not hw.reserved and not hw.watchdogs


def assert_outer_safe_then_closed(hw):
    """Outer loop: interlock low before anything closes; after the streams are closed
    the reference is set to 0 V on demand (a stopped stream holds its last value)."""
    ao, do = "cDAQ1Mod2/ao0", "cDAQ1Mod3/port0/line0"
    log = hw.log
    first_close = _first_close(log)
    last = {e[2]: e[3] for e in log[:first_close] if e[0] == "write"}
    assert last.get(do, 0.0) == 0.0  # (never written on: still at its power-up low)
    closes = [e[1] for e in log if e[0] == "close"]
    assert set(TASKS) <= set(closes)
    i_wd = log.index(("close", "hydromodal-watchdog"))
    assert ("write", "hydromodal-ao-zero", ao, 0.0) in log[i_wd:] or hw.outputs[ao] == 0.0
    assert closes[-1] == "hydromodal-ao-zero"
    assert hw.outputs[ao] == 0.0 and hw.outputs[do] == 0.0
    assert not hw.reserved and not hw.watchdogs


def test_normal_end(captured, capsys):
    assert main(FREE) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["rig"]["kind"] == "daqmx-twin" and out["rig"]["late_samples"] == 0
    assert_safe_then_closed(captured["hw"])


def test_trip(captured, capsys):
    assert main([*FREE, "--fault", "lvdt-rail@1.0"]) == EXIT_TRIPPED
    assert_safe_then_closed(captured["hw"])


def test_exception_inside_a_block(captured, monkeypatch):
    def boom():
        raise RuntimeError("driver exploded")

    _once_at(monkeypatch, 4000, boom)
    with pytest.raises(RuntimeError, match="driver exploded"):
        main(FREE)
    assert_safe_then_closed(captured["hw"])


def test_ctrl_c(captured, monkeypatch, capsys):
    def interrupt():
        raise KeyboardInterrupt

    _once_at(monkeypatch, 4000, interrupt)
    assert main(FREE) == 130
    assert_safe_then_closed(captured["hw"])


def test_sigterm(captured, monkeypatch, capsys):
    _once_at(monkeypatch, 4000, lambda: os.kill(os.getpid(), signal.SIGTERM))
    assert main(FREE) == 130
    assert_safe_then_closed(captured["hw"])


def test_outer_loop_normal_end_and_ctrl_c(captured, monkeypatch, capsys):
    outer = [*FREE, "--topology", "outer", "--config", str(daqmx.EXAMPLE_MAPS["outer"])]
    assert main(outer) == 0
    assert_outer_safe_then_closed(captured["hw"])

    def interrupt():
        raise KeyboardInterrupt

    _once_at(monkeypatch, 28000, interrupt)  # in the run, after the IEPE settling (4.8 s)
    assert main(outer) == 130
    assert_outer_safe_then_closed(captured["hw"])


def test_stall_event_is_in_the_recording(captured, tmp_path, capsys):
    from hydromodal.runtime.run_reader import read_run

    out = tmp_path / "run.h5"
    code = main([*FREE, "--fault", "host-stall@0.9=0.5", "--out", str(out)])
    assert code == EXIT_TRIPPED
    events = read_run(out)["events"]
    wd = [e for e in events if e["kind"] == "watchdog"]
    assert wd and "watchdog expired" in wd[0]["message"]
    (x,) = captured["hw"].expirations
    assert x["outputs"]["Dev1/port0/line2"] == 0.0 and x["outputs"]["Dev1/port0/line0"] == 0.0
    assert_safe_then_closed(captured["hw"])


@pytest.mark.parametrize("fault, kind, needle", [
    ("late@0.9=5", "late-samples", "5 late samples in a row"),
    ("host-stall@0.9=0.5", "watchdog", "DAQmx watchdog expired"),
])
def test_a_self_tripping_rig_names_its_real_cause(captured, capsys, fault, kind, needle):
    """The rig's own trip reaches the tick through the E-stop input, but the trip that
    ends the run, its event and the exit message name the real cause."""
    args = [a for a in FREE if a != "--json"]
    assert main([*args, "--fault", fault]) == EXIT_TRIPPED
    text = capsys.readouterr().out
    assert f"TRIP {kind} at" in text and needle in text and "emergency stop" not in text
    assert main([*FREE, "--fault", fault]) == EXIT_TRIPPED
    (trip,) = json.loads(capsys.readouterr().out)["trips"]
    assert trip["kind"] == kind and needle in trip["message"]
    assert_safe_then_closed(captured["hw"])


def test_hardware_faults_refused_on_the_embedded_twin(capsys):
    assert main(["free", "sine", "--frequency", "4", "--amplitude", "4", "--duration", "1",
                 "--fault", "host-stall@0.5"]) == 2
    assert "--rig daqmx-twin" in capsys.readouterr().err


def test_an_operator_estop_is_not_renamed_after_a_cause_in_the_same_block(captured, capsys):
    """The E-stop line pressed while the rig also trips itself (late samples in the same
    block): the trip is the operator's E-stop, the rig's cause stays an event."""
    args = [a for a in FREE if a != "--json"]
    assert main([*args, "--fault", "estop@0.9", "--fault", "late@0.9=5"]) == EXIT_TRIPPED
    text = capsys.readouterr().out
    assert "TRIP estop at" in text and "TRIP late-samples" not in text
    assert_safe_then_closed(captured["hw"])
