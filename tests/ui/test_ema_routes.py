"""The EMA page's operator rules at the server (issue 23, the rules of issues 11 and 24):
only the controlling client starts or aborts, the origin is checked, the E-stop latches
the test's trip and answers once it has, Abort fades the signal out, a lost controlling
client stops the test, the controller page cannot move the exciter meanwhile, and nothing
moves before Start.

A short test of the footbridge: 1.5-4 Hz, lines 0.1 Hz apart (20 s periods), no rest
record, no dwells.
"""

import json

import numpy as np

from tests.ui.conftest import Heartbeat
from tests.ui.test_panel_issue24 import _cmd, _http, _wait

REQ = {"name": "footbridge", "f_lo_hz": 1.5, "f_hi_hz": 4.0, "budget_s": 200,
       "line_spacing_hz": 0.1, "rest_s": 0, "dwell": False, "survey": "auto"}


def _post(port, path, body, client="", headers=None):
    status, _, data = _http(port, "POST", path, body, {"X-Client": client, **(headers or {})})
    return status, json.loads(data or b"{}")


def _job(port):
    status, _, data = _http(port, "GET", "/api/ema/status")
    return json.loads(data)["job"]


def _running(port, client="op"):
    assert _cmd(port, client, cmd="take_control")[0] == 200
    status, body = _post(port, "/api/ema/start", REQ, client)
    assert status == 200 and body["ok"], body
    assert _wait(lambda: (_job(port) or {}).get("rig_time_s", 0) > 5, 120) is not None


def test_nothing_moves_before_start_and_only_the_controller_starts(served_ema):
    port, desk = served_ema.port, served_ema.desk
    # structure, pre-flight: read-only clients may look; nothing is started
    status, body = _post(port, "/api/ema/preflight", REQ, "viewer")
    assert status == 200 and body["plan"]["lines"] == 25 and body["problems"] == []
    assert desk.job is None
    status, body = _post(port, "/api/ema/start", REQ, "viewer")
    assert status == 422 and "take control first" in body["error"] and desk.job is None
    # a foreign page's request is refused before any route
    status, body = _post(port, "/api/ema/start", REQ, "viewer",
                         {"Origin": "http://evil.example"})
    assert status == 403 and desk.job is None
    # a budget below what the test needs: refused with the figure, before anything moves
    hb = Heartbeat(served_ema.panel, "op").start()
    try:
        assert _cmd(port, "op", cmd="take_control")[0] == 200
        status, body = _post(port, "/api/ema/start", {**REQ, "budget_s": 60}, "op")
        assert status == 422 and "needs at least 120 s" in body["error"], body
        status, body = _post(port, "/api/ema/start", {**REQ, "f_hi_hz": 1.6}, "op")
        assert status == 422 and "identification needs at least 12" in body["error"]
        # the controller page's rig in CONTROL: the one exciter is busy
        assert _cmd(port, "op", cmd="mode", value="control")[0] == 200
        status, body = _post(port, "/api/ema/start", REQ, "op")
        assert status == 422 and "in CONTROL" in body["error"] and desk.job is None
    finally:
        hb.stop()


def test_estop_latches_the_test_and_the_controller_page_waits(served_ema):
    port, desk, panel = served_ema.port, served_ema.desk, served_ema.panel
    hb = Heartbeat(panel, "op").start()
    try:
        _running(port)
        # the controller page cannot move the exciter while the EMA runs
        status, body = _cmd(port, "op", cmd="mode", value="control")
        assert status == 422 and "an EMA is running" in body["error"]
        # a read-only client cannot abort, but may press the E-stop
        status, body = _post(port, "/api/ema/abort", {}, "viewer")
        assert status == 422 and desk.job.moving
        status, _, data = _http(port, "POST", "/api/estop", None, {"X-Client": "viewer"})
        reply = json.loads(data)
        assert status == 200 and reply["latched"], reply
        print(f"\nE-stop during an EMA: both controllers latched, answered in {reply['ms']} ms")
        job = desk.job
        assert job.ctl.tripped == "estop"  # latched in the test's own controller
        assert _wait(lambda: job.state == "tripped", 30) is not None
        ev = [e for e in job.events if e.get("trip")]
        assert ev and ev[0]["kind"] == "estop"
        assert job.ctl.cs.u == 0.0 and not job.ctl.manifold_on
        assert job.files == {"ema.h5": job.out / "ema.h5"}  # what was measured is kept
    finally:
        hb.stop()


def test_abort_fades_out_and_a_lost_client_stops_the_test(served_ema):
    port, desk, panel = served_ema.port, served_ema.desk, served_ema.panel
    hb = Heartbeat(panel, "op").start()
    try:
        _running(port)
        refs = []
        desk.job.ctl.add_listener(lambda b: refs.append(b["reference"].copy()))
        status, body = _post(port, "/api/ema/abort", {}, "op")
        assert status == 200
        assert _wait(lambda: desk.job.state == "aborted", 60) is not None
        job = desk.job
        assert job.ctl.tripped is None and not job.ctl.running
        r = np.concatenate(refs)
        assert abs(r[-1]) < 1e-6  # faded out to rest, no trip
        # the multisine's largest step per sample, not a jump to zero
        v_max = job.plan["peaks"]["velocity_mm_s"] * 1e-3
        assert np.max(np.abs(np.diff(r))) < 2 * v_max / panel.cfg.controller.rate_hz
        # a new test, then the controlling client's stream goes silent: it is aborted
        _running(port)
    finally:
        hb.stop()
    t_lost = _wait(lambda: desk.job.state == "aborted", 60)
    assert t_lost is not None and panel.controlling is None
    assert "controlling client was lost" in desk.job.message
    # control given up while a test runs: it is aborted too
    hb = Heartbeat(panel, "op2").start()
    try:
        _running(port, "op2")
        assert _cmd(port, "op2", cmd="release_control")[0] == 200
        assert _wait(lambda: desk.job.state == "aborted", 60) is not None
    finally:
        hb.stop()


# ---- the review's fixes (docs/model-notes.md §39.11): each fault injected ------------------
def test_the_estop_or_a_release_in_starts_gap_leaves_nothing_started(served_ema):
    """Start checks control and the rig again once the job is the desk's: an E-stop
    pressed, or control given up, while the route reads the structure refuses it."""
    port, desk, panel = served_ema.port, served_ema.desk, served_ema.panel
    structure = desk.structure
    hb = Heartbeat(panel, "op").start()
    try:
        assert _cmd(port, "op", cmd="take_control")[0] == 200

        def released(*a):  # control given up in the gap
            panel.release("op")
            return structure(*a)

        desk.structure = released
        status, body = _post(port, "/api/ema/start", REQ, "op")
        assert status == 422 and "take control first" in body["error"], body
        assert desk.job is None
        assert _cmd(port, "op", cmd="take_control")[0] == 200

        def pressed(*a):  # the E-stop pressed in the gap (its tick still to come)
            panel.estop_now("viewer")
            return structure(*a)

        desk.structure = pressed
        status, body = _post(port, "/api/ema/start", REQ, "op")
        assert status == 422 and "nothing was started" in body["error"], body
        assert desk.job is None and panel.ctl.tripped == "estop"
    finally:
        desk.structure = structure
        hb.stop()


def test_the_configure_tabs_changes_reach_the_ema(served_ema):
    port, desk, panel = served_ema.port, served_ema.desk, served_ema.panel
    hb = Heartbeat(panel, "op").start()
    try:
        assert _cmd(port, "op", cmd="take_control")[0] == 200
        assert _cmd(port, "op", cmd="config", values={"max_accel_g": 0.5})[0] == 200
    finally:
        hb.stop()
    status, body = _post(port, "/api/ema/preflight", REQ, "viewer")
    assert status == 200
    assert abs(body["plan"]["peaks"]["max_acceleration_m_s2"] - 0.5 * 9.80665) < 1e-9
    assert desk.cfg is not panel.cfg  # the desk's own is the startup one


def test_bad_uploads_and_unwritable_folders_are_one_line_422s(served_ema, tmp_path):
    port, desk, panel = served_ema.port, served_ema.desk, served_ema.panel
    from hydromodal.ema.desk import bundled_structures

    text = bundled_structures()["footbridge"].read_text().replace("[", "[\ud800", 1)
    for path in ("/api/ema/structure", "/api/ema/preflight"):
        status, body = _post(port, path, {**REQ, "name": "up.toml", "text": text})
        assert status == 422 and body["error"].startswith("up.toml: not UTF-8 text"), body
    # a runs folder that cannot be made: the start refused, nothing moves
    (tmp_path / "afile").write_text("")
    desk.runs_dir = tmp_path / "afile" / "runs"
    hb = Heartbeat(panel, "op").start()
    try:
        assert _cmd(port, "op", cmd="take_control")[0] == 200
        status, body = _post(port, "/api/ema/start", REQ, "op")
    finally:
        hb.stop()
    assert status == 422 and body["error"].startswith(("NotADirectoryError",
                                                       "FileExistsError")), body
    assert "\n" not in body["error"] and desk.job is None
    # an identification that cannot be made: one line, no 500

    def fails(*a):
        raise np.linalg.LinAlgError("SVD did not converge")

    desk.open_run = fails
    status, body = _post(port, "/api/ema/open", {"run": "x"})
    assert status == 422 and body["error"] == "LinAlgError: SVD did not converge"


class _Job:
    """A test on the desk, as the panel sees it (what it was told)."""
    moving = True

    def __init__(self):
        self.told = []

    def press_estop(self):
        self.told.append("estop")

    def client_lost(self):
        self.told.append("client_lost")

    def estop_latched(self):
        return True

    def close(self):
        pass


def test_a_loop_failure_and_a_lost_client_reach_the_test(served_ema):
    panel = served_ema.panel
    job = _Job()
    panel.jobs.append(job)
    try:
        panel._loop_failed(RuntimeError("injected"))
        assert job.told == ["estop"]
        # the loop thread's call fails (a timeout): the test is told regardless

        def timeout(*a, **k):
            raise TimeoutError("the loop thread did not answer")

        panel.controlling = "op"
        panel.call = timeout
        panel._lose_control("op")
        assert job.told == ["estop", "client_lost"] and panel.controlling is None
    finally:
        del panel.call
        panel.jobs.remove(job)
