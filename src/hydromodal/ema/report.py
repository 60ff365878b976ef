"""Report of an automatic EMA run: Markdown, PNG figures, FRF table, mode table."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from hydromodal.ema.run import _fit_linear, _model_matrix  # noqa: E402
from hydromodal.plant.structure import Structure  # noqa: E402


def mode_rows(result: dict, truth: list[dict] | None) -> list[dict]:
    rows = []
    picks = result.get("lscf", {}).get("picks", [])
    for i, m in enumerate(result["modes"]):
        row = {"mode": i + 1, "frequency_hz": m.frequency_hz, "damping_pct": m.damping_ratio * 100,
               "half_power_damping_pct": m.half_power_damping * 100,
               "dwell_phase_deg": m.dwell_phase_deg,
               "refined_frequency_hz": m.refined_frequency_hz, "fit_points": m.points,
               "shape": [float(v) for v in m.shape],
               "lscf_frequency_hz": picks[i][0] if i < len(picks) else None,
               "lscf_damping_pct": picks[i][1] * 100 if i < len(picks) else None}
        if truth:
            t = truth[i]
            row.update({"true_mode": t["true_mode"], "frequency_error_pct":
                        t["frequency_error_pct"], "damping_error_pct": t["damping_error_pct"],
                        "mac_vs_truth": t["mac"]})
        rows.append(row)
    return rows


def write_report(result: dict, structure: Structure, out: Path, truth: list[dict]) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    files = []
    f, h = result["survey"].arrays()
    names = structure.sensor_names
    # FRF table
    p = out / "frf.csv"
    with open(p, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["frequency_hz", "force_n", "quality", *[f"{n}_re" for n in names],
                    *[f"{n}_im" for n in names]])
        sv = result["survey"]
        order = np.argsort(sv.freqs)
        for j in order:
            hj = sv.h[j]
            w.writerow([sv.freqs[j], sv.force_n[j], sv.quality[j], *hj.real, *hj.imag])
    files.append(p)
    # FRF figure with the fitted modes
    fig, axes = plt.subplots(2, 1, figsize=(10, 7), sharex=True)
    for k, n in enumerate(names):
        axes[0].semilogy(f, np.abs(h[k]), ".-", ms=3, lw=0.8, label=n)
        axes[1].plot(f, np.degrees(np.angle(h[k])), ".", ms=3)
    for m in result["modes"]:
        for ax in axes:
            ax.axvline(m.frequency_hz, color="k", lw=0.6, ls=":")
    fg = np.linspace(f[0], f[-1], 2000)
    truth_h = structure.accelerance(fg)
    for k in range(len(names)):
        axes[0].semilogy(fg, np.abs(truth_h[k]), "k-", lw=0.4, alpha=0.5)
    axes[0].set_ylabel("|accelerance| [(m/s²)/N]")
    axes[1].set_ylabel("phase [deg]")
    axes[1].set_xlabel("frequency [Hz]")
    axes[0].set_title(f"FRFs of {structure.name}: stepped-sine points (dots), model truth "
                      "(thin black), identified modes (dotted)")
    axes[0].legend(fontsize=8, ncol=3)
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    p = out / "frf.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    files.append(p)
    # fit plots per mode
    nm = len(result["modes"])
    if nm:
        fig, axes = plt.subplots(1, nm, figsize=(4 * nm, 3.6), squeeze=False)
        for ax, m in zip(axes[0], result["modes"], strict=True):
            band = np.abs(f - m.frequency_hz) <= max(6 * m.damping_ratio * m.frequency_hz,
                                                     3 * np.min(np.diff(f)))
            fb, hb = f[band], h[:, band]
            k = int(np.argmax(np.max(np.abs(hb), axis=1)))
            fg2 = np.linspace(fb[0], fb[-1], 400)
            scale = np.max(np.abs(hb))
            coef, _ = _fit_linear(2 * math.pi * fb, hb[k] / scale, 2 * math.pi * m.frequency_hz,
                                  m.damping_ratio)
            model = _model_matrix(2 * math.pi * fg2, 2 * math.pi * m.frequency_hz,
                                  m.damping_ratio) @ coef * scale
            ax.plot(fb, np.abs(hb[k]), "o", ms=3, label=f"{names[k]} measured")
            ax.plot(fg2, np.abs(model), "-", label="fit")
            ax.set_title(f"{m.frequency_hz:.4f} Hz, ζ {m.damping_ratio * 100:.3f} %")
            ax.set_xlabel("frequency [Hz]")
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=7)
        fig.tight_layout()
        p = out / "fits.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        files.append(p)
        # mode shapes
        truth_s = structure.shape_matrix()
        fig, axes = plt.subplots(1, nm, figsize=(4 * nm, 3.2), squeeze=False)
        for i, (ax, m) in enumerate(zip(axes[0], result["modes"], strict=True)):
            x = np.arange(len(names))
            r = int(np.argmin([abs(t.frequency_hz - m.frequency_hz) for t in structure.modes]))
            t = truth_s[:, r] / np.linalg.norm(truth_s[:, r])
            t = t * np.sign(np.dot(t, m.shape) or 1.0)
            ax.bar(x - 0.18, m.shape, 0.36, label="identified")
            ax.bar(x + 0.18, t, 0.36, label="model truth")
            ax.set_xticks(x, names)
            ax.set_title(f"mode {i + 1}: {m.frequency_hz:.3f} Hz (MAC {truth[i]['mac']:.4f})")
            ax.axhline(0, color="k", lw=0.6)
            ax.legend(fontsize=7)
        fig.tight_layout()
        p = out / "mode-shapes.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        files.append(p)
    # stabilisation diagram of the LSCF cross-check
    stab = result.get("lscf", {}).get("stabilisation", [])
    if stab:
        fig, ax = plt.subplots(figsize=(10, 4))
        for order, fn in stab:
            fn = fn[(fn >= f[0]) & (fn <= f[-1])]
            ax.plot(fn, np.full(fn.size, order), "k.", ms=2)
        ax2 = ax.twinx()
        ax2.semilogy(f, np.sum(np.abs(h) ** 2, axis=0), "C0-", lw=0.8)
        for m in result["modes"]:
            ax.axvline(m.frequency_hz, color="r", lw=0.6, ls=":")
        ax.set_xlabel("frequency [Hz]")
        ax.set_ylabel("LSCF model order")
        ax2.set_ylabel("Σ|H|²")
        ax.set_title("LSCF (sdypy-EMA) poles per model order on the survey grid; "
                     "identified modes dotted")
        fig.tight_layout()
        p = out / "stabilisation.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        files.append(p)
    # Markdown
    rows = mode_rows(result, truth)
    md = [f"# Automatic modal test: {structure.name}", "",
          f"{len(result['survey'].freqs)} stepped-sine FRF points, {len(rows)} modes found "
          f"without being told where they are; {result['simulated_s']:.0f} s of test simulated "
          f"in {result['wall_s']:.1f} s.", "",
          "| mode | f [Hz] | ζ [%] | ζ half-power [%] | LSCF f [Hz] | LSCF ζ [%] | "
          "dwell phase [°] | refined f [Hz] | true mode | Δf [%] | Δζ [%] | MAC |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lf, lz = r["lscf_frequency_hz"], r["lscf_damping_pct"]
        md.append(f"| {r['mode']} | {r['frequency_hz']:.4f} | {r['damping_pct']:.3f} | "
                  f"{r['half_power_damping_pct']:.3f} | "
                  f"{lf if lf is None else format(lf, '.4f')} | "
                  f"{lz if lz is None else format(lz, '.3f')} | {r['dwell_phase_deg']:.1f} | "
                  f"{r['refined_frequency_hz']:.4f} | {r.get('true_mode', '—')} | "
                  f"{r.get('frequency_error_pct', math.nan):+.3f} | "
                  f"{r.get('damping_error_pct', math.nan):+.2f} | "
                  f"{r.get('mac_vs_truth', math.nan):.4f} |")
    md += ["", "MAC between identified modes:", "",
           "| | " + " | ".join(str(i + 1) for i in range(len(rows))) + " |",
           "|---|" + "---|" * len(rows)]
    for i, line in enumerate(result["mac_matrix"]):
        md.append(f"| {i + 1} | " + " | ".join(f"{v:.3f}" for v in line) + " |")
    md += ["", "Tuned-sinusoidal dwells (plan `dwell-plan.txt`, amplitude compensator on):", "",
           "| mode | f [Hz] | A [mm] | achieved [mm] | MH error [%] | R_c | status |",
           "|---|---|---|---|---|---|---|"]
    for d in result["dwell_results"]:
        md.append(f"| {d['mode']} | {d['frequency_hz']:.4f} | {d['amplitude_mm']:.3f} | "
                  f"{d['achieved_amplitude_mm'] or math.nan:.4f} | "
                  f"{d['main_harmonic_error_pct'] or math.nan:.5f} | "
                  f"{d['compensation_ratio'] or math.nan:.4f} | {d['status']} |")
    md += ["", "![FRFs](frf.png)", "", "![fits](fits.png)", "",
           "![stabilisation](stabilisation.png)", "", "![mode shapes](mode-shapes.png)",
           "", "Phase resonance: the displacement response at the sensor of largest modal "
           "constant lags the force by 90° at a mode; the dwell phase is measured there and "
           "the refined frequency is the single-mode estimate f (1 + ζ (φ + 90°)).  With a "
           "single exciter, neighbouring modes shift that phase by a few degrees, so the "
           "identified frequency (from the fit) is the one reported as the result."]
    p = out / "report.md"
    p.write_text("\n".join(md) + "\n")
    files.append(p)
    p = out / "dwell-plan.txt"
    p.write_text(result["plan_text"])
    files.append(p)
    return files
