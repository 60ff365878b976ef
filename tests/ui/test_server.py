import pytest
from fastapi.testclient import TestClient

from hydromodal.config import RigConfig
from hydromodal.ui.panel import Panel
from hydromodal.ui.server import create_app, is_loopback, reachable_hosts
from tests.ui.conftest import Heartbeat


def _client(app):
    return TestClient(app, base_url="http://127.0.0.1")


@pytest.fixture
def panel(tmp_path):
    import time

    p = Panel(RigConfig(), runs_dir=tmp_path / "runs")
    p.start()
    t0 = time.monotonic()
    while p.ctl.time_s < 0.05 and time.monotonic() - t0 < 120:  # the loop is compiled
        time.sleep(0.05)
    yield p
    p.close()


def test_loopback_detection():
    assert is_loopback("127.0.0.1") and is_loopback("127.4.5.6") and is_loopback("::1")
    assert is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.5")


def test_token_required_on_every_request(panel):
    app = create_app(panel, token="s3cret")
    c = _client(app)
    assert c.get("/").status_code == 403
    assert c.get("/api/status").status_code == 403
    r = c.post("/api/command", json={"cmd": "estop"}, headers={"X-Client": "a"})
    assert r.status_code == 403 and not panel.ctl.cp.safety.estop  # nothing pressed
    assert _client(app).get("/api/status?token=s3cret").status_code == 200
    assert _client(app).get("/api/status", headers={"X-Token": "s3cret"}).status_code == 200
    from starlette.websockets import WebSocketDisconnect

    with pytest.raises(WebSocketDisconnect):
        with _client(app).websocket_connect("/ws?client=x") as ws:
            ws.receive_text()


def test_messages_validated(panel):
    c = _client(create_app(panel))
    h = {"X-Client": "me"}
    assert c.post("/api/command", json={"cmd": "take_control"}, headers=h).json()["ok"]
    for msg, needle in (
        ({"cmd": "gains", "kp": 1, "ti_s": 0, "td_s": 0}, "ti_s"),
        ({"cmd": "signal", "kind": "sine", "amplitude_mm": 500, "frequency_hz": 1}, "stroke"),
        ({"cmd": "signal", "kind": "sine", "amplitude_mm": 5, "frequency_hz": "x"}, "number"),
        ({"cmd": "stream_rate", "hz": 5000}, "outside [1, 1000]"),
        ({"cmd": "valve", "on": True}, "CONTROL"),
        ({"cmd": "config", "values": {"stroke_mm": -5}}, "stroke_m"),
        ({"cmd": "config", "values": {"bogus": 1}}, "unknown configuration field"),
        ({"cmd": "nope"}, "unknown command"),
        ({"cmd": "modal_start"}, "modal-analysis file"),
    ):
        r = c.post("/api/command", json=msg, headers=h)
        assert r.status_code == 422 and needle in r.json()["error"], (msg, r.json())
    assert c.post("/api/command", content=b"not json", headers=h).status_code == 400


def test_modal_run_from_the_panel_fills_results(panel):
    import time

    c = _client(create_app(panel))
    h = {"X-Client": "me"}

    def cmd(**m):
        r = c.post("/api/command", json=m, headers=h)
        assert r.json()["ok"], r.json()
        return r.json()

    cmd(cmd="take_control")
    beat = Heartbeat(panel, "me").start()  # what the page's stream acknowledgements do
    cmd(cmd="plan", name="p.txt", text="8 1.5\n")
    cmd(cmd="mode", value="control")
    cmd(cmd="manifold", on=True)
    cmd(cmd="valve", on=True)
    cmd(cmd="analysis", value="modal")
    cmd(cmd="record_start", name="panel-run")
    cmd(cmd="modal_start")
    t0 = time.monotonic()
    while not panel.results and time.monotonic() - t0 < 60:
        time.sleep(0.2)
    assert panel.results[0]["status"] == "ok"
    assert abs(panel.results[0]["main_harmonic_error_pct"]) < 0.05
    r = cmd(cmd="record_stop")
    dl = c.get(f"/api/recordings/{r['file']}")
    assert dl.status_code == 200 and dl.content[:8] == b"\x89HDF\r\n\x1a\n"
    assert c.get("/api/recordings/..%2Fetc").status_code == 404
    beat.stop()


def test_configure_tab_changes_the_controller_not_the_rig(panel):
    """A wrong LVDT range typed into the Configure tab reaches the controller's settings
    only: the twin keeps measuring with its own truth, time and events go on."""
    import time

    c = _client(create_app(panel))
    h = {"X-Client": "me"}
    assert c.post("/api/command", json={"cmd": "take_control"}, headers=h).json()["ok"]
    time.sleep(0.3)
    t_before = panel.ctl.time_s
    ctl_before = panel.ctl
    truth = panel.ctl.rig.rp.acq.lv_max
    r = c.post("/api/command", json={"cmd": "config", "values": {"lvdt_max_v": 4.0}},
               headers=h)
    assert r.json()["ok"], r.json()
    assert panel.ctl is ctl_before and panel.ctl.cp.acq.lv_max == 4.0
    assert panel.ctl.rig.rp.acq.lv_max == truth != 4.0
    assert panel.ctl.time_s >= t_before  # controller time was not reset
    assert any(e.kind == "config" for e in panel.ctl.events)


def test_configure_fields_are_numbers_within_the_boards_range(panel):
    from hydromodal.errors import InputError

    panel.take_control("me")
    for values, needle in (({"ai_min_v": -1e6}, "outside [-10, 10]"),
                           ({"ao_max_v": 11}, "outside [-10, 10]"),
                           ({"max_accel_g": True}, "is not a number")):
        with pytest.raises(InputError, match=needle.replace("[", r"\[")):
            panel.command("me", {"cmd": "config", "values": values})


def test_reachable_hosts_of_all_interfaces_name_real_addresses():
    hosts = reachable_hosts("0.0.0.0")
    assert hosts[0] == "127.0.0.1" and "0.0.0.0" not in hosts
    assert all(not h.startswith("127.") for h in hosts[1:])
