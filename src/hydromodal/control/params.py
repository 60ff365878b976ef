"""Build the controller's parameter and state arrays from a configuration."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from hydromodal.config import RigConfig
from hydromodal.control import layout as L
from hydromodal.control.acquisition import lowpass_coefficients
from hydromodal.errors import InputError


@dataclass(frozen=True)
class Signal:
    """Generator settings in SI units: ``kind`` is ``"hold"``, ``"step"``, ``"sine"`` or
    ``"wave"`` (a periodic waveform: ``waveform`` is one period normalised to a peak of 1
    at the tick rate, ``amplitude_m`` its peak, ``frequency_hz`` 1 / period)."""

    kind: str = "hold"
    amplitude_m: float = 0.0
    frequency_hz: float = 0.0
    offset_m: float = 0.0
    start_s: float = 0.0
    waveform: np.ndarray | None = field(default=None, compare=False, repr=False)

    def validate(self, cfg: RigConfig) -> None:
        """Refuse settings that would drive the reference past the stroke."""
        if self.kind not in KIND_CODE:
            raise InputError(f"signal kind must be hold, step, sine or wave, not {self.kind!r}")
        for name in ("amplitude_m", "frequency_hz", "offset_m", "start_s"):
            v = getattr(self, name)
            if not math.isfinite(v):
                raise InputError(f"signal {name} = {v!r} must be finite")
        half = cfg.usable_half_stroke_m
        if self.kind == "sine":
            if self.amplitude_m <= 0:
                raise InputError("sine amplitude must be > 0 mm")
            fmax = cfg.limits.max_frequency_hz
            if not 0 < self.frequency_hz <= fmax:
                raise InputError(
                    f"sine frequency {self.frequency_hz:g} Hz outside (0, {fmax:g}] Hz "
                    "(limits.max_frequency_hz)"
                )
            peak = abs(self.offset_m) + self.amplitude_m
        elif self.kind == "wave":
            w = self.waveform
            if w is None or w.ndim != 1 or w.size < 2 or not np.all(np.isfinite(w)):
                raise InputError("a wave signal needs one period of finite samples")
            if self.amplitude_m <= 0 or not self.frequency_hz > 0:
                raise InputError("wave amplitude and frequency (1/period) must be > 0")
            peak = abs(self.offset_m) + self.amplitude_m * float(np.max(np.abs(w)))
        else:
            peak = max(abs(self.offset_m), abs(self.offset_m + self.amplitude_m))
        if peak > half + 1e-12:
            raise InputError(
                f"reference reaches {peak * 1e3:.2f} mm from centre, beyond the usable "
                f"stroke ±{half * 1e3:.2f} mm (stroke/2 minus the soft-limit and reference "
                "margins)"
            )
        if self.start_s < 0:
            raise InputError("step start time must be >= 0 s")


KIND_CODE = {"hold": L.GEN_HOLD, "step": L.GEN_STEP, "sine": L.GEN_SINE, "wave": L.GEN_WAVE}


def set_signal(cp: np.ndarray, sig: Signal) -> None:
    """Write generator settings into ``cp``."""
    cp[L.C_GEN_KIND] = KIND_CODE[sig.kind]
    cp[L.C_GEN_AMP] = sig.amplitude_m
    cp[L.C_GEN_FREQ] = sig.frequency_hz
    cp[L.C_GEN_OFFSET] = sig.offset_m
    cp[L.C_GEN_T0] = sig.start_s


def set_gains(cp: np.ndarray, kp: float, ti: float, td: float) -> None:
    """Write target PID gains into ``cp`` (the tick moves to them bumplessly)."""
    cp[L.C_KP] = kp
    cp[L.C_TI] = ti
    cp[L.C_TD] = td


def acceleration_filter(cutoff_hz: float, rate_hz: float) -> np.ndarray:
    """4th-order Butterworth as two biquads ``[b0 b1 b2 a1 a2] x 2`` (zeros: no filter)."""
    if cutoff_hz <= 0:
        return np.zeros(10)
    from scipy import signal

    sos = signal.butter(4, cutoff_hz, btype="low", fs=rate_hz, output="sos")
    out = []
    for r in sos:  # each section at unity DC gain: it starts at rest on the reading
        g = (r[0] + r[1] + r[2]) / (1.0 + r[4] + r[5])
        out += [r[0] / g, r[1] / g, r[2] / g, r[4], r[5]]
    return np.array(out)


def controller_params(cfg: RigConfig, sig: Signal | None = None,
                      runtime: bool = False) -> np.ndarray:
    """Flat parameter array ``cp`` for the compiled tick.

    ``runtime=False`` (pure simulation, as the thesis's §2.3 runs): CONTROL with valve
    and manifold on, the signal running from t = 0 with no fade, immediate gains, safety
    checks off.  ``runtime=True``: power-on state of Appendix A-VI — CONFIGURE, valve off,
    manifold off, compensator off, signal stopped, safety on.
    """
    sig = sig or Signal()
    c, t, amp, d = cfg.controller, cfg.transducer, cfg.amplifier, cfg.daq
    lim, sf, g, cm = cfg.limits, cfg.safety, cfg.generator, cfg.compensator
    rate = c.rate_hz
    cp = np.zeros(L.N_CTRL_PARAMS)
    cp[L.C_DT] = 1.0 / rate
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
    set_gains(cp, c.kp, c.ti_s, c.td_s)
    cp[L.C_N] = c.derivative_filter_n
    cp[L.C_D_ON_MEAS] = 1.0 if c.derivative_on == "measurement" else 0.0
    cp[L.C_FB0 : L.C_FA2 + 1] = lowpass_coefficients(t.filter_cutoff_hz, rate, t.filter_order)
    set_signal(cp, sig)
    cp[L.C_OFFSET_RATE] = g.offset_rate_m_s
    cp[L.C_REF_MIN] = -cfg.usable_half_stroke_m
    cp[L.C_REF_MAX] = cfg.usable_half_stroke_m
    cp[L.C_COMP_MIN] = cm.ratio_min
    cp[L.C_COMP_MAX] = cm.ratio_max
    cp[L.C_COMP_CYCLES] = cm.cycles_per_update
    cp[L.C_COMP_SETTLE] = cm.settle_cycles
    cp[L.C_COMP_STEADY_TOL] = cm.steady_tolerance
    cp[L.C_COMP_CONV_TOL] = cm.converge_tolerance
    cp[L.C_SOFT_MIN] = cfg.soft_min_m
    cp[L.C_SOFT_MAX] = cfg.soft_max_m
    cp[L.C_FE_ABS] = sf.following_error_abs_m
    cp[L.C_FE_REL] = sf.following_error_rel
    cp[L.C_FE_TICKS] = max(1, round(sf.following_error_time_s * rate))
    cp[L.C_ACC_MAX] = sf.acceleration_trip_factor * lim.max_acceleration_m_s2
    cp[L.C_ACC_LAG] = max(1, round(sf.acceleration_lag_s * rate))
    cp[L.C_ACC_TICKS] = max(1, round(sf.acceleration_time_s * rate))
    cp[L.C_AF:L.C_AF + 10] = acceleration_filter(sf.acceleration_filter_hz, rate)
    cp[L.C_SAT_TICKS] = max(1, round(sf.valve_saturation_time_s * rate))
    cp[L.C_PS_MIN] = cfg.hydraulics.supply_pressure_min_pa
    cp[L.C_PS_MAX] = cfg.hydraulics.supply_pressure_max_pa
    cp[L.C_PS_TICKS] = max(1, round(sf.pressure_debounce_s * rate))
    cp[L.C_OVERRUN_S] = sf.overrun_limit_s
    cp[L.C_HB_TICKS] = max(1, round(sf.heartbeat_timeout_s * rate))
    cp[L.C_STUCK_TICKS] = max(2, round(sf.lvdt_stuck_time_s * rate))
    cp[L.C_STUCK_I] = sf.lvdt_stuck_current_a
    cp[L.C_RAIL_MARGIN] = sf.lvdt_rail_margin_v
    cp[L.C_ISAT] = cfg.servovalve.saturation_current_a
    if runtime:
        cp[L.C_FADE_CYCLES] = g.fade_cycles
        cp[L.C_GAIN_TAU] = g.gain_transition_s
        cp[L.C_SAFETY_ON] = 1.0
    else:
        cp[L.C_MODE] = 1.0
        cp[L.C_VALVE_ON] = 1.0
        cp[L.C_MANIFOLD_ON] = 1.0
        cp[L.C_GEN_RUN] = 1.0
    return cp


def controller_state() -> np.ndarray:
    """A fresh controller state (power-on)."""
    return np.zeros(L.N_CTRL_STATES)
