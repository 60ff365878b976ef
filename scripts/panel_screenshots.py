"""Screenshots of the front panel's two tabs during a modal test (for docs/).

Run: ``.venv/bin/python scripts/panel_screenshots.py docs``
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from playwright.sync_api import sync_playwright  # noqa: E402

from tests.ui.conftest import CHROMIUM_ARGS, Served, chromium_path  # noqa: E402


def main(out: str) -> None:
    out_p = Path(out)
    with tempfile.TemporaryDirectory() as tmp, Served(Path(tmp)) as s, sync_playwright() as p:
        b = p.chromium.launch(executable_path=chromium_path(), headless=True, args=CHROMIUM_ARGS)
        page = b.new_page(viewport={"width": 1500, "height": 1050})
        page.goto(s.url)
        page.wait_for_function("window.hm && window.hm.status && window.hm.status.time_s > 0")
        page.click("#take-control")
        plan = Path(tmp) / "plan.txt"
        plan.write_text("# demo plan\n3 5\n5 3\n8 1.5\n")
        page.set_input_files("#plan-file", str(plan))
        page.wait_for_function("document.getElementById('n-modes').textContent === '3'")
        page.check("#mode-control")
        page.wait_for_selector("#state-control-led.on")
        page.screenshot(path=str(out_p / "panel-configure.png"))
        page.click("#tab-control")
        page.check("#manifold")
        page.check("#valve")
        page.select_option("#analysis", "modal")
        page.wait_for_function("window.hm.status.analysis === 'modal'")
        page.click("#modal-start")
        page.wait_for_function("window.hm.status.results.length >= 1", timeout=60000)
        time.sleep(1.5)
        page.screenshot(path=str(out_p / "panel-control.png"))
        b.close()


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "docs")
