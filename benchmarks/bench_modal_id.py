"""Modal identification on random structures through synthetic stepped-sine surveys.

Each structure of :func:`hydromodal.ema.generator.random_structures` is surveyed without
the rig (:func:`hydromodal.ema.generator.zoomed_survey`): a 0.05 Hz grid over 1-10 Hz,
then two zooms (21 points over +-4 half-power half-widths of every mode the last fit
found, at least +-4 mHz; 13 points over +-30 mHz around every coarse peak of any
channel) -- truth is never used to place points.  Each pass runs
:func:`hydromodal.analysis.modal.identify`; the last one is scored against the truth:

* found: a detectable true mode (:func:`hydromodal.ema.generator.detectable`) with an
  identified mode within 1 % in frequency (each identified mode matched once, nearest
  first);
* spurious: an identified mode matched to no true mode;
* errors of the matched modes: frequency [%], damping [%], MAC.

Prints the figures; asserts nothing.

Run: ``PYTHONPATH=src .venv/bin/python benchmarks/bench_modal_id.py [--n 50] [--seed 0]``
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from hydromodal.analysis.modal import identify
from hydromodal.ema import generator as gen
from hydromodal.ema import validation

NOISE_SCALE = [1.0]


def score(structure, fit):
    sc = validation.score(structure, fit.modes)
    return sc.rows, sc.detectable, sc.found, sc.spurious, sc.missed


def stats(v):
    v = np.abs(np.asarray(v))
    return f"median {np.median(v):.3g}  p95 {np.percentile(v, 95):.3g}  max {np.max(v):.3g}"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--noise-scale", type=float, default=1.0,
                    help="sensor noise times this (harder surveys)")
    ap.add_argument("--rel-error", type=float, default=0.0,
                    help="extra complex error of this fraction of |H| per point (a rig "
                         "survey's settling error); its std is part of sigma")
    ap.add_argument("--estimate-noise", action="store_true",
                    help="pass noise=None: identify estimates it")
    ap.add_argument("--sensor-sigma-only", action="store_true",
                    help="pass only the sensor-noise std as sigma (the --rel-error part "
                         "left out: an underestimated noise)")
    ap.add_argument("--passes", type=int, default=2, help="zoom passes (0: coarse only)")
    ap.add_argument("--step", type=float, default=0.05, help="coarse step [Hz]")
    ap.add_argument("--sdypy", action="store_true",
                    help="also sdypy-EMA's LSCF (order 30) on a uniform 0.05 Hz survey, the "
                         "pole nearest each detectable true mode (an oracle pick)")
    ap.add_argument("--verbose", action="store_true")
    a = ap.parse_args()
    NOISE_SCALE[0] = a.noise_scale
    rows_all, n_det, n_found, n_spur, walls, npts = [], 0, 0, 0, [], []
    sdy_df, sdy_dz = [], []
    for k in range(a.n):
        st = gen.random_structure(a.seed + k)
        rng = np.random.default_rng(10_000 + a.seed + k)
        times = []

        def ident(f, h, s, st=st, times=times):
            t0 = time.perf_counter()
            if a.sensor_sigma_only:
                s = a.noise_scale * gen.noise_std(st, f)
            fit = identify(f, h, noise=None if a.estimate_noise else s, f_lo=1.0, f_hi=10.0,
                           sensor_names=st.sensor_names)
            times.append(time.perf_counter() - t0)
            return fit

        f, h, s, fit = gen.zoomed_survey(st, rng, ident, step_hz=a.step, passes=a.passes,
                                         noise_scale=a.noise_scale, rel_error=a.rel_error)
        rows, nd, nf, ns, missed = score(st, fit)
        if a.sdypy:
            from hydromodal.ema.run import lscf_check

            fu = gen.survey_grid(a.step)
            hu, _ = gen.synthetic_survey(st, fu, rng, noise_scale=a.noise_scale,
                                         rel_error=a.rel_error)
            det = gen.detectable(st, noise_scale=a.noise_scale)
            tm = [m for m, d in zip(st.modes, det, strict=True) if d]
            picks = lscf_check(fu, hu, [m.frequency_hz for m in tm])["picks"]
            for m, (fp, zp) in zip(tm, picks, strict=True):
                sdy_df.append(100 * (fp / m.frequency_hz - 1))
                sdy_dz.append(100 * (zp / m.damping_ratio - 1))
        rows_all += rows
        n_det += nd
        n_found += nf
        n_spur += ns
        walls.append(times[-1])
        npts.append(f.size)
        bad = [r for r in rows if abs(r["df_pct"]) > 0.2 or abs(r["dz_pct"]) > 5
               or r["mac"] < 0.98]
        if a.verbose or missed or ns or bad:
            print(f"{st.name}: {len(st.modes)} modes, {len(st.sensors)} sensors, "
                  f"{f.size} points: found {nf}/{nd}, spurious {ns}, missed {missed}, "
                  f"bad {bad}, unexplained {[str(u) for u in fit.unexplained]}")
    df = [r["df_pct"] for r in rows_all]
    dz = [r["dz_pct"] for r in rows_all]
    mc = [1 - r["mac"] for r in rows_all]
    given = "sensor part only" if a.sensor_sigma_only else "given"
    print(f"coarse step {a.step:g} Hz, {a.passes} zoom pass(es)")
    print(f"noise x{a.noise_scale:g}, relative error {a.rel_error:g}, noise "
          f"{'estimated' if a.estimate_noise else given}")
    print(f"structures {a.n}, detectable modes {n_det}, found {n_found} "
          f"({100 * n_found / max(n_det, 1):.1f} %), spurious {n_spur}")
    print(f"frequency error [%]: {stats(df)}")
    print(f"damping error [%]:   {stats(dz)}")
    print(f"1 - MAC:             {stats(mc)}  (min MAC {1 - max(mc):.5f})")
    if sdy_df:
        ok = np.abs(sdy_df) < 1.0
        print(f"sdypy-EMA LSCF, oracle pick on the uniform grid: within 1 % "
              f"{100 * ok.mean():.1f} %; frequency error [%] {stats(np.array(sdy_df)[ok])}; "
              f"damping error [%] {stats(np.array(sdy_dz)[ok])}")
    print(f"points per survey: median {np.median(npts):.0f}, max {max(npts)}")
    print(f"identify wall time (last pass) [s]: {stats(walls)}")


if __name__ == "__main__":
    main()
