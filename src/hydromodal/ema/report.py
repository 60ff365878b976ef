"""Report of an automatic EMA run: Markdown, PNG figures, FRF table, mode table."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from hydromodal.jsonsafe import json_safe
from hydromodal.plant.structure import Structure


def mode_rows(result, truth: list[dict] | None) -> list[dict]:
    """One JSON-able row per identified mode (with its truth where the twin knows it)."""
    from hydromodal.ema.run import lscf_nearest

    rows = []
    for i, m in enumerate(result.modes):
        d = result.dwells[i] if i < len(result.dwells) else {}
        lf, lz = lscf_nearest(result.lscf, m.frequency_hz)
        row = {"mode": i + 1, "frequency_hz": m.frequency_hz,
               "damping_pct": m.damping_ratio * 100,
               "frequency_std_hz": m.frequency_std_hz,
               "damping_std_pct": m.damping_std * 100,
               "confidence": m.confidence, "stable_orders": m.stable_orders,
               "mpc": m.mpc, "mpd_deg": m.mpd_deg, "source": m.source,
               "shape": [float(v) for v in m.shape],
               "dwell_phase_deg": d.get("phase_deg"),
               "dwell_mode_phase_deg": d.get("mode_phase_deg"),
               "dwell_phase_std_deg": d.get("phase_std_deg"),
               "dwell_status": d.get("status"), "dwell_reason": d.get("reason"),
               "refined_frequency_hz": d.get("refined_frequency_hz"),
               "lscf_frequency_hz": json_safe(lf), "lscf_damping_pct": json_safe(lz * 100)}
        if truth:
            row.update(_truth_columns(truth[i]))
        rows.append(row)
    return rows


def _fmt(v, spec: str) -> str:
    return "—" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)


def _truth_columns(t: dict) -> dict:
    """A mode row's comparison with its true mode (the twin's truth), one- or multi-input."""
    return {"true_mode": t["true_mode"], "frequency_error_pct": t["frequency_error_pct"],
            "damping_error_pct": t["damping_error_pct"], "mac_vs_truth": t["mac"]}


def unexplained_text(result) -> list[str]:
    """One sentence per band the fit leaves unexplained (empty when it explains all)."""
    out = []
    for u in result.unexplained:
        out.append(f"unexplained response near {u['f_center_hz']:.2f} Hz "
                   f"({u['f_lo_hz']:.2f}-{u['f_hi_hz']:.2f} Hz) on "
                   f"{', '.join(u['sensors'])}: residual {u['excess']:.1f}x the noise")
    return out


def outside_modes(fit) -> list[dict]:
    """Modes the fit found just outside the range (lightly damped out-of-band poles, not
    residual terms: ``ModalFit.outside_modes``), JSON-able with % damping."""
    return [{"frequency_hz": p["frequency_hz"], "damping_pct": p["damping_ratio"] * 100,
             "frequency_std_hz": p.get("frequency_std_hz"),
             "damping_std_pct": (p["damping_std"] * 100
                                 if p.get("damping_std") is not None else None)}
            for p in fit.outside_modes]


def outside_text(outside: list[dict], f_lo: float, f_hi: float) -> list[str]:
    """One sentence per mode just outside the range (issue 19: named, not only in the
    file)."""
    out = []
    for p in outside:
        f = p["frequency_hz"]
        side = f"below {f_lo:g} Hz" if f < f_lo else f"above {f_hi:g} Hz"
        lo, hi = (round(0.8 * f, 2), f_hi) if f < f_lo else (f_lo, round(1.2 * f, 2))
        out.append(f"a mode at {f:.2f} Hz (ζ {p['damping_pct']:.2f} %) lies outside the "
                   f"range ({side}; the fit carries it as a residual pole); widen it to "
                   f"identify it (--range {lo:g}:{hi:g})")
    return out


#: a linearity check coarser than this [% of f] is named in the report (the issue's 1 %)
LINEARITY_RESOLUTION_PCT = 1.0


def dwell_text(result) -> list[str]:
    """One sentence per flagged dwell (empty when every phase-resonance check passed)."""
    out, skipped = [], []
    for i, d in enumerate(result.dwells):
        if d and d.get("status") == "skipped":
            skipped.append(f"{i + 1} (≈{d['predicted_s']:.0f} s)")
        elif d and d.get("status") not in (None, "ok"):
            out.append(f"dwell on mode {i + 1} ({result.modes[i].frequency_hz:.4f} Hz) "
                       f"flagged {d['status']}: {d.get('reason', '')}")
    low = [f"{i + 1} (≈{d['low']['predicted_s']:.0f} s)" for i, d in enumerate(result.dwells)
           if d and isinstance(d.get("low"), dict) and d["low"].get("status") == "skipped"]
    if low:
        out.append(f"modes dwelled at one force level only, their second level beyond the "
                   f"linearity budget (--linearity-budget "
                   f"{result.settings.linearity_budget:g}): {', '.join(low)}")
    flagged = {f.subject for f in getattr(result, "flags", []) if f.kind == "amplitude-dependent"}
    coarse = [f"{i + 1} (±{v['frequency_resolution_pct']:.2g} %)"
              for i, v in sorted((int(k), v) for k, v in
                                 (result.checks.get("linearity") or {}).items())
              if f"mode {i + 1}" not in flagged
              and v.get("frequency_resolution_pct", 0.0) > LINEARITY_RESOLUTION_PCT]
    if coarse:
        out.append(f"linearity resolved only coarsely (the smallest change of frequency "
                   f"between the tested amplitudes the check could flag, 3σ) on modes "
                   f"{', '.join(coarse)}: an amplitude dependence below that is not "
                   "excluded; more force, a longer dwell or a second force level "
                   "(--linearity-budget) resolves it")
    if skipped:
        out.append(f"modes not dwelled, their dwells beyond the dwell budget "
                   f"(--dwell-budget {result.settings.dwell_budget:g}): "
                   f"{', '.join(skipped)}; their linearity is not checked")
    return out


def candidates_text(candidates) -> list[str]:
    """One sentence for the poles the fit could not vouch for (empty when none)."""
    if not candidates:
        return []
    poles = ", ".join(f"{m.frequency_hz:.3f} Hz (ζ {m.damping_ratio * 100:.2f} %)"
                      for m in candidates)
    return [f"candidate poles, low confidence, not reported as modes: {poles}; measure "
            "again there (a longer settle, a finer survey) to confirm or dismiss them"]


def write_report(result, structure: Structure, out: Path, truth: list[dict] | None
                 ) -> list[Path]:
    """``report.md``, ``frf.csv``, ``frf.png``, ``stabilisation.png``, ``mode-shapes.png``,
    ``dwell-plan.txt`` in ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    files = [_write_frf_csv(result, out), _plot_frfs(plt, result, structure, out)]
    files += [p for p in (_plot_stabilisation(plt, result, out),
                          _plot_mode_shapes(plt, result, structure, truth, out)) if p]
    p = out / "report.md"
    p.write_text("\n".join(report_markdown(result, structure, truth)) + "\n")
    files.append(p)
    if result.plan_text:
        p = out / "dwell-plan.txt"
        p.write_text(result.plan_text)
        files.append(p)
    return files


def _write_frf_csv(result, out: Path) -> Path:
    """``frf.csv``: one row per kept survey point, real, imaginary and noise per sensor."""
    f, h, noise = result.survey.arrays()
    names = result.sensor_names
    p = out / "frf.csv"
    with open(p, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["frequency_hz", "source", "force_n", *[f"{n}_re" for n in names],
                    *[f"{n}_im" for n in names], *[f"{n}_noise" for n in names]])
        for col, j in enumerate(result.survey.kept()):
            w.writerow([f[col], result.survey.source[j], result.survey.force_n[j],
                        *h[:, col].real, *h[:, col].imag, *noise[:, col]])
    return p


def _plot_frfs(plt, result, structure: Structure, out: Path) -> Path:
    """``frf.png``: the measured FRFs, the fitted model, the truth, the modes and the
    unexplained bands."""
    f, h, _ = result.survey.arrays()
    names = result.sensor_names
    fig, axes = plt.subplots(2, 1, figsize=(10, 7), sharex=True)
    fg = np.linspace(f[0], f[-1], 4000)
    hs = result.fit.synthesise(fg)
    for k, n in enumerate(names):
        axes[0].semilogy(f, np.abs(h[k]), ".", ms=2.5, color=f"C{k % 10}", label=n)
        if n in result.fit.sensor_names:  # a sensor left out of the fit has no model
            axes[0].semilogy(fg, np.abs(hs[result.fit.sensor_names.index(n)]), "-",
                             lw=0.7, color=f"C{k % 10}")
        axes[1].plot(f, np.degrees(np.angle(h[k])), ".", ms=2.5, color=f"C{k % 10}")
    if structure is not None:
        ht = structure.accelerance(fg)
        for k in range(len(names)):
            axes[0].semilogy(fg, np.abs(ht[k]), "k:", lw=0.4)
    for m in result.modes:
        for ax in axes:
            ax.axvline(m.frequency_hz, color="k", lw=0.5, ls="--", alpha=0.5)
    for u in result.unexplained:
        for ax in axes:
            ax.axvspan(u["f_lo_hz"], u["f_hi_hz"], color="r", alpha=0.15)
    axes[0].set_ylabel("|accelerance| [(m/s²)/N]")
    axes[1].set_ylabel("phase [deg]")
    axes[1].set_xlabel("frequency [Hz]")
    axes[0].set_title(f"{structure.name if structure else result.structure}: measured "
                      "(dots), fitted model (lines), identified modes (dashed), unexplained "
                      "(red)")
    axes[0].legend(fontsize=7, ncol=4)
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    p = out / "frf.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p


def _plot_stabilisation(plt, result, out: Path) -> Path | None:
    """``stabilisation.png``: our own estimator's stabilisation diagram (None without one)."""
    stab = result.fit.stabilisation
    if not (stab and len(stab.get("order", []))):
        return None
    f, h, _ = result.survey.arrays()
    fig, ax = plt.subplots(figsize=(10, 4))
    o = np.asarray(stab["order"])
    fr = np.asarray(stab["frequency_hz"])
    st = np.asarray(stab["stable"], bool)
    ax.plot(fr[~st], o[~st], "o", mfc="none", ms=3, color="0.6", label="new / unstable")
    ax.plot(fr[st], o[st], "k+", ms=4, label="stable in f, ζ and shape")
    for m in result.modes:
        ax.axvline(m.frequency_hz, color="r", lw=0.6, ls=":")
    ax2 = ax.twinx()
    ax2.semilogy(f, np.sum(np.abs(h) ** 2, axis=0), "C0-", lw=0.7)
    ax.set_xlim(f[0], f[-1])
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("model order")
    ax2.set_ylabel("Σ|H|²")
    ax.set_title("stabilisation diagram; selected modes dotted")
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    p = out / "stabilisation.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p


def _plot_mode_shapes(plt, result, structure: Structure, truth: list[dict] | None,
                      out: Path) -> Path | None:
    """``mode-shapes.png``: each identified shape beside the model's truth (None without
    modes)."""
    nm = len(result.modes)
    if not nm:
        return None
    names = result.sensor_names
    fig, axes = plt.subplots(1, nm, figsize=(max(3.2 * nm, 5), 3.2), squeeze=False)
    truth_s = structure.shape_matrix() if structure is not None else None
    for i, (ax, m) in enumerate(zip(axes[0], result.modes, strict=True)):
        x = np.arange(len(names))
        ax.bar(x - 0.18, m.shape, 0.36, label="identified")
        if truth_s is not None and truth:
            r = int(np.argmin([abs(t.frequency_hz - m.frequency_hz)
                               for t in structure.modes]))
            t = truth_s[:, r] / np.linalg.norm(truth_s[:, r])
            t = t * np.sign(np.dot(t, m.shape) or 1.0)
            ax.bar(x + 0.18, t, 0.36, label="model truth")
            ax.set_title(f"{i + 1}: {m.frequency_hz:.3f} Hz (MAC {truth[i]['mac']:.3f})",
                         fontsize=8)
        else:
            ax.set_title(f"{i + 1}: {m.frequency_hz:.3f} Hz", fontsize=8)
        ax.set_xticks(x, names, fontsize=6, rotation=90)
        ax.axhline(0, color="k", lw=0.6)
    axes[0][0].legend(fontsize=6)
    fig.tight_layout()
    p = out / "mode-shapes.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p


def report_markdown(result, structure: Structure, truth: list[dict] | None) -> list[str]:
    """The lines of ``report.md``: summary, findings, field checks, mode, MAC and dwell
    tables, figures and how to read them."""
    rows = mode_rows(result, truth)
    return (_summary_md(result, structure, len(rows)) + _findings_md(result)
            + _mode_table_md(rows) + _mac_md(result, rows) + _dwell_table_md(result)
            + _skipped_md(result) + _closing_md())


def _summary_md(result, structure: Structure, n_modes: int) -> list[str]:
    """Title, the test in one sentence, the stages' rig time and the fit's reduced χ²."""
    n_points = len(result.survey.arrays()[0])
    md = [f"# Automatic modal test: {structure.name if structure else result.structure}", "",
          f"{n_points} FRF points ({result.settings.survey} survey), {n_modes} modes found "
          f"without being told where they are; {result.simulated_s:.0f} s of test "
          f"({result.simulated_s / 60:.1f} min) simulated in {result.wall_s:.1f} s.", "",
          "| stage | rig time [s] | points |", "|---|---|---|"]
    md += [f"| {s['stage']} | {s['rig_time_s']:.0f} | {s['points']} |" for s in result.stages]
    md += ["", f"Fit: reduced χ² {result.fit.chi2_reduced:.2f} (1 = the data explained to its "
           "noise).", ""]
    return md


def _findings_md(result) -> list[str]:
    """What the fit leaves unexplained, the modes outside the range, the candidates, the
    flagged dwells, then the field checks."""
    from hydromodal.ema.checks import field_text

    unexpl = (unexplained_text(result)
              + outside_text(outside_modes(result.fit), result.f_lo_hz, result.f_hi_hz)
              + candidates_text(result.candidates) + dwell_text(result))
    md = ([f"- **{u}**" for u in unexpl] + [""]) if unexpl else \
        ["The fit explains every channel to its noise over the whole range.", ""]
    return md + ["## Field checks", ""] + [f"- {t}" for t in field_text(result)] + [""]


def _mode_table_md(rows: list[dict]) -> list[str]:
    """The mode table: the fit, its σ, complexity, LSCF cross-check, dwell and truth."""
    md = ["| mode | f [Hz] | ±σ f [Hz] | ζ [%] | ±σ ζ [%] | confidence | MPC | MPD [°] | "
          "LSCF f [Hz] | LSCF ζ [%] | dwell phase [°] | dwell | true mode | Δf [%] | Δζ [%] | "
          "MAC |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        md.append(f"| {r['mode']} | {r['frequency_hz']:.4f} | {r['frequency_std_hz']:.2g} | "
                  f"{r['damping_pct']:.3f} | {r['damping_std_pct']:.2g} | {r['confidence']} | "
                  f"{r['mpc']:.3f} | {r['mpd_deg']:.2f} | "
                  f"{_fmt(r['lscf_frequency_hz'], '.4f')} | "
                  f"{_fmt(r['lscf_damping_pct'], '.3f')} | "
                  f"{_fmt(r['dwell_phase_deg'], '.1f')} | {r['dwell_status'] or '—'} | "
                  f"{r.get('true_mode', '—')} | "
                  f"{_fmt(r.get('frequency_error_pct'), '+.3f')} | "
                  f"{_fmt(r.get('damping_error_pct'), '+.2f')} | "
                  f"{_fmt(r.get('mac_vs_truth'), '.4f')} |")
    return md


def _mac_md(result, rows: list[dict]) -> list[str]:
    """The MAC matrix between the identified modes (nothing without modes)."""
    if not rows:
        return []
    md = ["", "MAC between identified modes:", "",
          "| | " + " | ".join(str(i + 1) for i in range(len(rows))) + " |",
          "|---|" + "---|" * len(rows)]
    for i, line in enumerate(result.mac_matrix):
        md.append(f"| {i + 1} | " + " | ".join(f"{v:.3f}" for v in line) + " |")
    return md


def _dwell_table_md(result) -> list[str]:
    """The tuned-sinusoidal dwells and their phase-resonance checks (nothing without)."""
    if not result.dwell_results:
        return []
    md = ["", "Tuned-sinusoidal dwells (plan `dwell-plan.txt`, one short dwell per mode "
          "settled from the identified poles, amplitude compensator off; phase "
          "tolerance ±10° about -90°):", "",
          "| mode | f [Hz] | A [mm] | achieved [mm] | rig time [s] | phase [°] | "
          "mode alone [°] | ±σ [°] | check | refined f [Hz] | note |",
          "|---|---|---|---|---|---|---|---|---|---|---|"]
    for d in result.dwell_results:
        i = d["mode"] - 1
        c = result.dwells[i] if 0 <= i < len(result.dwells) else {}
        note = c.get("reason") or c.get("refined_note") or ""
        md.append(f"| {d['mode']} | {d['frequency_hz']:.4f} | {d['amplitude_mm']:.3f} | "
                  f"{_fmt(d['achieved_amplitude_mm'], '.4f')} | "
                  f"{_fmt(d['duration_s'], '.1f')} | {_fmt(c.get('phase_deg'), '.1f')} | "
                  f"{_fmt(c.get('mode_phase_deg'), '.1f')} | "
                  f"{_fmt(c.get('phase_std_deg'), '.2f')} | "
                  f"{c.get('status') or d['status']} | "
                  f"{_fmt(c.get('refined_frequency_hz'), '.5f')} | {note} |")
    return md


def _skipped_md(result) -> list[str]:
    """The modes left without a dwell by the dwell budget (nothing when none)."""
    skipped = [(i + 1, c) for i, c in enumerate(result.dwells)
               if c.get("status") == "skipped"]
    if not skipped:
        return []
    return ["", "Modes not dwelled (the dwell budget, `--dwell-budget`): " + "; ".join(
        f"mode {i} ({c['reason']})" for i, c in skipped)]


def _closing_md() -> list[str]:
    """The figures and how to read confidence, complexity and phase resonance."""
    return ["", "![FRFs](frf.png)", "", "![stabilisation](stabilisation.png)", "",
            "![mode shapes](mode-shapes.png)", "",
            "Confidence: σ from the joint fit's covariance; 'high' when the pole is stable "
            "over many model orders and its σ are small, 'low' when it rests on few orders or "
            "its residues are barely significant.  Complexity: MPC 1 and MPD 0° for a normal "
            "(real) mode; a lower MPC and a larger MPD (the magnitude-weighted mean phase "
            "deviation of the modal constants from their best straight line) for a complex "
            "one (non-proportional damping).  Phase resonance: at a mode the displacement "
            "at the sensor of largest modal constant lags the force by 90°; a dwell whose "
            "phase is more than the tolerance from -90° is flagged, and its refined "
            "frequency is published only when it agrees with the fit (docs/model-notes.md "
            "§26); the fitted frequency is the result."]


# ---- a multi-input test (issue 22, docs/model-notes.md §45) -------------------------------
def mimo_mode_rows(result, truth: list[dict] | None) -> list[dict]:
    """One JSON-able row per mode of a multi-input test
    (:class:`hydromodal.ema.mimo_run.MimoResult`): pole, participation per exciter,
    shape per sensor, CMIF ratio, significance, and the truth where the twin knows it."""
    rows = []
    for i, m in enumerate(result.modes):
        pm = m.mode
        row = {"mode": i + 1, "frequency_hz": pm.frequency_hz,
               "damping_pct": pm.damping_ratio * 100,
               "participation": {x: {"re": float(v.real), "im": float(v.imag)}
                                 for x, v in zip(result.exciter_names, pm.participation,
                                                 strict=True)},
               "shape": {s: float(v) for s, v in zip(result.sensor_names, pm.shape,
                                                     strict=True)},
               "mpc": pm.mpc, "significance": pm.significance,
               "stable_orders": pm.stable_orders, "repeated_root": pm.repeated_root,
               "cmif_ratio": m.cmif_ratio}
        if truth:
            row.update(_truth_columns(truth[i]))
        rows.append(row)
    return rows


def _participation_text(row: dict) -> str:
    return " ".join(f"{x} {v['re']:+.3f}{v['im']:+.3f}j" for x, v in
                    row["participation"].items())


def mimo_check_text(result) -> list[str]:
    """The reciprocity and driving-point checks in sentences (what applies)."""
    ex, sn = result.exciter_names, result.sensor_names
    ds = result.driving_sensors
    out = []
    if sum(s is not None for s in ds) < 2:
        have = [f"{ex[i]} ({sn[s]})" for i, s in enumerate(ds) if s is not None]
        out.append("reciprocity: not checked (it needs two exciter points that carry a "
                   f"sensor; {'only ' + ', '.join(have) if have else 'none'} does)")
    else:
        worst = max(result.reciprocity, key=lambda c: c.relative_difference)
        bad = [c for c in result.reciprocity if not c.ok]
        out.append(f"reciprocity: {len(result.reciprocity)} mode band(s), largest "
                   f"difference {100 * worst.relative_difference:.2f} % "
                   f"({ex[worst.ref_a]}/{ex[worst.ref_b]} at {worst.frequency_hz:.3f} Hz); "
                   + (f"{len(bad)} beyond the 2 % limit and the noise" if bad else
                      "every band within the 2 % limit"))
    for c in result.driving_point:
        out.append(f"driving point {ex[c.ref]} ({sn[ds[c.ref]]}): {100 * c.share_in_range:.0f}"
                   f" % of the lines in [0°, 180°], worst excursion {c.worst_deg:.1f}°, "
                   "phase at the modes " + ", ".join(f"{p:.0f}°" for p in c.phase_at_modes_deg)
                   + ("" if c.ok else " -- a sensor or load cell polarity to check"))
    if not result.driving_point:
        out.append("driving-point phase: not checked (no exciter point carries a sensor)")
    return out


def mimo_text(result, rows: list[dict], truth: bool) -> list[str]:
    """The command line's lines of a multi-input test."""
    sv = result.survey_json()
    head = (f"{'mode':>4} {'f [Hz]':>9} {'ζ [%]':>7} {'CMIF σ2/σ1':>10} "
            f"{'participation':>30}")
    if truth:
        head += f" {'Δf [%]':>8} {'Δζ [%]':>7} {'MAC':>7}"
    lines = [f"EMA of {result.structure} with {len(result.exciter_names)} exciters "
             f"({', '.join(result.exciter_names)}): {sv['lines']} lines, {sv['blocks']} "
             f"{sv['design']} blocks of {sv['periods_averaged']} periods of "
             f"{sv['period_s']:.0f} s; {len(rows)} modes; whole test "
             f"{result.simulated_s:.0f} s of rig time, simulated in {result.wall_s:.1f} s",
             f"input condition number median {sv['condition_median']:.2f}, max "
             f"{sv['condition_max']:.2f}; multiple coherence median "
             f"{_fmt(sv['multiple_coherence_median'], '.5f')}, min "
             f"{_fmt(sv['multiple_coherence_min'], '.4f')}", head]
    for r in rows:
        s = (f"{r['mode']:4d} {r['frequency_hz']:9.4f} {r['damping_pct']:7.3f} "
             f"{r['cmif_ratio']:10.3f} {_participation_text(r):>30}")
        if truth:
            s += (f" {r['frequency_error_pct']:+8.3f} {r['damping_error_pct']:+7.2f} "
                  f"{r['mac_vs_truth']:7.4f}")
        lines.append(s)
    if not rows:
        lines.append(f"no mode in {result.f_lo_hz:g}-{result.f_hi_hz:g} Hz")
    lines += mimo_check_text(result)
    lines += mimo_dwell_text(result) or ["appropriated dwells: none run"]
    return lines


def mimo_dwell_text(result) -> list[str]:
    """One line per appropriated dwell (docs/model-notes.md §46): status, the dwell's MIF,
    the largest sensor phase deviation from -90°, the force ratio and what set the level."""
    out = []
    for d in result.dwells:
        ratio = ", ".join(f"{x} {v:+.3f}" for x, v in zip(d["exciters"], d["target_ratio"],
                                                         strict=False))
        line = (f"appropriated dwell, mode at {d['frequency_hz']:.4f} Hz: {d['status']}; "
                f"MIF {_fmt(d.get('mif'), '.4f')} (predicted "
                f"{_fmt(d.get('predicted_mif'), '.4f')}), largest phase deviation "
                f"{_fmt(d.get('max_phase_dev_deg'), '.2f')}° from -90°, force ratio "
                f"{ratio or '—'}")
        if d.get("ratio_error") is not None:
            line += f" (achieved within {100 * d['ratio_error']:.2f} %)"
        if d.get("refined_frequency_hz"):
            line += f"; natural frequency from the phase {d['refined_frequency_hz']:.5f} Hz"
        if d.get("reason"):
            line += f" -- {d['reason']}"
        out.append(line)
    return out


def write_mimo_report(result, structure: Structure, out: Path, truth: list[dict] | None
                      ) -> list[Path]:
    """``report.md`` and ``cmif.png`` of a multi-input test in ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    rows = mimo_mode_rows(result, truth)
    frf = result.frf
    fig, axes = plt.subplots(2, 1, figsize=(10, 7), sharex=True)
    for k, s in enumerate(result.cmif):
        axes[0].semilogy(frf.freqs_hz, s, lw=0.9, label=f"σ{k + 1}")
    for m in result.modes:
        for ax in axes:
            ax.axvline(m.frequency_hz, color="k", lw=0.5, ls="--", alpha=0.5)
    axes[0].set_ylabel("CMIF [(m/s²)/N]")
    axes[0].legend(fontsize=8)
    axes[1].semilogy(frf.freqs_hz, frf.condition, lw=0.9, color="C3")
    axes[1].set_ylabel("cond(G_xx)")
    axes[1].set_xlabel("frequency [Hz]")
    axes[0].set_title(f"{result.structure}: CMIF (singular values of H per line), "
                      "identified modes (dashed)")
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    png = out / "cmif.png"
    fig.savefig(png, dpi=110)
    plt.close(fig)
    sv = result.survey_json()
    ex = result.exciter_names
    md = [f"# Automatic modal test with {len(ex)} exciters: {result.structure}", "",
          f"Exciters {', '.join(ex)} in lockstep on one clock; {sv['design']} multisine, "
          f"{sv['blocks']} blocks of {sv['periods_averaged']} averaged periods of "
          f"{sv['period_s']:.0f} s ({sv['lines']} lines, "
          f"{_fmt(sv['line_spacing_hz'], '.3g')} Hz apart; transient periods discarded "
          f"{sv['periods_discarded']}); H1 MIMO per line, poly-reference identification "
          f"(pLSCF, poly-reference LSFD); {result.simulated_s:.0f} s of test simulated in "
          f"{result.wall_s:.1f} s.", "",
          "| stage | rig time [s] |", "|---|---|"]
    md += [f"| {s['stage']} | {s['rig_time_s']:.0f} |" for s in result.stages]
    md += ["", f"Input spectral matrix condition number: median {sv['condition_median']:.2f}"
           f", max {sv['condition_max']:.2f}.  Multiple coherence: median "
           f"{_fmt(sv['multiple_coherence_median'], '.5f')}, min "
           f"{_fmt(sv['multiple_coherence_min'], '.4f')}.", "", "## Modes", "",
           "| mode | f [Hz] | ζ [%] | " + " | ".join(f"L {x}" for x in ex)
           + " | CMIF σ2/σ1 | MPC | significance | repeated root | true mode | Δf [%] | "
           "Δζ [%] | MAC |", "|---|---|---|" + "---|" * len(ex) + "---|---|---|---|---|---|"
           "---|---|"]
    for r in rows:
        md.append(f"| {r['mode']} | {r['frequency_hz']:.4f} | {r['damping_pct']:.3f} | "
                  + " | ".join(f"{v['re']:+.3f}{v['im']:+.3f}j"
                               for v in r["participation"].values())
                  + f" | {r['cmif_ratio']:.3f} | {r['mpc']:.3f} | {r['significance']:.3g} | "
                  f"{'yes' if r['repeated_root'] else 'no'} | {r.get('true_mode', '—')} | "
                  f"{_fmt(r.get('frequency_error_pct'), '+.3f')} | "
                  f"{_fmt(r.get('damping_error_pct'), '+.2f')} | "
                  f"{_fmt(r.get('mac_vs_truth'), '.4f')} |")
    if rows:
        md += ["", "Shapes (real, unit norm):", "",
               "| sensor | " + " | ".join(str(r["mode"]) for r in rows) + " |",
               "|---|" + "---|" * len(rows)]
        for s in result.sensor_names:
            md.append(f"| {s} | " + " | ".join(f"{r['shape'][s]:+.4f}" for r in rows) + " |")
        md += ["", "MAC between identified modes:", "",
               "| | " + " | ".join(str(i + 1) for i in range(len(rows))) + " |",
               "|---|" + "---|" * len(rows)]
        for i, line in enumerate(result.mac_matrix):
            md.append(f"| {i + 1} | " + " | ".join(f"{v:.3f}" for v in line) + " |")
    md += ["", "## Checks", ""] + [f"- {t}" for t in mimo_check_text(result)]
    md += ["", "## Appropriated dwells", ""]
    if result.dwells:
        md += ["| mode f [Hz] | status | MIF | predicted MIF | max \\|phase + 90°\\| [°] | "
               + " | ".join(f"F {x}" for x in ex) + " | ratio error | f from the phase [Hz] |",
               "|---|---|---|---|---|" + "---|" * len(ex) + "---|---|"]
        for d in result.dwells:
            md.append(f"| {d['frequency_hz']:.4f} | {d['status']} | {_fmt(d.get('mif'), '.4f')}"
                      f" | {_fmt(d.get('predicted_mif'), '.4f')} | "
                      f"{_fmt(d.get('max_phase_dev_deg'), '.2f')} | "
                      + " | ".join(f"{v:+.3f}" for v in d["target_ratio"])
                      + f" | {_fmt(d.get('ratio_error'), '.2%')} | "
                      f"{_fmt(d.get('refined_frequency_hz'), '.5f')} |")
        md += ["", "Force ratios from the identification (unit norm, real: in phase or in "
               "antiphase), each exciter's amplitude compensator holding its share; MIF of "
               "the dwell from the measured forces and responses (1: the mode alone)."]
    else:
        md.append("None run.")
    md += ["", "## Identification log", ""] + [f"- {t}" for t in result.fit.log]
    md += ["", "![CMIF](cmif.png)", "",
           "CMIF: a mode shows as a peak of the first singular value; a repeated or close "
           "pair as peaks of the first and the second at one frequency (σ2/σ1 near 1 at "
           "the mode).  Participation L: how much each exciter drives the mode (unit norm; "
           "equal magnitudes in phase or in antiphase for a symmetric structure's modes)."]
    p = out / "report.md"
    p.write_text("\n".join(md) + "\n")
    return [p, png]
