"""Tables (CSV + Markdown, the thesis's columns) and figures of a tuning campaign.

The report is an edge: it reads the runs in their JSON form (``TuningRun.to_json()``,
thesis units, the keys of ``tune --json``; the mapping is in
:mod:`hydromodal.tuning.condition`)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def _fmt(v, spec: str = ".4g") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    return format(v, spec)


TABLES = {
    # name: (title, [(header, key, format)])
    "gains": ("Characteristic proportional gains and their step responses (§2.3.4 steps 2-4, "
              "Figs. 2.20-2.23)", [
                  ("f [Hz]", "frequency_hz", ".1f"), ("A [mm]", "amplitude_mm", ".2f"),
                  ("Sp [mm/s]", "sp_mm_s", ".2f"), ("Spc [mm/s]", "spc_mm_s", ".2f"),
                  ("K_u", "k_u", ".4g"), ("T_u [s]", "t_u_s", ".4g"),
                  ("K_u linear", "k_u_linear", ".4g"), ("K_spc", "k_spc", ".4g"),
                  ("Sr@K_spc [mm/s]", "sr_at_k_spc_mm_s", ".2f"),
                  ("OS@K_spc [%]", "overshoot_at_k_spc_pct", ".2f"), ("K_sp", "k_sp", ".4g"),
                  ("Sr@K_sp [mm/s]", "sr_at_k_sp_mm_s", ".2f"), ("K_OS", "k_os", ".4g"),
                  ("Sr@K_OS [mm/s]", "sr_at_k_os_mm_s", ".2f"), ("K_CD", "k_cd", ".4g"),
                  ("Sr@K_CD [mm/s]", "sr_at_k_cd_mm_s", ".2f")]),
    "errors_reference_gain": ("Errors on sines at K_OS (if below K_spc) or K_spc "
                              "(Tables 2.6, 2.7)", [
                                  ("f [Hz]", "frequency_hz", ".1f"),
                                  ("A [mm]", "amplitude_mm", ".2f"), ("gain", "ref_gain", "s"),
                                  ("Kp", "ref_kp", ".4g"),
                                  ("Error at main harmonic [%]", "ref_mh", ".4f"),
                                  ("Static error [%]", "ref_static", ".4f")]),
    "errors_k_sine": ("Errors on sines at K_sine, the minimum-error gain (Table 2.8)", [
        ("f [Hz]", "frequency_hz", ".1f"), ("A [mm]", "amplitude_mm", ".2f"),
        ("K_sine", "k_sine", ".4g"), ("Error at main harmonic [%]", "main_harmonic_error_pct",
                                      ".5f"),
        ("Static error [%]", "static_error_pct", ".5f"), ("THD [%]", "thd_pct", ".3f"),
        ("harmonics > 2 %", "harmonic_orders", "s")]),
    "errors_compensated": ("Errors with the amplitude compensator at K_sine "
                           "(Tables 2.9, 2.10)", [
                               ("f [Hz]", "frequency_hz", ".1f"),
                               ("A [mm]", "amplitude_mm", ".2f"), ("Kp", "k_sine", ".4g"),
                               ("Error at main harmonic [%]",
                                "main_harmonic_error_compensated_pct", ".5f"),
                               ("Static error [%]", "static_error_compensated_pct", ".5f"),
                               ("R_c", "compensation_ratio", ".4f")]),
}


def _flat(c: dict) -> dict:
    ref = c.get("reference_gain") or {}
    return {**c, "ref_gain": ref.get("gain"), "ref_kp": ref.get("kp"),
            "ref_mh": ref.get("main_harmonic_error_pct"),
            "ref_static": ref.get("static_error_pct"),
            "harmonic_orders": " ".join(str(h["order"]) for h in c.get("harmonics") or [])}


def write_tables(run: dict, out: Path) -> list[Path]:
    """CSV and Markdown of every table for one (mass, model) run."""
    tag = f"{run['load_mass_kg']:g}kg-{run['model']}"
    rows = [_flat(c) for c in run["conditions"]]
    files = []
    for name, (title, cols) in TABLES.items():
        csv_p = out / f"{tag}-{name}.csv"
        with open(csv_p, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow([h for h, _, _ in cols])
            for r in rows:
                w.writerow(["" if r.get(k) is None else r.get(k) for _, k, _ in cols])
        md = [f"# {title}", "", f"Load mass {run['load_mass_kg']:g} kg, {run['model']} model.",
              "", "| " + " | ".join(h for h, _, _ in cols) + " |",
              "|" + "---|" * len(cols)]
        for r in rows:
            md.append("| " + " | ".join(
                (r.get(k) or "—") if f == "s" else _fmt(r.get(k), f) for _, k, f in cols) + " |")
        notes = [(c["frequency_hz"], n) for c in run["conditions"] for n in c["notes"]]
        if notes and name == "gains":
            md += ["", "Notes:", ""] + [f"- {f:g} Hz: {n}" for f, n in notes]
        md_p = out / f"{tag}-{name}.md"
        md_p.write_text("\n".join(md) + "\n")
        files += [csv_p, md_p]
    p = run["poles"]
    poles_md = out / f"{tag}-poles.md"
    poles_md.write_text(
        "# Pole magnitudes and derivative-time limits (Tables 2.4, 2.5)\n\n"
        "| ω_h [Hz] | ζ_h | ω_h1 [Hz] | ω_h2 [Hz] | ω_sv [Hz] | Td–ω_sv [s] | Td–ω_h1 [s] |\n"
        "|---|---|---|---|---|---|---|\n"
        f"| {p['omega_h_hz']:.2f} | {p['zeta_h']:.3f} | {p['omega_h1_hz']:.2f} | "
        f"{p['omega_h2_hz']:.2f} | {p['omega_sv_hz']:.2f} | {p['td_limit_sv_s']:.5f} | "
        f"{p['td_limit_h1_s']:.5f} |\n")
    files.append(poles_md)
    return files


def plot_speed_profiles(runs: list[dict], mass: float, path: Path) -> None:
    """Sr vs amplitude at K_u, K_CD, K_OS and K_spc with Sp and Spc (Figs. 2.20-2.23)."""
    sel = [r for r in runs if r["load_mass_kg"] == mass]
    fig, axes = plt.subplots(1, len(sel), figsize=(6 * len(sel), 4.5), squeeze=False)
    for ax, run in zip(axes[0], sel, strict=True):
        cs = sorted(run["conditions"], key=lambda c: c["amplitude_mm"])
        a = [c["amplitude_mm"] for c in cs]
        ax.plot(a, [c["sp_mm_s"] for c in cs], "k--", label="Sp")
        ax.plot(a, [c["spc_mm_s"] for c in cs], "k-", label="Spc = √3 Sp")
        for key, lab in (("sr_at_k_u_mm_s", "K_u"), ("sr_at_k_os_mm_s", "K_OS"),
                         ("sr_at_k_cd_mm_s", "K_CD"), ("sr_at_k_spc_mm_s", "K_spc")):
            pts = [(c["amplitude_mm"], c[key]) for c in cs if c.get(key) is not None]
            if pts:
                ax.plot(*zip(*pts, strict=True), "o-", ms=4, label=f"Sr at {lab}")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("amplitude [mm]")
        ax.set_ylabel("speed [mm/s]")
        ax.set_title(f"{mass:g} kg, {run['model']} model")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_errors(runs: list[dict], path: Path) -> None:
    """|Main-harmonic error| vs frequency: reference gain, K_sine, compensated."""
    fig, axes = plt.subplots(1, len(runs), figsize=(5.5 * len(runs), 4.2), squeeze=False)
    for ax, run in zip(axes[0], runs, strict=True):
        cs = run["conditions"]
        f = [c["frequency_hz"] for c in cs]
        for key, lab in (("ref_mh", "K_OS / K_spc"), ("main_harmonic_error_pct", "K_sine"),
                         ("main_harmonic_error_compensated_pct", "K_sine + compensator")):
            vals = [_flat(c).get(key) for c in cs]
            pts = [(x, max(abs(v), 1e-7)) for x, v in zip(f, vals, strict=True) if v is not None]
            if pts:
                ax.semilogy(*zip(*pts, strict=True), "o-", ms=4, label=lab)
        ax.axhline(0.05, color="r", lw=0.8, ls=":", label="0.05 %")
        ax.set_xlabel("frequency [Hz]")
        ax.set_ylabel("|main-harmonic error| [%]")
        ax.set_title(f"{run['load_mass_kg']:g} kg, {run['model']}")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_report(runs: list[dict], out: Path) -> list[Path]:
    """Every table and figure into ``out`` (``runs``: ``TuningRun.to_json()`` each)."""
    out.mkdir(parents=True, exist_ok=True)
    files: list[Path] = []
    for run in runs:
        files += write_tables(run, out)
    for mass in sorted({r["load_mass_kg"] for r in runs}):
        p = out / f"speed-profiles-{mass:g}kg.png"
        plot_speed_profiles(runs, mass, p)
        files.append(p)
    p = out / "errors-vs-frequency.png"
    plot_errors(runs, p)
    files.append(p)
    return files
