"""The EMA page in headless Chromium (issue 23): a whole EMA of the footbridge from the
page -- upload, pre-flight, start, progress, a reload and a second tab in the middle,
results, the animated mode shapes, downloads, a past run identified again.

The test uses a short test of the footbridge (lines 0.05 Hz apart: 40 s periods, no rest
record, no dwells: ~160 s of rig time, under a minute of wall time on the twin).  The
animation's frame rate is measured in the page and printed (never asserted: wall time).
Screenshots go to ``$HYDROMODAL_SCREENSHOTS`` when set (docs/img), else the test's folder.
"""

import os
import time
from pathlib import Path

import numpy as np

from hydromodal.plant.structure import default_structure_path


def _shots(tmp_path: Path) -> Path:
    d = Path(os.environ.get("HYDROMODAL_SCREENSHOTS") or tmp_path)
    d.mkdir(parents=True, exist_ok=True)
    return d


def _open_ema(browser, served):
    ctx = browser.new_context(viewport={"width": 1500, "height": 1250}, accept_downloads=True)
    page = ctx.new_page()
    page.goto(served.url)
    page.wait_for_function("window.hm && window.hm.status && window.hmEma && window.hmEma.ready")
    page.click("#view-btn-ema")
    return ctx, page


def _grid_geometry(nx=20, ny=10):
    """A 200-point plate: sensors on a grid, lines along both directions, a bending shape."""
    pts = [{"name": "X", "kind": "exciter", "node": 1000, "direction": 3,
            "xyz": [0.5, 0.5, 0.0]}]
    names = []
    for j in range(ny):
        for i in range(nx):
            n = f"P{i}_{j}"
            names.append(n)
            pts.append({"name": n, "kind": "sensor", "node": len(names), "direction": 3,
                        "xyz": [float(i), float(j), 0.0]})
    lines = [[f"P{i}_{j}" for i in range(nx)] for j in range(ny)]
    lines += [[f"P{i}_{j}" for j in range(ny)] for i in range(nx)]
    shape = [float(np.sin(np.pi * (i + 0.5) / nx) * np.sin(np.pi * (j + 0.5) / ny))
             for j in range(ny) for i in range(nx)]
    return {"name": "plate", "has_geometry": True, "driving_point_sensor": None,
            "points": pts, "lines": lines}, names, shape


def test_whole_ema_of_the_footbridge_from_the_page(browser, served_ema, tmp_path):
    shots = _shots(tmp_path)
    ctx, page = _open_ema(browser, served_ema)
    page.click("#take-control")
    page.wait_for_function("window.hm.status.you_control === true")
    # upload the footbridge's file: its wireframe is shown at once
    page.set_input_files("#ema-file", str(default_structure_path()))
    page.wait_for_function("document.getElementById('ema-structure-summary').textContent"
                           ".includes('geometry of 11 points, 7 lines')")
    for sel, v in (("#ema-lo", "1"), ("#ema-hi", "10"), ("#ema-spacing", "0.05"),
                   ("#ema-budget", "300"), ("#ema-rest", "0")):
        page.fill(sel, v)
    page.uncheck("#ema-dwell")
    # pre-flight: the plan, nothing moves
    page.click("#ema-preflight")
    page.wait_for_function("document.getElementById('ema-plan').textContent.includes('at most')")
    plan = page.text_content("#ema-plan")
    assert "180 lines, period 40 s" in plan and "budget 300 s" in plan
    assert served_ema.desk.job is None
    page.click("#ema-start")
    page.wait_for_function("window.hmEma.job && window.hmEma.job.state === 'running'")
    t_start = time.monotonic()
    # the FRFs fill in while it runs
    page.wait_for_function("window.hmEma.live && window.hmEma.live.frequency_hz && "
                           "window.hmEma.live.frequency_hz.length === 180", timeout=120_000)
    page.wait_for_function("window.hmEma.job.rig_time_s > 60", timeout=120_000)
    page.screenshot(path=str(shots / "ema-page-running.png"))
    used = float(page.text_content("#ema-rig-used"))
    assert 0 < used <= 300
    # a reload in the middle: the same client, still in control, the test still running
    page.reload()
    page.wait_for_function("window.hmEma && window.hmEma.ready && window.hmEma.job && "
                           "window.hmEma.job.state === 'running'")
    page.wait_for_function("window.hm.status && window.hm.status.you_control === true")
    assert page.is_visible("#view-ema")  # the view is kept over the reload
    # a second tab (another browser): it sees the test, may not abort it
    ctx2, page2 = _open_ema(browser, served_ema)
    page2.wait_for_function("window.hmEma.job && window.hmEma.job.state === 'running'")
    page2.click("#ema-abort")
    page2.wait_for_function("document.getElementById('message').textContent"
                            ".includes('take control first')")
    ctx2.close()
    assert served_ema.desk.job.state == "running"
    # the results
    page.wait_for_function("window.hmEma.job.state === 'finished' && window.hmEma.result",
                           timeout=170_000)
    wall = time.monotonic() - t_start
    rows = page.locator("#ema-modes tbody tr")
    assert rows.count() == 4
    freqs = [float(rows.nth(k).locator("td").nth(1).text_content()) for k in range(4)]
    np.testing.assert_allclose(freqs, [1.85, 3.40, 6.90, 8.70], rtol=1e-3)
    assert [rows.nth(k).locator("td").nth(5).text_content() for k in range(4)] == ["high"] * 4
    mac = page.evaluate("window.hmEma.result.mac")
    np.testing.assert_allclose(np.diag(mac), 1.0, atol=1e-9)
    assert np.max(np.abs(np.array(mac) - np.eye(4))) < 0.1  # the footbridge's shapes differ
    assert len(page.evaluate("window.hmEma.result.stabilisation.order")) > 20
    # the mode shapes move on the wireframe: torsion 1, edge B against edge A
    rows.nth(1).click()
    page.wait_for_function("window.hmEma.mode === 1")
    page.fill("#ema-amp", "80")
    img1 = page.locator("#ema-wire").screenshot()
    time.sleep(0.4)
    img2 = page.locator("#ema-wire").screenshot()
    assert img1 != img2
    shape = page.evaluate("window.hmEma.result.modes[1].shape")
    assert shape[1] * shape[4] < 0  # A2 and B2 opposite
    page.screenshot(path=str(shots / "ema-page-mode.png"))
    time.sleep(1.5)
    fps7 = page.evaluate("window.hmEma.fps")
    # the 200-point plate, measured in the same page
    g, names, sh = _grid_geometry()
    b200 = page.evaluate("([g, n, s]) => window.hmEma.bench(g, n, s, 3000)", [g, names, sh])
    b7 = page.evaluate("([g, n, s]) => window.hmEma.bench(g, n, s, 3000)",
                       [page.evaluate("window.hmEma.structure.geometry"),
                        page.evaluate("window.hmEma.structure.sensors"), shape])
    print(f"\nEMA page: the test took {wall:.0f} s of wall time; animation "
          f"{fps7:.0f} fps (footbridge, 11 points, live); bench: footbridge "
          f"{b7['fps']:.0f} fps ({b7['draw_ms']:.2f} ms per frame), 200-point plate "
          f"{b200['fps']:.0f} fps ({b200['draw_ms']:.2f} ms per frame)")
    assert b200["points"] == 201 and b200["frames"] > 3
    _downloads(page, tmp_path)
    # the past run, identified again over another range without the rig
    page.click("#ema-runs a.ema-run")
    page.wait_for_function("window.hmEma.opened")
    page.fill("#ema-re-lo", "1.5")
    page.fill("#ema-re-hi", "5")
    page.click("#ema-reidentify")
    page.wait_for_function("document.getElementById('ema-opened').textContent"
                           ".includes('2 modes in 1.5')")
    assert page.locator("#ema-modes tbody tr").count() == 2
    ctx.close()


def _downloads(page, tmp_path):
    """Report, ema.h5 and UFF (with the wireframe) downloaded from the page's links."""
    got = {}
    for k in ("report", "emah5", "uff"):
        with page.expect_download() as dl:
            page.click(f"#ema-dl-{k}")
        p = tmp_path / dl.value.suggested_filename
        dl.value.save_as(p)
        got[k] = p
    assert "footbridge" in got["report"].read_text()
    import h5py
    import pyuff

    with h5py.File(got["emah5"]) as f:
        assert f["frf/frequency_hz"].shape[0] >= 180
    types = [s["type"] for s in pyuff.UFF(str(got["uff"])).read_sets()]
    assert types[:8] == [15] + [82] * 7 and types.count(55) == 4


def test_estop_on_the_ema_view_stops_the_test(browser, served_ema):
    """Esc on the EMA view while a test runs: the test's rig trips (0 V, manifold
    closed), the page says so, the header's modal LED goes out; a new test is refused
    until the trip is reset on the controller view."""
    ctx, page = _open_ema(browser, served_ema)
    page.click("#take-control")
    page.wait_for_function("window.hm.status.you_control === true")
    for sel, v in (("#ema-lo", "1.5"), ("#ema-hi", "4"), ("#ema-spacing", "0.1"),
                   ("#ema-budget", "200"), ("#ema-rest", "0")):
        page.fill(sel, v)
    page.uncheck("#ema-dwell")
    page.click("#ema-start")
    page.wait_for_function("window.hmEma.job && window.hmEma.job.rig && "
                           "window.hmEma.job.rig.manifold_on && window.hmEma.job.rig_time_s > 5",
                           timeout=120_000)
    page.wait_for_selector("#modal-led.on")  # the header shows a modal test running
    assert "manifold ON" in page.text_content("#ema-rig")
    page.keyboard.press("Escape")
    page.wait_for_function("window.hmEma.job.state === 'tripped'", timeout=30_000)
    job = served_ema.desk.job
    assert job.ctl.tripped == "estop" and job.ctl.cs.u == 0.0 and not job.ctl.manifold_on
    assert "TRIP: estop" in page.text_content("#ema-rig")
    page.wait_for_function("!document.getElementById('modal-led').classList.contains('on')")
    page.click("#ema-start")
    page.wait_for_function("document.getElementById('message').textContent"
                           ".includes('a trip is latched')")
    ctx.close()
