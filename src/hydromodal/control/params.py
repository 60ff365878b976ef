"""Build the controller's parameter and state records from a configuration."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from hydromodal.config import RigConfig
from hydromodal.control.acquisition import butterworth_sections, lowpass_coefficients
from hydromodal.control.generator import GEN_HOLD, GEN_SINE, GEN_STEP, GEN_WAVE
from hydromodal.control.records import CONTROLLER_PARAMS, CONTROLLER_STATE, Record, new_record
from hydromodal.control.safety import ACC_SECTIONS
from hydromodal.control.tick import CONTROL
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
    #: start phase [rad] of a sine (or a wave): ``r = A sin(2 pi f (t - t0) + phase)``
    #: from the tick it starts in; what a lockstep group's exciters differ by (issue 22)
    phase_rad: float = 0.0

    def validate(self, cfg: RigConfig) -> None:
        """Refuse settings that would drive the reference past the stroke."""
        if self.kind not in KIND_CODE:
            raise InputError(f"signal kind must be hold, step, sine or wave, not {self.kind!r}")
        for name in ("amplitude_m", "frequency_hz", "offset_m", "start_s", "phase_rad"):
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


KIND_CODE = {"hold": GEN_HOLD, "step": GEN_STEP, "sine": GEN_SINE, "wave": GEN_WAVE}
KIND_NAME = {v: k for k, v in KIND_CODE.items()}


def set_signal(cp: Record, sig: Signal) -> None:
    """Write generator settings into ``cp.gen``."""
    g = cp.gen
    g.kind = KIND_CODE[sig.kind]
    g.amp = sig.amplitude_m
    g.freq = sig.frequency_hz
    g.offset = sig.offset_m
    g.t0 = sig.start_s
    g.phase0 = sig.phase_rad % (2 * math.pi)


def set_transducer(acq: Record, cfg: RigConfig) -> None:
    """The LVDT's line (eq. 2.10) and conditioner range into an ``ACQ_PARAMS`` record
    (the controller's acquisition and the twin's truth alike)."""
    acq.kw = cfg.kw_v_m
    acq.xmin = cfg.stroke_min_m
    acq.xmax = cfg.stroke_max_m
    acq.lv_min = cfg.transducer.output_min_v
    acq.lv_max = cfg.transducer.output_max_v


def set_amplifier(amp: Record, cfg: RigConfig) -> None:
    """The servo-amplifier's gain and ranges into an ``AMP_PARAMS`` record (the
    controller's model and the twin's truth alike)."""
    amp.ksa = cfg.ksa_a_v
    amp.in_min = cfg.amplifier.input_min_v
    amp.out_min = cfg.amplifier.output_min_a
    amp.out_max = cfg.amplifier.output_max_a


def set_gains(cp: Record, kp: float, ti: float, td: float) -> None:
    """Write target PID gains into ``cp.pid`` (the tick moves to them bumplessly)."""
    cp.pid.kp = kp
    cp.pid.ti = ti
    cp.pid.td = td


def acceleration_filter(cutoff_hz: float, rate_hz: float) -> np.ndarray:
    """4th-order Butterworth as two biquads ``[b0 b1 b2 a1 a2]`` (zeros: no filter)."""
    if cutoff_hz <= 0:
        return np.zeros((ACC_SECTIONS, 5))
    return butterworth_sections(2 * ACC_SECTIONS, cutoff_hz, rate_hz)


def controller_params(cfg: RigConfig, sig: Signal | None = None,
                      runtime: bool = False) -> Record:
    """Parameter record ``cp`` for the compiled tick (:data:`~.records.CONTROLLER_PARAMS`).

    ``runtime=False`` (pure simulation, as the thesis's §2.3 runs): CONTROL with valve
    and manifold on, the signal running from t = 0 with no fade, immediate gains, safety
    checks off.  ``runtime=True``: power-on state of Appendix A-VI — CONFIGURE, valve off,
    manifold off, compensator off, signal stopped, safety on.
    """
    sig = sig or Signal()
    c, t, amp, d = cfg.controller, cfg.transducer, cfg.amplifier, cfg.daq
    lim, sf, g, cm = cfg.limits, cfg.safety, cfg.generator, cfg.compensator
    rate = c.rate_hz
    cp = new_record(CONTROLLER_PARAMS)
    cp.dt = 1.0 / rate
    set_transducer(cp.acq, cfg)
    cp.acq.lowpass[:] = lowpass_coefficients(t.filter_cutoff_hz, rate, t.filter_order)
    set_amplifier(cp.amp, cfg)
    p = cp.pid
    set_gains(cp, c.kp, c.ti_s, c.td_s)
    p.n = c.derivative_filter_n
    p.d_on_meas = c.derivative_on == "measurement"
    p.u_min = max(d.ao_min_v, amp.input_min_v)  # analog output ∩ amplifier input
    p.u_max = min(d.ao_max_v, amp.input_max_v)
    set_signal(cp, sig)
    cp.gen.offset_rate = g.offset_rate_m_s
    cp.gen.ref_min = -cfg.usable_half_stroke_m
    cp.gen.ref_max = cfg.usable_half_stroke_m
    k = cp.comp
    k.rc_min = cm.ratio_min
    k.rc_max = cm.ratio_max
    k.cycles = cm.cycles_per_update
    k.settle = cm.settle_cycles
    k.steady_tol = cm.steady_tolerance
    k.conv_tol = cm.converge_tolerance
    s = cp.safety
    s.soft_min = cfg.soft_min_m
    s.soft_max = cfg.soft_max_m
    s.fe_abs = sf.following_error_abs_m
    s.fe_rel = sf.following_error_rel
    s.fe_ticks = max(1, round(sf.following_error_time_s * rate))
    s.acc_max = sf.acceleration_trip_factor * lim.max_acceleration_m_s2
    s.acc_lag = max(1, round(sf.acceleration_lag_s * rate))
    s.acc_ticks = max(1, round(sf.acceleration_time_s * rate))
    s.af[:] = acceleration_filter(sf.acceleration_filter_hz, rate)
    s.sat_ticks = max(1, round(sf.valve_saturation_time_s * rate))
    s.ps_min = cfg.hydraulics.supply_pressure_min_pa
    s.ps_max = cfg.hydraulics.supply_pressure_max_pa
    s.ps_ticks = max(1, round(sf.pressure_debounce_s * rate))
    s.overrun_s = sf.overrun_limit_s
    s.hb_ticks = max(1, round(sf.heartbeat_timeout_s * rate))
    s.stuck_ticks = max(2, round(sf.lvdt_stuck_time_s * rate))
    s.stuck_i = sf.lvdt_stuck_current_a
    s.rail_margin = sf.lvdt_rail_margin_v
    s.isat = cfg.servovalve.saturation_current_a
    if runtime:
        cp.gen.fade_cycles = g.fade_cycles
        p.gain_tau = g.gain_transition_s
        s.on = True
    else:
        cp.mode = CONTROL
        cp.valve_on = True
        cp.manifold_on = True
        cp.gen.run = True
    return cp


def controller_state() -> Record:
    """A fresh controller state record (power-on; :data:`~.records.CONTROLLER_STATE`)."""
    return new_record(CONTROLLER_STATE)
