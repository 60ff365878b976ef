"""End-to-end tests of the front panel in headless Chromium (Playwright)."""

import time

import numpy as np
import pytest

from hydromodal.control.tick import CONFIGURE


def _open(browser, served):
    ctx = browser.new_context(viewport={"width": 1500, "height": 1000})
    page = ctx.new_page()
    page.goto(served.url)
    page.wait_for_function("window.hm && window.hm.status && window.hm.status.time_s > 0")
    return ctx, page


def _start_sine(page, amp="10", freq="2"):
    page.click("#take-control")
    page.wait_for_function("window.hm.status.you_control === true")
    page.check("#mode-control")
    page.wait_for_selector("#state-control-led.on")
    page.click("#tab-control")
    page.check("#manifold")
    page.check("#valve")
    page.fill("#amp", amp)
    page.fill("#freq", freq)
    page.click("#start")
    page.wait_for_function("window.hm.status.running === true")


def test_run_a_sine_see_it_move_then_estop(browser, served, tmp_path):
    ctx, page = _open(browser, served)
    _start_sine(page)
    page.wait_for_function(
        "(() => { const f = window.hm.data.fb.slice(-400);"
        " return f.length > 100 && Math.max(...f) - Math.min(...f) > 0.015; })()",
        timeout=15000)
    img1 = page.locator("#chart-pos").screenshot()
    time.sleep(0.5)
    img2 = page.locator("#chart-pos").screenshot()
    assert img1 != img2  # the chart moves
    assert abs(float(page.text_content("#command-value"))) > 0.0
    page.screenshot(path=str(tmp_path / "control.png"))
    page.click("#estop")
    page.wait_for_function("window.hm.status.trip === 'estop'")
    page.wait_for_selector("#state-configure-led.on")
    page.wait_for_function("document.getElementById('command-value').textContent === '0.000'")
    assert "TRIP: estop" in page.text_content("#trip")
    assert served.panel.ctl.cs.u == 0.0 and served.panel.ctl.state == "CONFIGURE"
    assert not page.locator("#manifold-led").get_attribute("class").endswith(" on")
    assert "emergency stop" in page.text_content("#events")
    ctx.close()


def test_escape_key_is_the_estop_shortcut(browser, served):
    ctx, page = _open(browser, served)
    _start_sine(page, "5", "3")
    page.keyboard.press("Escape")
    page.wait_for_function("window.hm.status.trip === 'estop'")
    ctx.close()


def test_stream_at_1000_hz_is_live(browser, served):
    ctx, page = _open(browser, served)
    _start_sine(page, "5", "5")
    page.fill("#stream-rate", "1000")
    page.click("#stream-rate-set")
    page.wait_for_function("window.hm.status.stream_hz === 1000")
    time.sleep(3.0)
    lat = page.evaluate("window.hm.latencyMs")
    rate = page.evaluate("(() => { const t = window.hm.data.t; const n = t.length;"
                         " return (n - 1 - (n - 1001)) / (t[n-1] - t[n-1001]); })()")
    assert rate == pytest.approx(1000, rel=0.02)
    # the latency itself is wall time (a benchmark figure, not a test): here only that the
    # stream is live, not stalled (a loaded 2-core machine shows ~2 s, an idle one ~50 ms)
    assert 0 < lat < 10_000
    ctx.close()


def test_bad_plan_upload_shows_line_errors(browser, served, tmp_path):
    ctx, page = _open(browser, served)
    page.click("#take-control")
    page.wait_for_function("window.hm.status.you_control === true")
    bad = tmp_path / "bad.txt"
    bad.write_text("# plan\n2 10\n3 abc\n4 100\n")
    page.set_input_files("#plan-file", str(bad))
    page.wait_for_selector("#plan-errors li")
    items = page.locator("#plan-errors li").all_text_contents()
    assert items[0].startswith("line 3: not two numbers")
    assert any(i.startswith("line 4:") and "m/s^2" in i for i in items)
    assert "refused" in page.text_content("#plan-summary")
    assert served.panel.plan is None
    good = tmp_path / "good.txt"
    good.write_text("5 2\n6 1\n")
    page.set_input_files("#plan-file", str(good))
    page.wait_for_function(
        "document.getElementById('plan-summary').textContent.includes('2 modes')")
    page.wait_for_function("document.getElementById('n-modes').textContent === '2'")
    page.screenshot(path=str(tmp_path / "configure.png"))
    ctx.close()


def test_out_of_range_gain_refused_with_limit_and_nothing_changes(browser, served):
    ctx, page = _open(browser, served)
    page.click("#take-control")
    page.wait_for_function("window.hm.status.you_control === true")
    page.click("#tab-control")
    kp_before = served.panel.ctl.cp.pid.kp
    page.fill("#kp", "-5")
    page.click("#apply-gains")
    page.wait_for_function("document.getElementById('message').textContent.includes('outside')")
    assert "kp: Kp = -5 outside (0, 1000]" in page.text_content("#message")
    assert served.panel.ctl.cp.pid.kp == kp_before
    ctx.close()


def test_second_browser_cannot_take_control(browser, served):
    ctx1, page1 = _open(browser, served)
    page1.click("#take-control")
    page1.wait_for_function("window.hm.status.you_control === true")
    ctx2, page2 = _open(browser, served)
    page2.click("#take-control")
    page2.wait_for_function(
        "document.getElementById('message').textContent.includes('another client has control')")
    page2.check("#mode-control")
    page2.wait_for_function("document.getElementById('message').textContent.includes('read-only')")
    assert served.panel.ctl.cp.mode == CONFIGURE
    assert "read-only" in page2.text_content("#control-owner")
    ctx1.close()
    ctx2.close()


def test_controlling_client_lost_during_motion_ramps_out_and_holds(browser, served):
    refs = []
    served.panel.ctl.add_listener(lambda b: refs.append(b[1].copy()))
    ctx, page = _open(browser, served)
    _start_sine(page, "10", "2")
    time.sleep(2.0)
    ctx.close()  # the operator's browser disappears
    t0 = time.monotonic()
    while served.panel.ctl.running and time.monotonic() - t0 < 10:
        time.sleep(0.1)
    ctl = served.panel.ctl
    assert not ctl.running and ctl.state == "CONTROL" and ctl.tripped is None
    assert served.panel.controlling is None
    r = np.concatenate(refs)
    # no step: the reference moved at most one sample's worth of the sine's slope
    assert np.max(np.abs(np.diff(r))) < 0.010 * 2 * np.pi * 2 / 5000 * 1.05
    assert abs(r[-1]) < 1e-6  # at rest, holding the offset
    assert any("client lost" in e.message for e in ctl.events)
