"""Build the controller's parameter and state arrays from a configuration."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hydromodal.config import RigConfig
from hydromodal.control import layout as L
from hydromodal.control.acquisition import lowpass_coefficients
from hydromodal.errors import InputError


@dataclass(frozen=True)
class Signal:
    """Generator settings in SI units: ``kind`` is ``"hold"``, ``"step"`` or ``"sine"``."""

    kind: str = "hold"
    amplitude_m: float = 0.0
    frequency_hz: float = 0.0
    offset_m: float = 0.0
    start_s: float = 0.0

    def validate(self, cfg: RigConfig) -> None:
        """Refuse settings that would drive the reference past the stroke."""
        if self.kind not in ("hold", "step", "sine"):
            raise InputError(f"signal kind must be hold, step or sine, not {self.kind!r}")
        for name in ("amplitude_m", "frequency_hz", "offset_m", "start_s"):
            v = getattr(self, name)
            if not math.isfinite(v):
                raise InputError(f"signal {name} = {v!r} must be finite")
        half = 0.5 * cfg.actuator.stroke_m
        if self.kind == "sine":
            if self.amplitude_m <= 0:
                raise InputError("sine amplitude must be > 0 mm")
            nyq = 0.25 * cfg.controller.rate_hz
            if not 0 < self.frequency_hz <= nyq:
                raise InputError(
                    f"sine frequency {self.frequency_hz:g} Hz outside (0, {nyq:g}] Hz "
                    "(a quarter of controller.rate_hz)"
                )
            peak = abs(self.offset_m) + self.amplitude_m
        else:
            peak = max(abs(self.offset_m), abs(self.offset_m + self.amplitude_m))
        if peak > half:
            raise InputError(
                f"reference reaches {peak * 1e3:.2f} mm from centre, beyond the stroke "
                f"limit ±{half * 1e3:.2f} mm (actuator.stroke_m / 2)"
            )
        if self.start_s < 0:
            raise InputError("step start time must be >= 0 s")


_KIND = {"hold": L.GEN_HOLD, "step": L.GEN_STEP, "sine": L.GEN_SINE}


def controller_params(cfg: RigConfig, sig: Signal | None = None) -> np.ndarray:
    """Flat parameter array ``cp`` for the compiled tick."""
    sig = sig or Signal()
    c, t, amp, d = cfg.controller, cfg.transducer, cfg.amplifier, cfg.daq
    cp = np.zeros(L.N_CTRL_PARAMS)
    cp[L.C_DT] = 1.0 / c.rate_hz
    cp[L.C_KW] = cfg.kw_v_m
    cp[L.C_XMIN] = cfg.stroke_min_m
    cp[L.C_XMAX] = cfg.stroke_max_m
    cp[L.C_LV_MIN] = t.output_min_v
    cp[L.C_LV_MAX] = t.output_max_v
    cp[L.C_AO_MIN] = max(d.ao_min_v, amp.input_min_v)
    cp[L.C_AO_MAX] = min(d.ao_max_v, amp.input_max_v)
    cp[L.C_KSA] = cfg.ksa_a_v
    cp[L.C_AMP_IN_MIN] = amp.input_min_v
    cp[L.C_AMP_OUT_MIN] = amp.output_min_a
    cp[L.C_AMP_OUT_MAX] = amp.output_max_a
    cp[L.C_KP] = c.kp
    cp[L.C_TI] = c.ti_s
    cp[L.C_TD] = c.td_s
    cp[L.C_N] = c.derivative_filter_n
    cp[L.C_D_ON_MEAS] = 1.0 if c.derivative_on == "measurement" else 0.0
    cp[L.C_FB0 : L.C_FA2 + 1] = lowpass_coefficients(t.filter_cutoff_hz, c.rate_hz, t.filter_order)
    cp[L.C_GEN_KIND] = _KIND[sig.kind]
    cp[L.C_GEN_AMP] = sig.amplitude_m
    cp[L.C_GEN_FREQ] = sig.frequency_hz
    cp[L.C_GEN_OFFSET] = sig.offset_m
    cp[L.C_GEN_T0] = sig.start_s
    return cp


def controller_state() -> np.ndarray:
    """A fresh controller state (power-on)."""
    return np.zeros(L.N_CTRL_STATES)
