"""Issue 24 in Chromium: a foreign page cannot read or drive the panel, a duplicated tab
does not share control, the page's E-stop has its own route, a tab that is closed gives
control back."""

import http.server
import threading
import time

from tests.ui.conftest import _free_port
from tests.ui.test_panel_browser import _open, _start_sine

FOREIGN = """<!doctype html><html><body><script>
window.results = {ws: "pending", wsMessages: 0, post: "pending"};
const ws = new WebSocket("ws://127.0.0.1:%(port)d/ws?client=foreign");
ws.onmessage = () => { window.results.wsMessages += 1; window.results.ws = "open"; };
ws.onclose = () => { if (window.results.ws === "pending") window.results.ws = "closed"; };
fetch("http://127.0.0.1:%(port)d/api/command", {method: "POST", mode: "no-cors",
  headers: {"Content-Type": "text/plain"}, body: JSON.stringify({cmd: "take_control"})})
  .then(() => window.results.post = "sent", () => window.results.post = "failed");
</script></body></html>"""


def _foreign_site(panel_port):
    html = (FOREIGN % {"port": panel_port}).encode()

    class H(http.server.BaseHTTPRequestHandler):
        def do_GET(self):
            self.send_response(200)
            self.send_header("Content-Type", "text/html")
            self.send_header("Content-Length", str(len(html)))
            self.end_headers()
            self.wfile.write(html)

        def log_message(self, *a):
            pass

    port = _free_port()
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", port), H)
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    return httpd, port


def test_a_foreign_page_can_neither_read_the_stream_nor_take_control(browser, served):
    httpd, port = _foreign_site(served.port)
    try:
        ctx = browser.new_context()
        page = ctx.new_page()
        page.goto(f"http://127.0.0.1:{port}/")  # another origin (another port)
        page.wait_for_function("window.results.ws !== 'pending' && "
                               "window.results.post !== 'pending'", timeout=15000)
        time.sleep(0.5)
        res = page.evaluate("window.results")
        assert res["ws"] == "closed" and res["wsMessages"] == 0, res
        assert served.panel.controlling is None
        ctx.close()
    finally:
        httpd.shutdown()


def test_a_duplicated_tab_is_another_client_and_closing_it_keeps_control(browser, served):
    served.panel.grace_s = 2.0
    ctx, page = _open(browser, served)
    _start_sine(page, amp="2", freq="1")
    with ctx.expect_page() as info:
        page.evaluate("window.open(location.href)")  # the session storage is copied
    dup = info.value
    dup.wait_for_function("window.hm && window.hm.status && window.hm.status.time_s > 0")
    assert dup.evaluate("window.hm.client") != page.evaluate("window.hm.client")
    assert dup.evaluate("window.hm.status.you_control") is False
    assert page.evaluate("window.hm.status.you_control") is True
    dup.close()
    time.sleep(served.panel.grace_s + 1.5)  # the old panel faded the original's sine here
    assert page.evaluate("window.hm.status.you_control") is True
    assert served.panel.ctl.running and served.panel.controlling == page.evaluate(
        "window.hm.client")
    # the page's E-stop goes to its own route and latches
    page.click("#estop")
    page.wait_for_function("window.hm.status.trip === 'estop'", timeout=5000)
    ctx.close()


def test_closing_the_controlling_tab_gives_control_back_within_the_grace(browser, served):
    served.panel.grace_s = 2.0
    ctx, page = _open(browser, served)
    _start_sine(page, amp="2", freq="1")
    ctx.close()
    t0 = time.monotonic()
    while served.panel.controlling is not None and time.monotonic() - t0 < 10:
        time.sleep(0.05)
    lost = time.monotonic() - t0
    assert served.panel.controlling is None and lost <= 2.0 + 0.6, lost
    ctx2, page2 = _open(browser, served)
    page2.click("#take-control")
    page2.wait_for_function("window.hm.status.you_control === true")
    ctx2.close()
