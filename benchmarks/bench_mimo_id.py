"""Single- vs poly-reference identification on symmetric structures (issue 22).

Each case of :func:`hydromodal.ema.generator.symmetric_structure` (seeds ``seed ..
seed + n - 1``: even seeds a repeated pair, odd seeds a 0.1 %-split pair, two exciter
points ``X`` and ``X2``) gets analytic FRFs on a uniform 5 mHz grid over 1-10 Hz
(:func:`~hydromodal.ema.generator.synthetic_mimo_survey`: the sensor noise of one
stepped-sine point at the 450 kg exciter's envelope, plus an independent error of
``--rel-error`` (default 1 %, i.e. 40 dB below |H| at every line) per point).  Three
estimators on the same FRFs:

* **SIMO**: :func:`hydromodal.analysis.modal.identify` on column ``X`` alone (the
  existing one-reference identification, with the same sigma);
* **MIMO**: :func:`hydromodal.analysis.modal.polyref.identify_polyref` on both columns;
* **sdypy-EMA** 0.31.0 (the peer): its ``lscf`` (one common scalar denominator over all
  ``S N`` FRFs stacked; version 0.31.0 has no matrix-denominator estimator) up to
  ``pol_order_high = 30``, the poles selected *with the truth's help* (for each true
  mode the pole of the last 10 orders nearest in frequency and damping; a pole picked
  twice counts once), then its ``LSFD``; each mode's shape is the first left singular
  vector of its residues reshaped to ``S x N``.  Its spurious count is not meaningful
  (the truth picked its poles) and is not printed.

Scoring per true mode: found when an identified mode is within 0.5 % in frequency, 10 %
in damping and has MAC >= 0.95 with the true shape at the sensors (``--kind degenerate``,
equal poles: for the pair's members, with the shape's projection on the pair's span --
any basis of it is a valid pair of modes).  Per pair: members
found (0-2) and the MAC between the identified shapes of the two members (when both are
found); spurious: identified modes in the band matched to no true mode by that rule.

Prints the figures; asserts nothing.

``--footbridge``: instead, the footbridge with a second exciter on edge B -- per mode the
force appropriated from the poly-reference fit, its MIF and purity on the true FRFs, and
the MIF one exciter reaches.

Run: ``PYTHONPATH=src .venv/bin/python benchmarks/bench_mimo_id.py [--n 20] [--seed 0]
[--kind degenerate] [--footbridge]``
"""

from __future__ import annotations

import argparse
import math
import time
import warnings

import numpy as np

from hydromodal.analysis.modal import identify, mac
from hydromodal.analysis.modal.polyref import identify_polyref
from hydromodal.analysis.modal.shapes import real_shape
from hydromodal.ema import generator as gen

GRID = np.round(np.arange(1.0, 10.0 + 1e-9, 0.005), 6)


class _Mode:
    def __init__(self, f, z, shape):
        self.frequency_hz, self.damping_ratio, self.shape = f, z, shape


def match(structure, modes, subspace=()) -> tuple[dict[int, object], int]:
    """``({true index: identified mode}, spurious)`` by the 0.5 % / 10 % / 0.95 rule;
    for the true modes in ``subspace`` (a degenerate pair) the MAC is the one with the
    shape's projection on the pair's span."""
    sh = structure.shape_matrix()
    q_sub = np.linalg.qr(sh[:, list(subspace)])[0] if subspace else None
    got, used = {}, set()
    for r, t in enumerate(structure.modes):
        best = None
        for k, m in enumerate(modes):
            if k in used:
                continue
            ref = q_sub @ (q_sub.T @ m.shape) if r in subspace else sh[:, r]
            if (abs(m.frequency_hz / t.frequency_hz - 1) <= 0.005
                    and abs(m.damping_ratio / t.damping_ratio - 1) <= 0.10
                    and mac(m.shape, ref) >= 0.95):
                q = mac(m.shape, ref)
                if best is None or q > best[0]:
                    best = (q, k)
        if best is not None:
            got[r] = modes[best[1]]
            used.add(best[1])
    return got, len(modes) - len(used)


def sdypy_modes(structure, h, freqs=None):
    """The peer: sdypy-EMA's lscf on all FRFs stacked, truth-assisted pole selection,
    its LSFD.

    ``freqs`` (default :data:`GRID`): the FRFs' grid.  sdypy-EMA models the grid ``k df``
    from 0; a grid offset from it (the multisine's odd-bin lines at ``(k + 1/2) df``) is
    handed over lowered by the offset and the offset added back to every pole frequency
    (as :func:`hydromodal.ema.run.lscf_check` does)."""
    from sdypy import EMA

    freqs = GRID if freqs is None else np.asarray(freqs, float)
    df = float(np.median(np.diff(freqs)))
    offset = float(freqs[0] - math.floor(freqs[0] / df + 1e-6) * df)
    if offset > 0.5 * df:
        offset -= df
    grid = freqs - offset
    s_n, n_in, nf = h.shape
    model = EMA.Model(frf=h.reshape(s_n * n_in, nf), freq=grid, lower=float(grid[0]),
                      upper=float(grid[-1]), pol_order_high=30, frf_form="accelerance")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model.get_poles("lscf", show_progress=False)
    n_ord = len(model.all_poles)
    if offset:  # the decay rate stays; the frequency moves by the offset
        model.pole_xi = [np.asarray(z) * np.asarray(f) / (np.asarray(f) + offset)
                         for f, z in zip(model.pole_freq, model.pole_xi, strict=True)]
        model.pole_freq = [np.asarray(f) + offset for f in model.pole_freq]
    picks = []
    for t in structure.modes:
        best = None
        for o in range(max(0, n_ord - 10), n_ord):
            f, z = np.asarray(model.pole_freq[o]), np.asarray(model.pole_xi[o])
            if f.size == 0:
                continue
            cost = np.abs(f / t.frequency_hz - 1) / 0.005 + np.abs(z / t.damping_ratio - 1) / 0.1
            cost[~np.isfinite(cost)] = np.inf
            j = int(np.argmin(cost))
            if best is None or cost[j] < best[0]:
                best = (cost[j], o, j)
        if best is not None and np.isfinite(best[0]) and (best[1], best[2]) not in picks:
            picks.append((best[1], best[2]))
    if not picks:
        return []
    model.pole_ind = np.array(picks)
    model.nat_freq = [model.pole_freq[o][j] for o, j in picks]
    model.nat_xi = [model.pole_xi[o][j] for o, j in picks]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _, a = model.get_constants(method="lsfd", whose_poles="own")
    out = []
    for k, (o, j) in enumerate(picks):
        pole = model.all_poles[o][j]
        pole = complex(pole.real, abs(pole.imag))
        res = np.asarray(a[:, k]).reshape(s_n, n_in)
        u = np.linalg.svd(res)[0][:, 0]
        shape = real_shape(u, pole)[0]
        out.append(_Mode(float(model.nat_freq[k]), float(model.nat_xi[k]), shape))
    return out


def pair_row(case, got):
    a, b = case.pair
    n = int(a in got) + int(b in got)
    m = mac(got[a].shape, got[b].shape) if n == 2 else math.nan
    return n, m


def pair_errors(case, got) -> list[tuple[float, float, float]]:
    """``(|df| %, |dzeta| %, MAC)`` of the pair's members that were found."""
    st, sh = case.structure, case.structure.shape_matrix()
    out = []
    for r in case.pair:
        if r in got:
            t, m = st.modes[r], got[r]
            out.append((100 * abs(m.frequency_hz / t.frequency_hz - 1),
                        100 * abs(m.damping_ratio / t.damping_ratio - 1),
                        mac(m.shape, sh[:, r]) if case.kind != "degenerate" else math.nan))
    return out


def footbridge_appropriation(rel_error: float) -> None:
    """The footbridge with a second exciter XB on edge B opposite the mount: forces
    appropriated from the poly-reference fit of noisy FRFs, their MIF and purity on the
    true FRFs, and the MIF of the mount's exciter alone."""
    import dataclasses

    from hydromodal.analysis.modal.appropriation import appropriate_modes
    from hydromodal.analysis.modal.mif import mif
    from hydromodal.plant.structure import load_structure

    st = load_structure()
    modes = [dataclasses.replace(m, shape={**m.shape, "XB": (
        1.0 if m.shape["B1"] * m.shape["A1"] >= 0 else -1.0) * m.shape["X"]})
        for m in st.modes]
    st = dataclasses.replace(st, modes=tuple(modes), unmeasured_points=("XB",))
    pts = ["X", "XB"]
    h, s = gen.synthetic_mimo_survey(st, pts, GRID, np.random.default_rng(1),
                                     rel_error=rel_error)
    fit = identify_polyref(GRID, h, s)
    print(f"footbridge, exciters X and XB, {100 * rel_error:g} % error: "
          f"{len(fit.modes)} modes identified")
    for r, a in enumerate(appropriate_modes(fit)):
        m = st.modes[r]
        ht = gen.mimo_accelerance(st, pts, [a.frequency_hz])
        only = gen.mimo_accelerance(dataclasses.replace(st, modes=(m,)), pts,
                                    [a.frequency_hz])
        y, yo = ht[:, :, 0] @ a.force, (ht - only)[:, :, 0] @ a.force
        f1 = m.frequency_hz * (1 + m.damping_ratio * np.linspace(-2, 2, 401))
        one = float(np.max(mif(gen.mimo_accelerance(st, ["X"], f1), [1.0])))
        print(f"  {m.name:10s} {a.frequency_hz:7.4f} Hz  force {a.force[0]:+.3f} "
              f"{a.force[1]:+.3f}  MIF {mif(ht, a.force)[0]:.5f}  purity "
              f"{1 - np.sum(abs(yo) ** 2) / np.sum(abs(y) ** 2):.5f}  "
              f"(one exciter: MIF {one:.4f})")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rel-error", type=float, default=0.01,
                    help="independent complex error of this fraction of |H| per line")
    ap.add_argument("--no-peer", action="store_true", help="skip sdypy-EMA")
    ap.add_argument("--kind", choices=gen.PAIR_KINDS, default=None,
                    help="every structure's pair of this kind (default: repeated for even "
                         "seeds, split for odd ones); 'degenerate' (equal poles) is scored "
                         "in the pair's subspace")
    ap.add_argument("--footbridge", action="store_true",
                    help="only the footbridge's appropriated forces with two exciters")
    args = ap.parse_args()
    if args.footbridge:
        footbridge_appropriation(args.rel_error)
        return
    print(f"{args.n} symmetric structures from seed {args.seed} (pairs: "
          f"{args.kind or 'repeated/split by seed parity'}); grid 1-10 Hz at 5 mHz; "
          f"noise: sensor noise of one stepped-sine point + {100 * args.rel_error:g} % "
          "of |H| per line")
    print(f"{'seed':>4} {'kind':>8} {'modes':>5} | {'SIMO pair':>9} {'MAC':>5} {'spur':>4} "
          f"{'all':>4} | {'MIMO pair':>9} {'MAC':>5} {'spur':>4} {'all':>4} | "
          f"{'sdypy pair':>10} {'MAC':>5} {'all':>4}")
    tot = {k: [] for k in ("simo", "mimo", "peer")}
    kinds = []
    times = {k: 0.0 for k in tot}
    for seed in range(args.seed, args.seed + args.n):
        case = gen.symmetric_structure(seed, args.kind)
        st = case.structure
        sub = case.pair if case.kind == "degenerate" else ()
        kinds.append(case.kind)
        h, s = gen.synthetic_mimo_survey(st, case.exciter_points, GRID,
                                         np.random.default_rng([seed, 6]),
                                         rel_error=args.rel_error)
        row = []
        t0 = time.perf_counter()
        one = identify(GRID, h[:, 0], s[:, 0])
        times["simo"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        poly = identify_polyref(GRID, h, s)
        times["mimo"] += time.perf_counter() - t0
        results = [("simo", one.modes), ("mimo", poly.modes)]
        if not args.no_peer:
            t0 = time.perf_counter()
            results.append(("peer", sdypy_modes(st, h)))
            times["peer"] += time.perf_counter() - t0
        for key, modes in results:
            got, spur = match(st, modes, sub)
            n, m = pair_row(case, got)
            tot[key].append((n, m, spur, len(got), len(st.modes), pair_errors(case, got)))
            row.append((n, m, spur, len(got)))
        cells = []
        for i, (n, m, spur, found) in enumerate(row):
            ms = f"{m:5.3f}" if not math.isnan(m) else "    -"
            cells.append(f"{n:>9}/2 {ms} {spur:>4} {found:>4}" if i < 2 else
                         f"{n:>8}/2 {ms} {found:>4}")
        print(f"{seed:>4} {case.kind:>8} {len(st.modes):>5} | " + " | ".join(cells),
              flush=True)
    print()
    for key, name in (("simo", "SIMO (column X, analysis.modal.identify)"),
                      ("mimo", "MIMO (analysis.modal.polyref.identify_polyref)"),
                      ("peer", "sdypy-EMA 0.31.0 lscf + LSFD, truth-assisted poles")):
        if not tot[key]:
            continue
        v = tot[key]
        both = sum(n == 2 for n, *_ in v)
        sep = sum(n == 2 and m <= 0.1 for n, m, *_ in v)
        at_most_one = sum(n <= 1 for n, *_ in v)
        spur = sum(x[2] for x in v)
        found = sum(x[3] for x in v)
        modes = sum(x[4] for x in v)
        by_kind = {}
        for x, kind in zip(v, kinds, strict=True):
            by_kind.setdefault(kind, []).append(x[0] == 2)
        per = ", ".join(f"{k} {sum(b)}/{len(b)}" for k, b in by_kind.items())
        sp = "" if key == "peer" else f", spurious {spur}"
        print(f"{name}: pairs with both members found {both}/{len(v)} ({per}), "
              f"both found and pair MAC <= 0.1 {sep}/{len(v)}, at most one found "
              f"{at_most_one}/{len(v)}; all modes found {found}/{modes}{sp}; "
              f"{times[key]:.1f} s")
        errs = [e for x in v for e in x[5]]
        pm = [m for n, m, *_ in v if n == 2]
        if errs:
            macs = [e[2] for e in errs if not math.isnan(e[2])]
            print(f"    pair members found: |df| max {max(e[0] for e in errs):.3g} %, "
                  f"|dzeta| max {max(e[1] for e in errs):.3g} %"
                  + (f", MAC to truth min {min(macs):.4f}" if macs else "")
                  + (f"; MAC between the pair's shapes max {max(pm):.3g}" if pm else ""))


if __name__ == "__main__":
    main()
