"""The `hydromodal serve` command as a user starts it: loopback default, token elsewhere."""

import json
import re
import signal
import subprocess
import sys
import time
import urllib.error
import urllib.request

from tests.conftest import default_sigint
from tests.ui.conftest import _free_port


def _start(*args):
    p = subprocess.Popen([sys.executable, "-m", "hydromodal.cli", "serve", *args],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=default_sigint)
    lines = []
    t0 = time.monotonic()
    while time.monotonic() - t0 < 60:
        line = p.stdout.readline()
        lines.append(line)
        if "front panel on" in line and ("127.0.0.1" in line or "token" in "".join(lines)):
            if "0.0.0.0" in line:
                lines.append(p.stdout.readline())  # the token line
            break
    return p, "".join(lines)


def _get(url):
    t0 = time.monotonic()
    while True:
        try:
            with urllib.request.urlopen(url, timeout=5) as r:
                return r.status, json.loads(r.read())
        except urllib.error.HTTPError as e:
            return e.code, None
        except OSError:
            if time.monotonic() - t0 > 30:
                raise
            time.sleep(0.2)


def test_serve_on_loopback_needs_no_token(tmp_path):
    port = _free_port()
    p, out = _start("--port", str(port), "--runs-dir", str(tmp_path / "runs"))
    try:
        assert f"http://127.0.0.1:{port}/" in out and "token" not in out
        code, body = _get(f"http://127.0.0.1:{port}/api/status")
        assert code == 200 and body["mode"] == "CONFIGURE"
    finally:
        p.send_signal(signal.SIGINT)
        p.wait(timeout=20)


def test_serve_elsewhere_prints_a_token_and_refuses_requests_without_it(tmp_path):
    port = _free_port()
    p, out = _start("--host", "0.0.0.0", "--port", str(port), "--runs-dir",
                    str(tmp_path / "runs"))
    try:
        m = re.search(r"access token \(required for every request\): (\S+)", out)
        assert m, out
        token = m.group(1)
        code, _ = _get(f"http://127.0.0.1:{port}/api/status")
        assert code == 403
        code, body = _get(f"http://127.0.0.1:{port}/api/status?token={token}")
        assert code == 200 and body["trip"] is None
    finally:
        p.send_signal(signal.SIGINT)
        p.wait(timeout=20)


def test_serve_on_all_interfaces_prints_reachable_addresses(tmp_path):
    port = _free_port()
    p, out = _start("--host", "0.0.0.0", "--port", str(port), "--runs-dir",
                    str(tmp_path / "runs"))
    try:
        line = [ln for ln in out.splitlines() if "front panel on" in ln][0]
        assert "0.0.0.0" not in line and f"http://127.0.0.1:{port}/?token=" in line
    finally:
        p.send_signal(signal.SIGINT)
        p.wait(timeout=20)


def _post(port, msg, client="op"):
    req = urllib.request.Request(f"http://127.0.0.1:{port}/api/command",
                                 data=json.dumps(msg).encode(), method="POST",
                                 headers={"Content-Type": "application/json",
                                          "X-Client": client})
    with urllib.request.urlopen(req, timeout=20) as r:
        return json.loads(r.read())


def _recording_serve(tmp_path):
    port = _free_port()
    p, out = _start("--port", str(port), "--runs-dir", str(tmp_path / "runs"))
    _get(f"http://127.0.0.1:{port}/api/status")
    assert _post(port, {"cmd": "take_control"})["ok"]
    name = _post(port, {"cmd": "record_start", "name": "killed"})["file"]
    assert _post(port, {"cmd": "mode", "value": "control"})["ok"]
    time.sleep(1.5)  # the events are flushed with the samples (every 0.5 s)
    return p, tmp_path / "runs" / name


def test_sigkill_keeps_the_panel_recordings_events(tmp_path):
    from hydromodal.runtime.run_reader import read_run

    p, path = _recording_serve(tmp_path)
    p.kill()
    p.wait(timeout=20)
    run = read_run(path)
    kinds = [e["kind"] for e in run["events"]]
    assert "record" in kinds, kinds  # written as it happened, not at close
    assert not run["complete"] and run["samples"] > 0


def test_sigterm_ends_serve_like_ctrl_c(tmp_path):
    from hydromodal.runtime.run_reader import read_run

    p, path = _recording_serve(tmp_path)
    t0 = time.monotonic()
    p.send_signal(signal.SIGTERM)
    code = p.wait(timeout=30)
    run = read_run(path)
    assert code == 0 and run["complete"], (code, p.stderr.read()[-2000:])
    assert len(run["events"]) >= 2 and time.monotonic() - t0 < 30


def test_serve_open_a_past_ema_run(tmp_path):
    """`hydromodal serve --open RUN`: the EMA page lists that run's folder and opens it;
    a file that is no run is refused before anything starts (exit 2, one line)."""
    from tests.ema.test_desk import _run_file

    bad = tmp_path / "nothing"
    bad.mkdir()
    r = subprocess.run([sys.executable, "-m", "hydromodal.cli", "serve", "--open", str(bad)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "ema.h5: no such file" in r.stderr
    assert r.stderr.strip().count("\n") == 0 and "Traceback" not in r.stderr
    run = _run_file(tmp_path / "old")
    port = _free_port()
    p, out = _start("--port", str(port), "--open", str(run / "ema.h5"))
    try:
        code, body = _get(f"http://127.0.0.1:{port}/api/ema/runs")
        assert code == 200 and body["initial_run"] == "ema-past"
        assert [x["name"] for x in body["runs"]] == ["ema-past"]
        req = urllib.request.Request(f"http://127.0.0.1:{port}/api/ema/open", method="POST",
                                     data=json.dumps({"run": "ema-past"}).encode(),
                                     headers={"Content-Type": "application/json"})
        with urllib.request.urlopen(req, timeout=60) as resp:
            view = json.loads(resp.read())
        assert [round(m["frequency_hz"], 2) for m in view["modes"]] == [1.85, 3.4, 6.9, 8.7]
    finally:
        p.send_signal(signal.SIGINT)
        p.wait(timeout=20)
