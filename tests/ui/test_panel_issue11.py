"""Issue 11 at the panel in Chromium: motion only when asked, reloads, lost connection,
token page, units, recordings."""

import time

from hydromodal.runtime.run_reader import read_run
from tests.ui.conftest import Served


def _open(browser, url):
    ctx = browser.new_context(viewport={"width": 1500, "height": 1000})
    page = ctx.new_page()
    page.goto(url)
    page.wait_for_function("window.hm && window.hm.status && window.hm.status.time_s > 0")
    return ctx, page


def _control(page):
    page.click("#take-control")
    page.wait_for_function("window.hm.status.you_control === true")
    page.check("#mode-control")
    page.wait_for_selector("#state-control-led.on")
    page.click("#tab-control")


def test_start_with_the_valve_off_is_refused_and_switching_it_on_starts_nothing(browser,
                                                                               served):
    ctx, page = _open(browser, served.url)
    _control(page)
    page.check("#manifold")
    page.wait_for_function("window.hm.status.manifold_on === true")
    page.click("#start")
    page.wait_for_function(
        "document.getElementById('message').textContent.includes('servovalve is OFF')")
    page.check("#valve")
    page.wait_for_function("window.hm.status.valve_on === true")
    time.sleep(2.0)  # the old panel started the sine about a second after this
    assert page.evaluate("window.hm.status.running") is False
    assert abs(served.panel.ctl.status()["reference_m"]) < 1e-6
    ctx.close()


def test_valve_on_with_the_manifold_closed_says_open_the_manifold(browser, served):
    ctx, page = _open(browser, served.url)
    _control(page)
    page.click("#valve")  # refused: the page flips it back (check() would race that)
    page.wait_for_function(
        "document.getElementById('message').textContent.includes('open the manifold first')")
    page.wait_for_function("document.getElementById('valve').checked === false")
    assert served.panel.ctl.tripped is None
    ctx.close()


def test_reload_keeps_control_tab_plan_and_the_running_modal_analysis(browser, served,
                                                                       tmp_path):
    plan = tmp_path / "short-plan.txt"
    plan.write_text("8 1.5\n")
    ctx, page = _open(browser, served.url)
    page.click("#take-control")
    page.wait_for_function("window.hm.status.you_control === true")
    page.set_input_files("#plan-file", str(plan))
    page.wait_for_function("document.getElementById('n-modes').textContent === '1'")
    page.check("#mode-control")
    page.wait_for_selector("#state-control-led.on")
    page.click("#tab-control")
    page.check("#manifold")
    page.wait_for_function("window.hm.status.manifold_on === true")
    page.check("#valve")
    page.select_option("#analysis", "modal")
    page.wait_for_function("window.hm.status.analysis === 'modal'")
    page.click("#modal-start")
    page.wait_for_function("window.hm.status.modal_led === true")
    page.reload()
    page.wait_for_function("window.hm && window.hm.status && window.hm.status.you_control")
    assert page.is_visible("#pane-control") and not page.is_visible("#pane-configure")
    assert "short-plan.txt" in page.text_content("#plan-summary")
    page.wait_for_function("window.hm.status.results.length === 1", timeout=60000)
    assert page.evaluate("window.hm.status.results[0].status") == "ok"
    ctx.close()


def test_voltage_units_keep_the_generator_in_mm(browser, served):
    ctx, page = _open(browser, served.url)
    _control(page)
    page.select_option("#units", "V")
    page.fill("#amp", "10")
    page.click("#apply-signal")
    page.wait_for_function("window.hm.status.signal.amplitude_m > 0")
    assert abs(page.evaluate("window.hm.status.signal.amplitude_m") - 0.010) < 1e-12
    assert "mm" in page.text_content("#pane-control fieldset:nth-of-type(2)")
    ctx.close()


def test_recording_names_never_overwritten_and_listed_after_reload(browser, served):
    ctx, page = _open(browser, served.url)
    page.click("#take-control")
    page.wait_for_function("window.hm.status.you_control === true")
    page.fill("#rec-name", "day1")
    page.click("#rec-start")
    page.wait_for_function("window.hm.status.recording === 'day1.h5'")
    time.sleep(0.3)
    page.click("#rec-stop")
    page.wait_for_function("window.hm.status.recording === null")
    size = (served.panel.runs_dir / "day1.h5").stat().st_size
    page.click("#rec-start")
    page.wait_for_function(
        "document.getElementById('message').textContent.includes('already exists')")
    assert (served.panel.runs_dir / "day1.h5").stat().st_size == size
    page.reload()
    page.wait_for_function("document.getElementById('rec-list').textContent.includes('day1.h5')")
    ctx.close()


def test_a_recording_holds_only_its_own_events(tmp_path):
    with Served(tmp_path) as s:
        p = s.panel
        p.command("me", {"cmd": "take_control"})
        p.command("me", {"cmd": "mode", "value": "control"})  # before the recording
        p.command("me", {"cmd": "record_start", "name": "own"})
        p.command("me", {"cmd": "manifold", "on": True})
        time.sleep(0.2)
        p.command("me", {"cmd": "record_stop"})
        kinds = [e["kind"] for e in read_run(tmp_path / "runs" / "own.h5")["events"]]
    assert "state" not in kinds and "manifold" in kinds and kinds[0] == "record"


def test_token_page_instead_of_raw_json(browser, tmp_path):
    with Served(tmp_path, token="s3cret-token") as s:
        ctx = browser.new_context()
        page = ctx.new_page()
        page.goto(f"http://127.0.0.1:{s.port}/")
        assert page.is_visible("#token") and "access token" in page.content()
        page.fill("#token", "s3cret-token")
        page.click("button[type=submit]")
        page.wait_for_function("window.hm && window.hm.status && window.hm.status.time_s > 0")
        ctx.close()


def test_lost_connection_is_shown_at_once(browser, tmp_path):
    with Served(tmp_path) as s:
        ctx, page = _open(browser, s.url)
        assert not page.is_visible("#disconnected")
        s.server.should_exit = True  # the server dies
        t0 = time.monotonic()
        page.wait_for_selector("#disconnected", state="visible", timeout=5000)
        assert time.monotonic() - t0 < 3.0
        assert "hardware E-stop" in page.text_content("#disconnected")
        assert page.evaluate("document.body.classList.contains('disconnected')")
        assert "unavailable" in page.get_attribute("#estop", "class")
        page.keyboard.press("Escape")
        page.wait_for_function(
            "document.getElementById('message').textContent.includes('hardware E-stop')")
        ctx.close()


def test_unstable_gains_need_an_explicit_confirmation(browser, served):
    ctx, page = _open(browser, served.url)
    _control(page)
    page.fill("#kp", "1000")
    page.once("dialog", lambda d: d.dismiss())
    page.click("#apply-gains")
    page.wait_for_function(
        "document.getElementById('message').textContent.includes('ultimate gain')")
    time.sleep(0.3)
    assert served.panel.ctl.status()["kp"] != 1000.0
    page.once("dialog", lambda d: d.accept())
    page.click("#apply-gains")
    page.wait_for_function("window.hm.status.kp === 1000")
    ctx.close()


def test_panel_modal_start_runs_the_preflight(tmp_path):
    from hydromodal.config import RigConfig
    from hydromodal.errors import InputError
    from hydromodal.rig.simulate import with_gains
    from hydromodal.ui.panel import Panel

    # 10 Hz at 450 kg with the 0 kg gains fixed: far over before compensation
    panel = Panel(with_gains(RigConfig(), kp=2.9).with_load_mass(450), runs_dir=tmp_path,
                  realtime=False)
    for m in ({"cmd": "take_control"}, {"cmd": "plan", "name": "p.txt", "text": "10 1.27\n"},
              {"cmd": "mode", "value": "control"}, {"cmd": "manifold", "on": True},
              {"cmd": "valve", "on": True}, {"cmd": "analysis", "value": "modal"}):
        panel.command("me", m)
    panel.ctl.advance(0.2)
    try:
        panel.command("me", {"cmd": "modal_start"})
    except InputError as exc:
        assert "pre-flight" in str(exc) and "short" in str(exc)
    else:
        raise AssertionError("modal start not refused")
    assert not panel._modal_requested
