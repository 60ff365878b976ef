"""Recording at the twin's speed (issue 14): wall time, file size, round trip, filters.

Prints
1. the Table 2.3 plan (91 s of test) run unrecorded and recorded (wall time of the loop,
   as ``modal run`` reports it), and the ratio (target <= 1.5x);
2. one hour of simulated test (the Table 2.3 rows as long sine dwells, every standard
   channel recorded): speed against real time (target >= 200x) and file size (target
   <= 250 MB);
3. the round trip record -> ``export --csv`` -> compare, exact to the stored precision;
4. the filter comparison on the Table 2.3 run's samples (size, write and read speed,
   which readers can open it);
5. paced recordings killed with SIGKILL: seconds lost (target <= 1 s), plain h5py open;
6. kills in the middle of writes: how many files still open and read.

Usage: python benchmarks/bench_recording.py [--hour-s 3600] [--skip-hour] [--stress N]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from hydromodal.config import RigConfig
from hydromodal.control.params import Signal
from hydromodal.runtime.chunk_filters import FILTERS
from hydromodal.runtime.controller import Controller
from hydromodal.runtime.csv_export import export_csv
from hydromodal.runtime.plan import default_plan_path, load_plan
from hydromodal.runtime.recorder import Recorder
from hydromodal.runtime.run_reader import read_run
from hydromodal.runtime.sequencer import Sequencer


def _started(cfg, sink, rec):
    """A controller recording into ``rec`` (if any), moved to CONTROL; the wall clock."""
    ctl = Controller.on_twin(cfg, on_block=sink)
    if rec:
        rec.watch_events(ctl.events)
    w0 = time.perf_counter()
    ctl.advance(0.1)
    ctl.start_motion()
    ctl.advance(0.3)
    return ctl, w0


def plan_run(cfg, plan, out: Path | None, keep: list | None = None) -> float:
    rec = Recorder(out, cfg, plan.text) if out else None
    sink = rec.append if rec else (keep.append if keep is not None else None)
    ctl, w0 = _started(cfg, sink, rec)
    Sequencer(ctl, on_mode=(lambda r: rec.add_mode(r.recorder_row())) if rec else None).run(plan)
    ctl.shutdown()
    if rec:
        rec.add_events(ctl.events)
        rec.close()
    return time.perf_counter() - w0


#: a hardware-like file: transducer noise (rms) on what a real rig measures (16-bit
#: conversion of the LVDT over +-103 mm, the command over +-10 V, valve current, supply
#: pressure) and NaN in the plant-truth channels, as the hardware path records them
NOISE = {"feedback": 3e-6, "feedback_raw": 3e-6, "error": 3e-6, "command": 3e-4,
         "valve_current": 1e-6, "supply_pressure": 1e4}
TRUTH = ("position", "velocity", "acceleration", "load_pressure")


def hour_run(cfg, plan, seconds: float, out: Path | None, noise: bool = False
             ) -> tuple[float, float]:
    """``seconds`` of test: each plan row as a sine dwell of equal length."""
    rec = Recorder(out, cfg, plan.text) if out else None
    sink = rec.append if rec else None
    if rec and noise:
        from hydromodal.rig.base import RECORD_FIELDS

        rng = np.random.default_rng(0)
        idx = [RECORD_FIELDS.index(n) for n in NOISE]
        truth = [RECORD_FIELDS.index(n) for n in TRUTH]
        sig = np.array(list(NOISE.values()))[:, None]

        def sink(block):
            b = block.copy()
            b[idx] += sig * rng.standard_normal((len(idx), b.shape[1]))
            b[truth] = np.nan
            rec.append(b)
    ctl, w0 = _started(cfg, sink, rec)
    per = seconds / len(plan.modes)
    for m in plan.modes:
        ctl.set_signal(Signal("sine", m.amplitude_m, m.frequency_hz))
        ctl.set_compensator(False)
        ctl.start_signal()
        ctl.advance(per - 2 * cfg.generator.fade_cycles / m.frequency_hz - 0.1)
        ctl.stop_signal()
        ctl.run_until(lambda c: not c.running, timeout_s=60)
        ctl.advance(0.1)
    ctl.shutdown()
    if rec:
        rec.add_events(ctl.events)
        rec.close()
    return time.perf_counter() - w0, ctl.time_s


def round_trip(path: Path) -> list[str]:
    run = read_run(path)
    csv, _ = export_csv(path, path.with_suffix(".csv"))
    with open(csv) as fh:
        header = fh.readline().strip().split(",")
    table = np.loadtxt(csv, delimiter=",", skiprows=1, dtype=np.float64)
    lines = []
    worst = 0
    for j, name in enumerate(run["data"]):
        stored = run["data"][name]
        back = table[:, j].astype(np.dtype(run["storage"][name]))
        bad = int(np.sum(~((back == stored.astype(back.dtype)) |
                           (np.isnan(back) & np.isnan(stored)))))
        worst = max(worst, bad)
        lines.append(f"    {header[j]:28s} {run['storage'][name]:4s} {bad:d} differing of "
                     f"{stored.size}")
    lines.insert(0, f"  round trip {path.name} -> {csv.name}: {run['samples']} samples, "
                 f"{len(run['data'])} channels, {'EXACT' if worst == 0 else 'DIFFERS'} "
                 "to the stored precision")
    return lines


def filter_table(cfg, blocks, tmp: Path) -> list[str]:
    n = sum(b.shape[1] for b in blocks)
    raw64 = n * blocks[0].shape[0] * 8
    lines = [f"  filter comparison: the Table 2.3 run ({n} samples, 16 channels, "
             f"{raw64 / 1e6:.1f} MB as float64)",
             f"    {'filter':10s} {'MB':>7s} {'ratio':>6s} {'write s':>8s} {'read s':>7s}  "
             "readers"]
    readers = {"gzip": "every HDF5 reader (h5py, HDFView, MATLAB, h5dump, R, Julia)",
               "lzf": "h5py only (HDFView/MATLAB: no)",
               "zstd": "needs the hdf5plugin / HDF5_PLUGIN_PATH filter in every reader",
               "blosc-lz4": "needs the hdf5plugin / HDF5_PLUGIN_PATH filter in every reader",
               "none": "every HDF5 reader"}
    for comp in FILTERS:
        p = tmp / f"filter-{comp}.h5"
        try:
            w0 = time.perf_counter()
            rec = Recorder(p, cfg, compression=comp)
            for b in blocks:
                rec.append(b)
            rec.close()
            w = time.perf_counter() - w0
        except Exception as exc:  # noqa: BLE001 - e.g. hdf5plugin missing
            lines.append(f"    {comp:10s} skipped ({exc})")
            continue
        r0 = time.perf_counter()
        if comp in ("zstd", "blosc-lz4"):
            import hdf5plugin  # noqa: F401 - registers the filters for reading
        read_run(p)
        r = time.perf_counter() - r0
        size = p.stat().st_size
        lines.append(f"    {comp:10s} {size / 1e6:7.2f} {raw64 / size:6.1f} {w:8.3f} {r:7.3f}  "
                     f"{readers[comp]}")
    return lines


CHILD = """
import sys
from hydromodal.config import RigConfig
from hydromodal.control.params import Signal
from hydromodal.runtime.controller import Controller
from hydromodal.runtime.recorder import Recorder
cfg = RigConfig()
rec = Recorder(sys.argv[1], cfg)
ctl = Controller.on_twin(cfg, realtime=True, on_block=rec.append)
rec.watch_events(ctl.events)
ctl.add_listener(lambda b: print(f"{b[0, -1]:.4f}", flush=True))
ctl.advance(0.1)
ctl.start_motion()
ctl.advance(0.3)
ctl.set_signal(Signal("sine", 5e-3, 3.0))
ctl.start_signal()
ctl.advance(3600)
"""


def kill_losses(tmp: Path, kills: int = 4) -> list[str]:
    """Paced recordings killed with SIGKILL: what the file lacks, opened with plain h5py."""
    import signal

    import h5py

    rng = np.random.default_rng(3)
    losses = []
    for k in range(kills):
        p = tmp / f"killed{k}.h5"
        proc = subprocess.Popen([sys.executable, "-c", CHILD, str(p)], stdout=subprocess.PIPE,
                                text=True)
        t_stop = 3.0 + rng.uniform(0, 2)
        last = 0.0
        for line in proc.stdout:
            last = float(line)
            if last >= t_stop:
                break
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        with h5py.File(p, "r") as f:  # no SWMR flag, no h5clear
            t_file = float(f["time"][-1])
        losses.append(last - t_file)
    return [f"5. SIGKILL of a paced recording ({kills} kills 3-5 s into a 3 Hz sine): "
            f"lost {max(losses):.2f} s at most (mean {np.mean(losses):.2f} s; target <= 1 s); "
            "every file opened with plain h5py.File(path, 'r')"]


STRESS = """
import sys, numpy as np
from hydromodal.config import RigConfig
from hydromodal.runtime.controller import Event
from hydromodal.runtime.recorder import Recorder
rec = Recorder(sys.argv[1], RigConfig(), flush_s=0.0, chunk_samples=4096)
events = []
rec.watch_events(events)
rng = np.random.default_rng(0)
print("go", flush=True)
k = 0
while True:  # a flush after every block: the kill lands in the middle of a write
    b = rng.normal(size=(16, 50))
    b[0] = (k * 50 + np.arange(50)) / 5000
    rec.append(b)
    k += 1
    if k % 37 == 0:
        events.append(Event(k / 100, "state", "x", trip=k % 111 == 0))
"""


def kill_stress(tmp: Path, kills: int) -> str:
    """Kills while the recorder writes all the time: does every file still open?"""
    import signal

    import h5py

    rng = np.random.default_rng(4)
    good = 0
    for k in range(kills):
        p = tmp / f"stress{k}.h5"
        proc = subprocess.Popen([sys.executable, "-c", STRESS, str(p)], stdout=subprocess.PIPE,
                                text=True)
        proc.stdout.readline()
        time.sleep(rng.uniform(0.2, 1.5))
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        try:
            with h5py.File(p, "r") as f:
                n = int(f.attrs["samples"])
                t = f["time"][:]
                ok = t.size == n and (n == 0 or abs(t[-1] - (n - 1) / 5000) < 1e-9)
            read_run(p)
            good += ok
        except Exception:  # noqa: BLE001 - counted as a file that does not open
            pass
        p.unlink()
    return (f"6. SIGKILL while flushing after every block ({kills} kills): {good}/{kills} files "
            "open with plain h5py, consistent, and read with read_run")


def cli_time(*argv: str, repeat: int = 3) -> float:
    """Best of ``repeat`` whole-process wall times (the machine is shared)."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "hydromodal.cli", *argv, "--overwrite"]
                       if "--out" in argv else [sys.executable, "-m", "hydromodal.cli", *argv],
                       check=True, capture_output=True)
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--hour-s", type=float, default=3600.0)
    ap.add_argument("--skip-hour", action="store_true")
    ap.add_argument("--stress", type=int, default=10, metavar="N",
                    help="kills of a recorder that flushes after every block")
    args = ap.parse_args()
    cfg = RigConfig()
    plan = load_plan(str(default_plan_path()), cfg)
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        blocks: list = []
        plan_run(cfg, plan, None, keep=blocks)  # warm-up (compile cache) + the samples
        un = min(plan_run(cfg, plan, None) for _ in range(3))
        rec_w = min(plan_run(cfg, plan, tmp / f"plan{k}.h5") for k in range(3))
        size = (tmp / "plan0.h5").stat().st_size
        sim = sum(b.shape[1] for b in blocks) / cfg.controller.rate_hz
        print(f"1. Table 2.3 plan ({sim:.0f} s of test): unrecorded {un:.2f} s wall, "
              f"recorded {rec_w:.2f} s wall -> {rec_w / un:.2f}x (target <= 1.5x); "
              f"file {size / 1e6:.1f} MB ({size / sim / 1e3:.1f} kB per s of test = "
              f"{size / sim * 3600 / 1e6:.0f} MB per hour of such a test)")
        w_un = cli_time("modal", "run", "--quiet")
        w_rec = cli_time("modal", "run", "--quiet", "--out", str(tmp / "cli.h5"))
        print(f"   as whole processes (best of 3): hydromodal modal run {w_un:.2f} s, "
              f"with --out {w_rec:.2f} s -> {w_rec / w_un:.2f}x")
        for argv in (("--help",), ("plan", "check"), ("config",)):
            print(f"   hydromodal {' '.join(argv)}: {cli_time(*argv):.2f} s (target <= 0.5 s)")
        if not args.skip_hour:
            hp = tmp / "hour.h5"
            wu, simu = hour_run(cfg, plan, min(args.hour_s, 600.0), None)
            w, sim_s = hour_run(cfg, plan, args.hour_s, hp)
            size = hp.stat().st_size
            print(f"2. {sim_s:.0f} s of test recorded in {w:.1f} s wall -> {sim_s / w:.0f}x "
                  f"real time (target >= 200x; unrecorded {simu / wu:.0f}x); file "
                  f"{size / 1e6:.0f} MB = {size / 1e6 * 3600 / sim_s:.0f} MB per hour "
                  f"(target <= 250 MB; float64 uncompressed "
                  f"{16 * 8 * cfg.controller.rate_hz * 3600 / 1e6:.0f} MB)")
            hp.unlink()
            noisy_s = min(args.hour_s, 600.0)
            _, sim_n = hour_run(cfg, plan, noisy_s, hp, noise=True)
            size = hp.stat().st_size
            print(f"   hardware-like (16-bit transducer noise on the measured channels, no "
                  f"plant truth; the twin's own signals are noise-free): {sim_n:.0f} s -> "
                  f"{size / 1e6:.0f} MB = {size / 1e6 * 3600 / sim_n:.0f} MB per hour")
            hp.unlink()
        print("3. " + "\n".join(round_trip(tmp / "plan0.h5")).lstrip())
        print("4. " + "\n".join(filter_table(cfg, blocks, tmp)).lstrip())
        print("\n".join(kill_losses(tmp)))
        print(kill_stress(tmp, args.stress))


if __name__ == "__main__":
    main()
