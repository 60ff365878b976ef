"""Issue 11: a mode interrupted by E-stop, Abort, a lost client or Configure is reported
"aborted"/"tripped" everywhere (results, panel, recording), never "ok"."""

import time

import pytest

from hydromodal.config import RigConfig
from hydromodal.runtime.controller import Controller
from hydromodal.runtime.plan import parse_plan
from hydromodal.runtime.run_reader import read_run
from hydromodal.runtime.sequencer import Sequencer
from hydromodal.ui.panel import Panel


def _seq(faults=(), abort_at=None):
    cfg = RigConfig()
    ctl = Controller.on_twin(cfg, faults=faults)
    ctl.advance(0.1)
    ctl.start_motion()
    ctl.advance(0.3)
    seq = None

    def progress(i, n, phase, info):
        if abort_at == (i, phase):
            seq.abort()
    seq = Sequencer(ctl, progress=progress)
    return ctl, seq.run(parse_plan("3 5\n5 2\n", cfg))


@pytest.mark.parametrize("phase", ["settle", "compensate", "dwell"])
def test_abort_reports_aborted_and_the_rest_not_run(phase):
    ctl, res = _seq(abort_at=(1, phase))
    assert [r.status for r in res] == ["aborted", "not-run"]
    assert res[0].main_harmonic_error_pct != res[0].main_harmonic_error_pct  # NaN: no result
    assert ctl.tripped is None and not ctl.running


def test_estop_during_a_mode_reports_tripped():
    _, res = _seq(faults=[("estop", 2.0, None)])
    assert [r.status for r in res] == ["tripped", "not-run"]


def _panel_modal(tmp_path, how):
    from tests.ui.conftest import Heartbeat

    panel = Panel(RigConfig(), runs_dir=tmp_path)
    panel.start()
    me = "me"
    beat = Heartbeat(panel, me)  # the page's stream acknowledgements keep control (issue 24)
    try:
        def cmd(**m):
            return panel.command(me, m)
        cmd(cmd="take_control")
        beat.start()
        cmd(cmd="plan", name="p.txt", text="3 5\n5 2\n")
        cmd(cmd="mode", value="control")
        cmd(cmd="manifold", on=True)
        cmd(cmd="valve", on=True)
        cmd(cmd="analysis", value="modal")
        cmd(cmd="record_start", name="interrupted")
        cmd(cmd="modal_start")
        t0 = time.monotonic()
        while panel.modal_progress.get("phase") != "compensate" and time.monotonic() - t0 < 30:
            time.sleep(0.05)
        assert panel.status()["modal_led"]
        {"abort": lambda: cmd(cmd="modal_abort"),
         "configure": lambda: cmd(cmd="mode", value="configure"),
         "estop": lambda: cmd(cmd="estop"),
         "client-lost": lambda: panel.client_gone(me)}[how]()
        assert not panel.status()["modal_led"]  # off at once
        t0 = time.monotonic()
        while (panel.sequencer is not None or len(panel.results) < 2) and \
                time.monotonic() - t0 < 30:
            time.sleep(0.05)
        if how == "client-lost":
            cmd(cmd="take_control")
        panel.call(lambda: None)
        cmd(cmd="record_stop")
        return panel.results, read_run(tmp_path / "interrupted.h5")
    finally:
        if beat._thread.is_alive():
            beat.stop()
        panel.close()


@pytest.mark.parametrize("how", ["abort", "configure", "estop", "client-lost"])
def test_panel_interrupted_mode_never_ok_in_results_or_recording(tmp_path, how):
    results, run = _panel_modal(tmp_path, how)
    want = "tripped" if how == "estop" else "aborted"
    assert [r["status"] for r in results] == [want, "not-run"]
    modes = run["modes"]
    statuses = [m["status"] for m in modes] if isinstance(modes, list) else list(modes["status"])
    statuses = [s.decode() if isinstance(s, bytes) else s for s in statuses]
    assert statuses == [want, "not-run"]


def test_ctrl_c_during_a_modal_run_reports_the_mode_aborted(tmp_path):
    import json
    import signal
    import subprocess
    import sys

    from tests.conftest import default_sigint

    plan = tmp_path / "p.txt"
    plan.write_text("3 5\n5 2\n")
    p = subprocess.Popen([sys.executable, "-m", "hydromodal.cli", "modal", "run", str(plan),
                          "--realtime", "--json"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, preexec_fn=default_sigint)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 120:  # wait for the first mode's compensation
        line = p.stderr.readline()
        if "compensate" in line:
            break
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    d = json.loads(out)
    assert [m["status"] for m in d["modes"]] == ["aborted", "not-run"]
