"""Controller characterisation (ch. 4, Figs. 4.12-4.13): FRFs of the controlled system
(reference -> position) and of the servo-hydraulic system (valve current -> position)
from repeated sine records, and the linear model's predictions for comparison."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import control as ct
import numpy as np

from hydromodal.analysis.frf import FrfPoint, sine_frf
from hydromodal.config import RigConfig
from hydromodal.control.params import Signal
from hydromodal.errors import InputError
from hydromodal.plant.linear import transfer_functions
from hydromodal.rig.base import Rig
from hydromodal.rig.factory import make_twin
from hydromodal.runtime.controller import Controller
from hydromodal.runtime.loop_model import sampled_loop


def closed_loop_tf(cfg: RigConfig) -> ct.TransferFunction:
    """Linear model's controlled system X/R: ZOH plant, the tick's PID and filter
    (:func:`hydromodal.runtime.loop_model.sampled_loop`, ``derivative_on`` honoured)."""
    return sampled_loop(cfg).closed_loop


def model_response(sys: ct.LTI, freqs_hz: np.ndarray) -> np.ndarray:
    """Complex frequency response at the given frequencies."""
    return np.squeeze(ct.frequency_response(sys, 2 * math.pi * np.asarray(freqs_hz)).complex)


def measure(cfg: RigConfig, freqs_hz: list[float], amplitude_m: float, records: int = 6,
            record_s: float = 10.0, settle_s: float = 2.0, model: str = "nonlinear",
            progress=None, rig_factory: Callable[[], Rig] | None = None) -> dict:
    """Run the sine tests and estimate both FRFs per frequency.

    Each frequency runs on a fresh rig from ``rig_factory`` (default: the digital twin of
    ``cfg``), which is made safe and closed whatever happens.
    """
    out_cs, out_sh = [], []
    factory = rig_factory or (lambda: make_twin(cfg, model))
    for k, f in enumerate(freqs_hz):
        rig = factory()
        try:
            recs_cs, recs_sh = _sine_records(cfg, rig, f, amplitude_m, records, record_s,
                                             settle_s)
        finally:
            rig.close()
        fs = cfg.controller.rate_hz
        out_cs.append(sine_frf(recs_cs, fs, f))
        out_sh.append(sine_frf(recs_sh, fs, f))
        if progress:
            progress(k + 1, len(freqs_hz))
    return {"controlled": out_cs, "servo_hydraulic": out_sh}


def _sine_records(cfg: RigConfig, rig: Rig, f: float, amplitude_m: float, records: int,
                  record_s: float, settle_s: float):
    """``records`` captures of a settled sine at ``f`` on ``rig``: (reference, position)
    and (valve current, position) pairs; the controller is shut down whatever happens."""
    amp = min(amplitude_m, cfg.limits.max_acceleration_m_s2 / (2 * math.pi * f) ** 2)
    ctl = Controller(cfg, rig)
    try:
        ctl.advance(0.05)
        ctl.start_motion()
        ctl.advance(0.1)
        ctl.set_signal(Signal("sine", amp, f))
        ctl.start_signal()
        ctl.advance(settle_s + ctl.fade_s)
        recs_cs, recs_sh = [], []
        for _ in range(records):
            if ctl.tripped:
                break
            ctl.start_capture()
            ctl.advance(record_s)
            d = ctl.stop_capture()
            recs_cs.append((d["reference"], d["feedback_raw"]))
            recs_sh.append((d["valve_current"], d["feedback_raw"]))
        if ctl.tripped:
            raise InputError(f"{f:g} Hz: the rig tripped ({ctl.tripped})")
        return recs_cs, recs_sh
    finally:
        ctl.shutdown()


def from_recordings(paths: list[str | Path], frequency_hz: float) -> dict:
    """Both FRFs at one frequency from recorded HDF5 runs (one record per file)."""
    from hydromodal.runtime.run_reader import read_run

    recs_cs, recs_sh, fs = [], [], None
    for p in paths:
        run = read_run(p)
        fs = run.rate_hz
        d = run.data
        keep = d["mode"] > 0.5
        recs_cs.append((d["reference"][keep], d["feedback_raw"][keep]))
        recs_sh.append((d["valve_current"][keep], d["feedback_raw"][keep]))
    return {"controlled": [sine_frf(recs_cs, fs, frequency_hz)],
            "servo_hydraulic": [sine_frf(recs_sh, fs, frequency_hz)]}


def compare(cfg: RigConfig, points: list[FrfPoint]) -> list[dict]:
    """Each measured point beside the linear closed-loop model."""
    f = np.array([p.frequency_hz for p in points])
    hm = np.atleast_1d(model_response(closed_loop_tf(cfg), f))
    out = []
    for p, m in zip(points, hm, strict=True):
        dmag = 20 * math.log10(abs(p.h) / abs(m))
        dph = (math.degrees(np.angle(p.h / m)) + 180) % 360 - 180
        out.append({"frequency_hz": p.frequency_hz, "magnitude_db": p.magnitude_db,
                    "phase_deg": p.phase_deg, "coherence": p.coherence,
                    "model_magnitude_db": 20 * math.log10(abs(m)),
                    "model_phase_deg": math.degrees(np.angle(m)),
                    "delta_db": dmag, "delta_deg": dph, "records": p.records})
    return out


def plot(cfg: RigConfig, result: dict, path: str) -> None:
    """Bode plots of both FRFs with the linear model."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(11, 6), sharex=True)
    fgrid = np.logspace(-1, math.log10(40), 300)
    models = {"controlled": closed_loop_tf(cfg),
              "servo_hydraulic": transfer_functions(cfg)["G12"]}
    for j, key in enumerate(("controlled", "servo_hydraulic")):
        pts = result[key]
        f = [p.frequency_hz for p in pts]
        hm = model_response(models[key], fgrid)
        axes[0, j].semilogx(fgrid, 20 * np.log10(np.abs(hm)), "k-", lw=1, label="linear model")
        axes[0, j].semilogx(f, [p.magnitude_db for p in pts], "o", label="measured (H1)")
        axes[1, j].semilogx(fgrid, np.degrees(np.angle(hm)), "k-", lw=1)
        axes[1, j].semilogx(f, [p.phase_deg for p in pts], "o")
        axes[0, j].set_title({"controlled": "controlled system: position / reference",
                              "servo_hydraulic": "servo-hydraulic: position / valve current "
                                                 "[m/A]"}[key])
        axes[0, j].set_ylabel("magnitude [dB]")
        axes[1, j].set_ylabel("phase [deg]")
        axes[1, j].set_xlabel("frequency [Hz]")
        for ax in axes[:, j]:
            ax.grid(True, which="both", alpha=0.3)
        axes[0, j].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


__all__ = ["measure", "compare", "closed_loop_tf", "from_recordings", "plot"]
