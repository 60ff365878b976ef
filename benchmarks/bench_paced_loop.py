"""Paced control loop at 5 kHz: measured sample periods, p99 jitter and overruns.

The hardware path: the runner calls rig.read() -> compiled tick -> rig.write() once per
sample, paced by busy-waiting on perf_counter deadlines (on NI hardware the driver's
hardware-timed read paces instead).  The rig is the simulated one, integrated one
sample at a time; a 2 Hz, 10 mm sine runs throughout.  Prints figures; asserts nothing.

Run: ``.venv/bin/python benchmarks/bench_paced_loop.py [--seconds 60] [--rate 5000]``
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time

from hydromodal.config import RigConfig
from hydromodal.control.params import Signal
from hydromodal.runtime.controller import Controller


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--rate", type=float, default=5000.0)
    args = ap.parse_args()
    cfg = RigConfig()
    cfg = dataclasses.replace(cfg, controller=dataclasses.replace(cfg.controller,
                                                                  rate_hz=args.rate))
    cfg.validate()
    # warm up the compiled functions outside the paced run
    warm = Controller.on_twin(cfg, per_sample=True)
    warm.advance(0.05)
    ctl = Controller.on_twin(cfg, per_sample=True, realtime=True)
    ctl.advance(0.1)
    ctl.start_motion()
    ctl.advance(0.3)
    ctl.set_signal(Signal("sine", 0.01, 2.0))
    ctl.start_signal()
    w0 = time.perf_counter()
    ctl.advance(args.seconds)
    wall = time.perf_counter() - w0
    ctl.stop_signal()
    ctl.run_until(lambda c: not c.running, 3.0)
    nominal = 1.0 / args.rate
    st = ctl.timing.period_stats(nominal)
    print(f"machine: {os.cpu_count()} cores; paced per-sample loop, simulated rig")
    print(f"rate {args.rate:g} Hz (period {nominal * 1e6:.0f} us), {args.seconds:g} s paced, "
          f"wall {wall:.2f} s")
    print(f"periods: n {st['samples']}, mean {st['mean_us']:.2f} us, std {st['std_us']:.2f} us, "
          f"p50 {st['p50_us']:.1f} us, p99 {st['p99_us']:.1f} us, p99.9 {st['p999_us']:.1f} us, "
          f"max {st['max_us']:.1f} us")
    print(f"p99 jitter |period - nominal|: {st['p99_jitter_us']:.1f} us")
    print(f"overruns (a sample started more than one period late): {ctl.timing.overruns}, "
          f"max lateness {ctl.timing.max_lateness_s * 1e3:.3f} ms")
    print(f"trip: {ctl.tripped}")


if __name__ == "__main__":
    main()
