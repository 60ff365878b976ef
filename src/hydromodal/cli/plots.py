"""Figures: pole map and Bode of G12, time series of a run, step responses per gain."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import control as ct  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from hydromodal.config import RigConfig  # noqa: E402

if TYPE_CHECKING:
    from hydromodal.rig.simulate import SimResult


def plot_model(cfg: RigConfig, path: str) -> None:
    """Pole map (rad/s) and Bode diagram of ``G12 = Xc / I`` (eq. 1.41)."""
    from hydromodal.plant.linear import pole_summary, transfer_functions

    ps = pole_summary(cfg)
    g12 = transfer_functions(cfg)["G12"]
    w = np.logspace(math.log10(2 * math.pi * 0.1), math.log10(2 * math.pi * 2000), 600)
    resp = ct.frequency_response(g12, w)
    mag = np.abs(np.squeeze(resp.complex))
    ph = np.degrees(np.unwrap(np.angle(np.squeeze(resp.complex))))
    fig = plt.figure(figsize=(11, 4.5))
    ax0 = fig.add_subplot(1, 2, 1)
    ax0.plot(ps.hydraulic_poles.real, ps.hydraulic_poles.imag, "x", ms=10, mew=2,
             label="actuator + load")
    ax0.plot(ps.valve_poles.real, ps.valve_poles.imag, "x", ms=10, mew=2, label="servovalve")
    ax0.axvline(0, color="k", lw=0.8)
    ax0.axhline(0, color="k", lw=0.8)
    ax0.set_xscale("symlog", linthresh=10)
    ax0.set_xlabel("Re [rad/s]")
    ax0.set_ylabel("Im [rad/s]")
    ax0.set_title(f"Poles, M_l = {cfg.load.mass_kg:g} kg ({ps.stability})")
    ax0.legend()
    ax0.grid(True, alpha=0.3)
    ax1 = fig.add_subplot(2, 2, 2)
    ax1.semilogx(w / (2 * math.pi), 20 * np.log10(mag))
    ax1.set_ylabel("|G12| [dB m/A]")
    ax1.set_title("G12 = Xc / I")
    ax1.grid(True, which="both", alpha=0.3)
    ax2 = fig.add_subplot(2, 2, 4, sharex=ax1)
    ax2.semilogx(w / (2 * math.pi), ph)
    ax2.set_ylabel("phase [deg]")
    ax2.set_xlabel("frequency [Hz]")
    ax2.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_run(res: SimResult, path: str) -> None:
    """Reference/feedback, error, command and valve current of one run (Fig. A-VI.1)."""
    t = res.time
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    axes[0].plot(t, res.reference * 1e3, label="reference")
    axes[0].plot(t, res.position * 1e3, label="position", lw=1)
    axes[0].plot(t, res.feedback * 1e3, "--", label="feedback (filtered LVDT)", lw=1)
    axes[0].set_ylabel("mm")
    axes[0].legend(loc="best", fontsize=8)
    c = res.config.controller
    axes[0].set_title(f"{res.signal.kind}, {res.model} model, M_l {res.config.load.mass_kg:g} kg,"
                      f" Kp {c.kp:g}, Ti {c.ti_s:g} s, Td {c.td_s:g} s")
    axes[1].plot(t, res.error * 1e3)
    axes[1].set_ylabel("error [mm]")
    axes[2].plot(t, res.command, label="command U [V]")
    axes[2].plot(t, res.valve_current * 1e3, label="valve current [mA]")
    axes[2].legend(loc="best", fontsize=8)
    axes[2].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_gains(runs: list[tuple[str, float, SimResult]], amplitude_mm: float, path: str) -> None:
    """Step responses at several gains, non-linear and linear side by side (Figs. 2.12-2.19)."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    for ax, model in zip(axes, ("nonlinear", "linear"), strict=True):
        for m, kp, res in runs:
            if m == model:
                ax.plot(res.time, res.position * 1e3, label=f"Kp = {kp:g}")
        ax.axhline(amplitude_mm, color="k", lw=0.6, ls=":")
        ax.set_title(f"{amplitude_mm:g} mm step — {model} model")
        ax.set_xlabel("time [s]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_ylabel("position [mm]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
