"""Issue 24 at the server: nobody drives the panel from elsewhere, the E-stop answers under
a flood, control lives with a live stream, a full disk trips safely, bodies are bounded."""

import errno
import http.client
import json
import subprocess
import sys
import time

import pytest
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect as ws_connect

from hydromodal.errors import InputError
from hydromodal.runtime.recorder import Recorder
from hydromodal.runtime.run_reader import read_run
from hydromodal.ui import server as srv
from tests.ui.conftest import Heartbeat, Served


def _http(port, method, path, body=None, headers=None, host=None):
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=20)
    h = {"Host": host or f"127.0.0.1:{port}", **(headers or {})}
    if isinstance(body, dict):
        body = json.dumps(body).encode()
        h.setdefault("Content-Type", "application/json")
    conn.request(method, path, body=body, headers=h)
    r = conn.getresponse()
    data = r.read()
    conn.close()
    return r.status, r.headers, data


def _cmd(port, client, headers=None, host=None, **msg):
    status, _, data = _http(port, "POST", "/api/command", msg,
                            {"X-Client": client, **(headers or {})}, host)
    return status, json.loads(data or b"{}")


def _ok(port, client, **msg):
    status, body = _cmd(port, client, **msg)
    assert status == 200 and body["ok"], (msg, status, body)
    return body


def _sine_running(port, client):
    for m in ({"cmd": "mode", "value": "control"}, {"cmd": "manifold", "on": True},
              {"cmd": "valve", "on": True},
              {"cmd": "signal", "kind": "sine", "amplitude_mm": 2, "frequency_hz": 2},
              {"cmd": "start"}):
        _ok(port, client, **m)


def _wait(pred, timeout):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if pred():
            return time.monotonic() - t0
        time.sleep(0.02)
    return None


# ---- item 3: Host and Origin ---------------------------------------------------------------
def test_foreign_host_and_origin_are_refused_while_the_pages_own_origin_works(served):
    port = served.port
    evil = {"Origin": "http://evil.example"}
    rebind = f"evil.example:{port}"  # DNS rebinding: the panel's port under a foreign name
    for msg in ({"cmd": "take_control"}, {"cmd": "valve", "on": True},
                {"cmd": "manifold", "on": True}, {"cmd": "start"},
                {"cmd": "signal", "kind": "sine", "amplitude_mm": 1, "frequency_hz": 2},
                {"cmd": "record_start", "name": "x"},
                {"cmd": "config", "values": {"stroke_mm": 50}}):
        assert _cmd(port, "evil", headers=evil, **msg)[0] == 403, msg
        assert _cmd(port, "evil", host=rebind, **msg)[0] == 403, msg
        assert _cmd(port, "evil", headers={"Sec-Fetch-Site": "cross-site"}, **msg)[0] == 403
    other_port = {"Origin": f"http://127.0.0.1:{port + 1}"}  # another origin on this host
    assert _cmd(port, "evil", headers=other_port, cmd="take_control")[0] == 403
    assert served.panel.controlling is None and not served.panel.recordings()
    assert _http(port, "GET", "/api/status", host=rebind)[0] == 403
    assert _http(port, "GET", "/api/status", headers=evil)[0] == 403
    # the page's own origin, by every loopback name
    for own in (f"127.0.0.1:{port}", f"localhost:{port}"):
        st, hdrs, _ = _http(port, "GET", "/api/status", host=own,
                            headers={"Origin": f"http://{own}"})
        assert st == 200 and hdrs["Referrer-Policy"] == "no-referrer"
    status, body = _cmd(port, "me", headers={"Origin": f"http://127.0.0.1:{port}"},
                        cmd="take_control")
    assert status == 200 and body["ok"] and served.panel.controlling == "me"
    # the stream: a foreign origin or host is closed at the handshake (HTTP 403)
    url = f"ws://127.0.0.1:{port}/ws?client=evil"
    with pytest.raises(InvalidStatus) as e:
        ws_connect(url, origin="http://evil.example", open_timeout=10)
    assert e.value.response.status_code == 403
    with pytest.raises(InvalidStatus) as e:
        ws_connect(url, additional_headers={"Host": rebind}, open_timeout=10)
    assert e.value.response.status_code == 403
    with ws_connect(url.replace("evil", "own"), origin=f"http://127.0.0.1:{port}",
                    open_timeout=10) as ws:
        assert "status" in json.loads(ws.recv(timeout=10))


def test_the_token_is_compared_in_constant_time_and_leaves_the_address_bar(tmp_path):
    with Served(tmp_path, token="s3cret") as s:
        st, hdrs, _ = _http(s.port, "GET", "/?token=s3cret")
        assert st == 303 and hdrs["Location"] == "/"  # the token leaves the URL (and Referer)
        assert "hm_token=s3cret" in hdrs["Set-Cookie"] and "HttpOnly" in hdrs["Set-Cookie"]
        assert _http(s.port, "GET", "/api/status", headers={"Cookie": "hm_token=s3cret"})[0] \
            == 200
        assert _http(s.port, "GET", "/api/status", headers={"X-Token": "s3cres"})[0] == 403
        assert _http(s.port, "GET", "/api/status", headers={"X-Token": "s3cret\u00e9"})[0] \
            == 403
    assert srv.Policy(frozenset(), token="abc").token_ok("abc")
    assert not srv.Policy(frozenset(), token="abc").token_ok("abd")


# ---- item 11: bodies bounded before parsing --------------------------------------------------
def _declared(port, client, n_bytes):
    """A POST that declares ``n_bytes`` of body and sends none: answered from its headers."""
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    conn.putrequest("POST", "/api/command")
    conn.putheader("Content-Type", "application/json")
    conn.putheader("Content-Length", str(n_bytes))
    conn.putheader("X-Client", client)
    conn.endheaders()
    t0 = time.monotonic()
    r = conn.getresponse()
    r.read()
    conn.close()
    return r.status, time.monotonic() - t0


def test_request_bodies_are_refused_by_their_size_before_they_are_read(served):
    port = served.port
    # a declared 450 MB body is refused from its headers alone: nothing is sent, or read
    status, took = _declared(port, "ro", 450 * 1024 * 1024)
    assert status == 413 and took < 5
    # a read-only client may send 16 kB (an E-stop, take_control), not a 1 MB plan
    assert _declared(port, "ro", 1024 * 1024)[0] == 413
    assert _cmd(port, "ro", cmd="plan", text="8 1.5\n" + "#" * 20_000)[0] == 413
    _ok(port, "me", cmd="take_control")
    status, body = _cmd(port, "me", cmd="plan", name="p.txt", text="8 1.5\n" + "#\n" * 1000)
    assert status == 200 and len(body["modes"]) == 1  # the controller's plan still loads
    assert _declared(port, "me", 3 * 1024 * 1024)[0] == 413


# ---- item 1: the E-stop under a flood ---------------------------------------------------------
def test_estop_answers_and_latches_with_1000_hostile_sockets_open(served):
    port = served.port
    flood = subprocess.Popen([sys.executable, "-m", "tests.ui.hostile_sockets", str(port),
                              "1000", "30"], stdout=subprocess.PIPE, text=True)
    try:
        line = flood.stdout.readline()
        assert line.startswith("open "), line
        n_open = int(line.split()[1])
        t_burst = time.monotonic()
        assert _http(port, "GET", "/api/status")[0] == 200
        burst_ms = (time.monotonic() - t_burst) * 1e3  # the burst of handshakes digested
        time.sleep(1.0)
        assert served.panel.ctl.tripped is None
        t0 = time.monotonic()
        status, _, data = _http(port, "POST", "/api/estop", headers={"X-Client": "operator"})
        answered_ms = (time.monotonic() - t0) * 1e3
        body = json.loads(data)
        flood_alive = flood.poll() is None
        print(f"\nE-stop with {n_open} hostile sockets open: answered in {answered_ms:.1f} ms, "
              f"latched (server's own measure) in {body.get('ms')} ms, "
              f"{len(served.app.state.hub.streams)} streams admitted; the burst of "
              f"connections itself delayed a status request {burst_ms:.0f} ms")
        assert status == 200 and body["latched"] and served.panel.ctl.tripped == "estop"
        assert flood_alive, "latched before the flood ends"
        assert n_open >= 990
        st, _, _ = _http(port, "GET", "/api/status")  # the panel still answers
        assert st == 200
    finally:
        flood.kill()
        flood.wait(timeout=10)


def test_stream_admission_is_capped_per_client_and_in_total(served):
    port = served.port
    url = f"ws://127.0.0.1:{port}/ws?client=same"
    a = ws_connect(url, open_timeout=10)
    b = ws_connect(url, open_timeout=10)
    with pytest.raises(InvalidStatus):  # a third stream of one client id
        ws_connect(url, open_timeout=10)
    a.close()
    b.close()
    assert _wait(lambda: not served.app.state.hub.streams, 5) is not None
    socks = []
    try:
        for k in range(srv.MAX_WS_PER_PEER):
            socks.append(ws_connect(f"ws://127.0.0.1:{port}/ws?client=c{k}", open_timeout=10))
        with pytest.raises(InvalidStatus):  # all live (they were just opened): no room
            ws_connect(f"ws://127.0.0.1:{port}/ws?client=late", open_timeout=10)
        time.sleep(srv.EVICT_S + 0.3)  # none has acknowledged a frame: the stalest goes
        late = ws_connect(f"ws://127.0.0.1:{port}/ws?client=late", open_timeout=10)
        assert "status" in json.loads(late.recv(timeout=10))
        late.close()
    finally:
        for s in socks:
            s.close()


# ---- items 4 and 12: control lives with the stream ---------------------------------------------
def test_control_taken_over_http_alone_expires_and_the_operator_takes_it_back(served):
    port = served.port
    served.panel.grace_s = 1.5
    _ok(port, "http-only", cmd="take_control")
    _sine_running(port, "http-only")
    assert _cmd(port, "operator", cmd="take_control")[0] == 422  # still within the grace
    lost = _wait(lambda: served.panel.controlling is None, 6)
    assert lost is not None and lost <= 1.5 + 0.5
    assert _wait(lambda: not served.panel.ctl.running, 6) is not None  # faded out
    _ok(port, "operator", cmd="take_control")
    _ok(port, "operator", cmd="estop")
    assert _wait(lambda: served.panel.ctl.tripped is not None, 2) is not None
    _ok(port, "operator", cmd="mode", value="configure")
    _ok(port, "operator", cmd="reset")  # nobody is locked out after an E-stop
    assert _wait(lambda: served.panel.ctl.tripped is None, 2) is not None


def test_a_controlling_client_that_stops_reading_loses_control_within_the_grace(served):
    port = served.port
    served.panel.grace_s = 2.0
    with ws_connect(f"ws://127.0.0.1:{port}/ws?client=stall", open_timeout=10,
                    close_timeout=1) as ws:
        _ok(port, "stall", cmd="take_control")
        _sine_running(port, "stall")
        t_end = time.monotonic() + 3.0
        while time.monotonic() < t_end:  # a healthy page: control kept beyond the grace
            msg = json.loads(ws.recv(timeout=5))
            ws.send(json.dumps({"ack": msg["n"]}))
        assert served.panel.controlling == "stall" and served.panel.ctl.running
        # now it stops reading (and so acknowledging), the socket left open
        lost = _wait(lambda: served.panel.controlling is None, 10)
        stopped = _wait(lambda: not served.panel.ctl.running, 10)
        print(f"\nstalled client: control lost after {lost:.2f} s, signal faded out "
              f"{stopped:.2f} s later (grace {served.panel.grace_s} s)")
        assert lost is not None and lost <= served.panel.grace_s + 0.6
        assert stopped is not None


# ---- item 2: a loop-thread exception (a full disk) trips safely ------------------------------
def test_a_full_disk_while_recording_trips_stops_the_recording_and_names_the_cause(
        served, monkeypatch):
    port, panel = served.port, served.panel
    calls = {"n": 0}
    real_append = Recorder.append

    def append(self, block):
        calls["n"] += 1
        if calls["n"] > 50:  # half a second of recording, then the disk is full
            raise OSError(errno.ENOSPC, "No space left on device")
        real_append(self, block)

    monkeypatch.setattr(Recorder, "append", append)
    _ok(port, "me", cmd="take_control")
    beat = Heartbeat(panel, "me").start()
    try:
        _sine_running(port, "me")
        name = _ok(port, "me", cmd="record_start", name="full")["file"]
        assert _wait(lambda: panel.ctl.tripped is not None, 5) is not None
        st = json.loads(_http(port, "GET", "/api/status")[2])
        assert st["trip"] == "estop" and not st["running"] and st["mode"] == "CONFIGURE"
        assert "disk full" in st["loop_error"] and st["recording"] is None
        t1 = panel.ctl.time_s
        time.sleep(0.3)
        assert panel.ctl.time_s > t1  # the loop goes on (time is not frozen)
        status, body = _cmd(port, "me", cmd="record_stop")
        assert status == 422 and "not recording" in body["error"]  # not a 500
        run = read_run(panel.runs_dir / name)
        assert run["complete"] and run["samples"] >= 50 * panel.ctl.block_ticks
        assert any("disk full" in e["message"] for e in run["events"])
        _ok(port, "me", cmd="reset")
        assert _wait(lambda: panel.ctl.tripped is None, 2) is not None
    finally:
        beat.stop()


# ---- item 7: one plan at a time ----------------------------------------------------------------
def test_a_plan_cannot_be_loaded_while_another_runs(served):
    panel = served.panel
    panel.take_control("me")
    beat = Heartbeat(panel, "me").start()
    try:
        panel.command("me", {"cmd": "plan", "name": "a.txt", "text": "8 1.5\n"})
        for m in ({"cmd": "mode", "value": "control"}, {"cmd": "manifold", "on": True},
                  {"cmd": "valve", "on": True}, {"cmd": "analysis", "value": "modal"},
                  {"cmd": "modal_start"}):
            panel.command("me", m)
        assert _wait(lambda: panel.sequencer is not None, 5) is not None
        with pytest.raises(InputError, match="abort it before loading another plan"):
            panel.command("me", {"cmd": "plan", "name": "b.txt", "text": "5 1\n6 1\n"})
        assert panel.plan_name == "a.txt" and len(panel.plan.dwells) == 1
        panel.command("me", {"cmd": "modal_abort"})
    finally:
        beat.stop()


# ---- Low: symbolic links in the runs folder are not served -----------------------------------
def test_symlinks_in_the_runs_folder_are_neither_listed_nor_served(served, tmp_path):
    runs = served.panel.runs_dir
    runs.mkdir(parents=True, exist_ok=True)
    secret = tmp_path / "secret.h5"
    secret.write_bytes(b"\x89HDF\r\n\x1a\nprivate")
    (runs / "link.h5").symlink_to(secret)
    assert _http(served.port, "GET", "/api/recordings/link.h5")[0] == 404
    listed = json.loads(_http(served.port, "GET", "/api/recordings")[2])["recordings"]
    assert listed == []
