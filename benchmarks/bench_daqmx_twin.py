"""The NI-DAQmx code path on the fake driver (``--rig daqmx-twin``): speed and jitter.

1. As fast as possible: microseconds per sample of the whole direct loop (wait for the
   sample clock, AI read, E-stop read, compiled tick, AO write, fake + twin behind it)
   and per sample of the outer loop (block of buffered AI, tick per sample, buffered AO);
   then both again with the twin standing on the footbridge structure (``ema run
   --rig daqmx-twin``: load cell and six accelerometers, IEPE on the outer loop).
2. Paced to the wall clock (the fake's sample clock follows ``perf_counter``): the host's
   period between successive sample returns at 1 kHz and 5 kHz, its jitter and the late
   samples the fake reported.  This measures *this host running the fake*, not a real
   device: a real HW-timed single-point loop's jitter is set by the driver and the OS.
3. The driver path itself, per sample of the direct loop (AI read of every channel, the
   E-stop DI read, the command AO write): nidaqmx 1.7's own ``Task`` and stream
   reader/writer classes over a stub interpreter (``rig/daqmx/stubinterp.py``, as
   nidaqmx's unit tests replace the library), today's ``Task.read``/``Task.write``
   beside the stream path the backends use (target: <= 40 us per sample at 5 kHz, of
   the 200 us period).  The C library's own time is not in it (there is none here).

Run: ``.venv/bin/python benchmarks/bench_daqmx_twin.py [--seconds S]``.  Prints figures;
asserts nothing.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from hydromodal.config import load_config
from hydromodal.control.params import Signal
from hydromodal.rig.daqmx import channel_map_for, make_rig
from hydromodal.runtime.controller import Controller


def _moving(ctl: Controller) -> None:
    ctl.advance(0.1)
    ctl.start_motion()
    ctl.advance(0.3)
    ctl.set_signal(Signal("sine", 0.004, 4.0))
    ctl.start_signal()
    ctl.advance(0.5)


def unpaced(topology: str, seconds: float, structure=None) -> None:
    cfg = load_config(None)
    chmap = channel_map_for(None, cfg, "daqmx-twin", topology, structure=structure)
    rig, hw = make_rig("daqmx-twin", cfg, chmap, structure=structure)
    ctl = Controller(cfg, rig=rig)
    _moving(ctl)
    n0, t0 = ctl.timing.ticks, time.perf_counter()
    ctl.advance(seconds)
    w = time.perf_counter() - t0
    n = ctl.timing.ticks - n0
    on = f" on {structure.name} ({len(rig.extra_fields)} extra AI)" if structure else ""
    print(f"unpaced {topology:>6}{on}: {n} samples in {w:.2f} s = {w / n * 1e6:.1f} us/sample "
          f"({n / w / cfg.controller.rate_hz:.2f} x real time at "
          f"{cfg.controller.rate_hz:g} Hz)")
    rig.close()


def paced(rate_hz: float, seconds: float) -> None:
    base = load_config(None)
    cfg = dataclasses.replace(base, controller=dataclasses.replace(base.controller,
                                                                   rate_hz=rate_hz))
    rig, hw = make_rig("daqmx-twin", cfg, channel_map_for(None, cfg, "daqmx-twin",
                                                          "direct"), pace=True)
    ctl = Controller(cfg, rig=rig)
    _moving(ctl)
    stamps = []
    orig = rig.read

    def stamped():
        m = orig()
        stamps.append(time.perf_counter())
        return m

    rig.read = stamped
    late0 = rig.late_total
    ctl.advance(seconds)
    p = np.diff(np.asarray(stamps)) * 1e6
    nominal = 1e6 / rate_hz
    q = np.percentile(p, [50, 99, 99.9])
    print(f"paced {rate_hz:>6g} Hz: {p.size} periods, mean {p.mean():.1f} us (nominal "
          f"{nominal:.0f}), p50 {q[0]:.1f}, p99 {q[1]:.1f}, p99.9 {q[2]:.1f}, max "
          f"{p.max():.1f} us; p99 |jitter| "
          f"{np.percentile(np.abs(p - nominal), 99):.1f} us; late samples "
          f"{rig.late_total - late0}, max in a row {rig.max_late_run}, "
          f"trips {[e.kind for e in ctl.events if e.trip]}")
    rig.close()


def driver_path(n: int, structure=None) -> None:
    """us per direct-loop sample through nidaqmx's classes: Task.read/write vs streams."""
    try:
        from hydromodal.rig.daqmx.driver import real_driver
        from hydromodal.rig.daqmx.hwtasks import HardwareTasks
        from hydromodal.rig.daqmx.stubinterp import stub_nidaqmx

        ni = real_driver()
    except Exception as exc:  # noqa: BLE001
        print(f"driver path: skipped ({exc})")
        return
    cfg = load_config(None)
    chmap = channel_map_for(None, cfg, "daqmx-twin", "direct", structure=structure)
    with stub_nidaqmx() as stub:
        hw = HardwareTasks(ni, chmap)
        hw._create_digital()
        hw.ao = ni.Task("ao")
        hw._add_ao(hw.ao)
        hw.ai = ni.Task("ai")
        hw._add_ai(hw.ai)
        hw.make_streams()
        res = {}
        for name, step in [
            ("Task.read/Task.write (today)",
             lambda: (hw.ai.read(), hw.di.read(), hw.ao.write(0.1))),
            ("stream reader/writer (used)",
             lambda: (hw.read_ai(), hw.read_estop(), hw.write_command(0.1)))]:
            for _ in range(200):
                step()
            stub.calls.clear()
            batches = []  # the best of 10 batches: the least disturbed by the host's load
            c0 = time.process_time()  # CPU time of this process: the cost without the
            for _ in range(10):  # waits for a core of a loaded host
                t0 = time.perf_counter()
                for _ in range(n // 10):
                    step()
                batches.append((time.perf_counter() - t0) / (n // 10) * 1e6)
            cpu = (time.process_time() - c0) / (n // 10 * 10) * 1e6
            res[name] = (min(batches), float(np.median(batches)), cpu,
                         sum(stub.calls.values()) / (n // 10 * 10))
        for t in (hw.ai, hw.ao, hw.di, hw.do):
            t.close()
    on = f" on {structure.name}" if structure else ""
    for name, (best, med, cpu, calls) in res.items():
        print(f"driver path{on} ({len(chmap.ai())} AI): {name}: {cpu:.1f} us CPU/sample; "
              f"wall {best:.1f} us best of 10 batches (median {med:.1f}); {calls:.0f} "
              "interpreter calls/sample")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0)
    a = ap.parse_args()
    from hydromodal.plant.structure import load_structure

    for topo in ("direct", "outer"):
        unpaced(topo, a.seconds)
    for topo in ("direct", "outer"):
        unpaced(topo, a.seconds, load_structure())
    for rate in (1000.0, 5000.0):
        paced(rate, a.seconds)
    driver_path(20000)
    driver_path(20000, load_structure())


if __name__ == "__main__":
    main()
