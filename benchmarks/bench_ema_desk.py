"""The EMA page's test beside the panel's paced loop: what the background test costs the
controller view's loop (late blocks, the wall clock kept) and its own wall time.

The panel runs its paced loop on the exciter-alone twin (CONFIGURE, at rest) while the
desk runs a footbridge EMA (1-10 Hz, 0.05 Hz lines, no rest record, no dwells) in its
background thread, as the EMA page starts it.  Prints figures; asserts nothing.

Run: ``.venv/bin/python benchmarks/bench_ema_desk.py [--spacing 0.05]``
"""

from __future__ import annotations

import argparse
import tempfile
import time

from hydromodal.config import RigConfig
from hydromodal.ema.desk import EmaDesk
from hydromodal.plant.structure import default_structure_path, load_structure
from hydromodal.ui.panel import Panel


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spacing", type=float, default=0.05, help="multisine line spacing [Hz]")
    args = ap.parse_args()
    cfg = RigConfig()
    with tempfile.TemporaryDirectory() as runs:
        panel = Panel(cfg, runs_dir=runs)
        desk = EmaDesk(cfg, runs)
        panel.jobs.append(desk)
        panel.start()
        while panel.ctl.time_s < 2.0:  # compiled and paced
            time.sleep(0.1)
        t = panel.ctl.timing
        o0, r0, w0 = t.overruns, panel.ctl.time_s, time.time()
        time.sleep(10.0)
        print(f"panel idle: {time.time() - w0:.1f} s wall, {panel.ctl.time_s - r0:.1f} s of "
              f"its rig time, {t.overruns - o0} late blocks")
        st = load_structure(default_structure_path())
        req = {"f_lo_hz": 1.0, "f_hi_hz": 10.0, "budget_s": 36000.0,
               "line_spacing_hz": args.spacing, "dwell": False, "survey": "auto",
               "rest_s": 0.0}
        o0, r0, w0 = t.overruns, panel.ctl.time_s, time.time()
        job = desk.start(st, default_structure_path().read_text(), req, "bench")
        job.thread.join()
        wall = time.time() - w0
        print(f"EMA ({job.state}): {job.rig_time_s:.0f} s of rig time in {wall:.1f} s wall "
              f"({job.rig_time_s / wall:.1f}x real time); meanwhile the panel's loop: "
              f"{panel.ctl.time_s - r0:.1f} s of its rig time, {t.overruns - o0} late blocks")
        panel.close()


if __name__ == "__main__":
    main()
