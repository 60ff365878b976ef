"""Modal analysis, automatic (Appendix A-VI): one sine dwell per row of the plan.

Per mode: fade in over whole cycles, settle, compensate the amplitude until converged
(or a timeout, reported), dwell and record a whole number of cycles, fade out, next.
The per-mode result is computed from the dwell's raw LVDT feedback by the harmonic
analysis of ``hydromodal.analysis.harmonics`` (eq. 2.21-2.22).

On a noisy LVDT (noise measured at rest before the plan) the averaging follows the
operator's tolerance ``sequencer.tolerance_pct`` at ``tolerance_sigmas`` (default 0.05 %
at 3 sigma): the reported error is the compensator's residual plus the dwell's
measurement noise, each given half the variance.  The compensation runs coarse (1/16 of
the samples) until converged, then makes one fine update; the dwell averages as long as
the fine estimate.  Every mode reports its achieved sigma and the least rig time the noise
allows for the tolerance (:meth:`Sequencer.averaging`; model-notes, "Averaging for an
operator tolerance").
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace

import numpy as np

from hydromodal.analysis.harmonics import harmonics
from hydromodal.config.rig import SequencerConfig
from hydromodal.control.params import Signal
from hydromodal.jsonsafe import json_safe
from hydromodal.runtime.controller import Controller, ControllerState
from hydromodal.runtime.plan import Dwell, Plan


@dataclass
class DwellResult:
    """Outcome of one dwell of a plan (SI inside; :meth:`to_json` in thesis units, where it
    is still a "mode": the JSON key and the HDF5 /modes table keep the name)."""

    index: int
    frequency_hz: float
    amplitude_m: float  #: target
    status: str  #: ok | timeout | aborted | tripped | not-run | invalid (see ``note``)
    achieved_amplitude_m: float = math.nan
    main_harmonic_error_pct: float = math.nan
    static_error_pct: float = math.nan
    thd_pct: float = math.nan
    compensation_ratio: float = math.nan
    compensator_updates: int = 0
    duration_s: float = math.nan
    start_s: float = math.nan
    dwell_start_s: float = math.nan
    dwell_end_s: float = math.nan
    end_s: float = math.nan
    dwell_cycles: int = 0
    #: on the simulated rig: the same error on the true piston position
    true_main_harmonic_error_pct: float = math.nan
    #: standard deviation of the reported main-harmonic error from the LVDT noise [%]
    #: (compensator residual and dwell measurement; 0 without noise)
    sigma_pct: float = 0.0
    #: the least rig time the measured noise allows for the tolerance [s]
    minimum_s: float = math.nan
    #: why a mode that ran to its end is not "ok" (e.g. gains changed during it)
    note: str = ""

    def to_json(self) -> dict:
        """Thesis units, NaN as null."""
        d = asdict(self)
        out = {
            "mode": d["index"],
            "frequency_hz": d["frequency_hz"],
            "amplitude_mm": d["amplitude_m"] * 1e3,
            "achieved_amplitude_mm": d["achieved_amplitude_m"] * 1e3,
            "main_harmonic_error_pct": d["main_harmonic_error_pct"],
            "static_error_pct": d["static_error_pct"],
            "thd_pct": d["thd_pct"],
            "compensation_ratio": d["compensation_ratio"],
            "compensator_updates": d["compensator_updates"],
            "duration_s": d["duration_s"],
            "dwell_cycles": d["dwell_cycles"],
            "status": d["status"],
            "true_main_harmonic_error_pct": d["true_main_harmonic_error_pct"],
            "sigma_pct": d["sigma_pct"],
            "minimum_s": d["minimum_s"],
            "note": d["note"],
        }
        return json_safe(out)

    def recorder_row(self) -> dict:
        """Row of the recording's ``/modes`` table."""
        return {"index": self.index, "frequency_hz": self.frequency_hz,
                "amplitude_m": self.amplitude_m, "start_s": self.start_s,
                "dwell_start_s": self.dwell_start_s, "dwell_end_s": self.dwell_end_s,
                "end_s": self.end_s, "achieved_amplitude_m": self.achieved_amplitude_m,
                "main_harmonic_error_pct": self.main_harmonic_error_pct,
                "static_error_pct": self.static_error_pct, "thd_pct": self.thd_pct,
                "compensation_ratio": self.compensation_ratio, "status": self.status}


@dataclass(frozen=True)
class Averaging:
    """The compensator's and the dwell's averaging for one mode (:meth:`Sequencer.averaging`).

    The coarse estimates (``cycles_per_update`` cycles, accepted within
    ``steady_tolerance``, converged within ``converge_tolerance``) run until converged;
    then, if ``fine_cycles`` is not 0, one fine estimate and update; the dwell averages
    ``dwell_cycles``.  ``standard_error`` is the dwell's relative standard error,
    ``sigma`` the reported error's (both fractions, not %), ``minimum_s`` the shortest
    compensate-then-measure dwell (with fades and settling).
    """

    cycles_per_update: int
    steady_tolerance: float
    converge_tolerance: float
    dwell_cycles: int
    compensate_timeout_s: float
    fine_cycles: int
    fine_converge_tolerance: float
    fine_steady_tolerance: float
    standard_error: float
    sigma: float
    minimum_s: float

    def to_json(self) -> dict:
        """The fields by name (JSON-safe)."""
        return json_safe(asdict(self))


#: the old name of :class:`DwellResult`
ModeResult = DwellResult


class Sequencer:
    """Runs a plan on a :class:`Controller` (which must be in CONTROL with motion on).

    Parameters
    ----------
    ctl
        The controller.
    compensate
        Use the amplitude compensator (the thesis's modal analysis does).
    progress
        Called with ``(mode_index, n_modes, phase, info)`` at each phase change.
    on_mode
        Called with each finished :class:`DwellResult`.
    schedule
        Optional ``frequency_hz -> (kp, ti_s, td_s)`` applied bumplessly per mode.
    on_dwell
        Called with ``(mode, samples)`` of each dwell (all rows the rig records).
    settings
        Settle, dwell and timeout settings (the controller's configuration's by default).
    """

    def __init__(self, ctl: Controller, compensate: bool = True,
                 progress: Callable[[int, int, str, dict], None] | None = None,
                 on_mode: Callable[[DwellResult], None] | None = None,
                 schedule: Callable[[float], tuple[float, float, float]] | None = None,
                 on_dwell: Callable[[Dwell, np.ndarray], None] | None = None,
                 settings: SequencerConfig | None = None) -> None:
        self.ctl = ctl
        self.settings = settings or ctl.cfg.sequencer
        self.compensate = compensate
        self.progress = progress or (lambda *a: None)
        self.on_mode = on_mode
        self.schedule = schedule
        self.on_dwell = on_dwell
        self.current: int = 0
        self.n_modes: int = 0
        self.results: list[DwellResult] = []
        self.abort_requested = False
        #: LVDT noise measured at rest before the plan [m rms] (0: none seen)
        self.noise_m = 0.0

    def abort(self) -> None:
        """Finish the current mode early and run no further mode."""
        self.abort_requested = True

    def run(self, plan: Plan) -> list[DwellResult]:
        """Run every mode; stop at the first trip (remaining modes: ``not-run``)."""
        ctl = self.ctl
        self.n_modes = len(plan.dwells)
        ctl.analysis = "modal"
        ctl.set_compensator(self.compensate)
        self.noise_m = self._measure_noise()
        try:
            return self._run_plan(plan)
        finally:
            cm = ctl.cfg.compensator
            ctl.set_compensator_averaging(cm.cycles_per_update, cm.steady_tolerance,
                                          cm.converge_tolerance)

    def _measure_noise(self, seconds: float = 0.5) -> float:
        """LVDT noise [m rms]: the raw feedback's scatter about its trend while the loop
        holds at rest (nothing measured unless the loop is closed and still)."""
        ctl = self.ctl
        closed = ctl.state == ControllerState.CONTROL and ctl.valve_on
        if not closed or ctl.moving or ctl.tripped:
            return 0.0
        ctl.start_capture()
        ctl.advance(seconds)
        raw = ctl.stop_capture()["feedback_raw"]
        raw = raw[np.isfinite(raw)]
        if ctl.tripped or raw.size < 100:
            return 0.0
        t = np.arange(raw.size)
        resid = raw - np.polyval(np.polyfit(t, raw, 1), t)
        sigma = float(np.std(resid))
        if sigma < 1e-9:  # a noise-free twin: round-off, not noise
            return 0.0
        if sigma > 0:
            sq = self.settings
            ctl.note("modal", f"LVDT noise {sigma * 1e6:.1f} um rms at rest: compensator "
                     "and dwell averaging chosen per mode for a tolerance of "
                     f"{sq.tolerance_pct:g} % at {sq.tolerance_sigmas:g} sigma")
        return sigma

    def target_sigma(self) -> float:
        """Relative standard deviation the reported error may have (tolerance / k)."""
        sq = self.settings
        return sq.tolerance_pct / 100.0 / sq.tolerance_sigmas

    def averaging(self, f: float, a: float) -> Averaging:
        """Compensator and dwell averaging for a mode of ``a`` [m] at ``f`` [Hz] under the
        measured noise, and what it achieves.

        An amplitude fitted to ``N`` samples of white noise ``sigma`` has the relative
        standard error ``rel sqrt(2 / N)``, ``rel = sigma / a``.  The reported error is the
        compensator's residual (the error of its last estimate) plus the dwell's
        measurement error; each gets half the variance the tolerance allows,
        ``s = tol / (k sqrt 2)``, so ``N_fine = 2 (rel / s)^2`` (at most
        ``sequencer.max_averaging_s``).  The compensation runs coarse estimates
        (``N_fine / 16``) until converged, then one fine estimate and update; the dwell
        averages ``N_fine``.  Any compensate-then-measure dwell needs at least the two
        estimates of ``N_fine`` (an optimal split of the variance between them): that,
        plus the fades and the settling, is ``minimum_s``.  Without noise the
        configuration's values stand (``fine_cycles`` 0).
        """
        ctl, sq = self.ctl, self.settings
        cm = ctl.cfg.compensator
        fs = ctl.cfg.controller.rate_hz
        per = fs / f
        base_dwell = max(sq.dwell_cycles, math.ceil(sq.dwell_min_s * f))
        settle_s = max(sq.settle_cycles / f, sq.settle_min_s)
        fades_s = 2.0 * float(ctl.cp.gen.fade_cycles) / f
        out = Averaging(cycles_per_update=cm.cycles_per_update,
                        steady_tolerance=cm.steady_tolerance,
                        converge_tolerance=cm.converge_tolerance,
                        dwell_cycles=base_dwell,
                        compensate_timeout_s=sq.compensate_timeout_s,
                        fine_cycles=0, fine_converge_tolerance=cm.converge_tolerance,
                        fine_steady_tolerance=cm.steady_tolerance,
                        standard_error=0.0, sigma=0.0,
                        minimum_s=fades_s + settle_s + base_dwell / f)
        rel = self.noise_m / a
        if rel <= 0:
            return out
        s = self.target_sigma() / math.sqrt(2.0)
        n_fine = min(2.0 * (rel / s) ** 2, sq.max_averaging_s * fs)
        fine = max(1, math.ceil(n_fine / per))
        if fine <= cm.cycles_per_update:  # the configured averaging is already enough
            fine = cm.cycles_per_update
        coarse = max(cm.cycles_per_update, math.ceil(fine / 16))

        def spread(k):  # max - min of k Gaussian cycle estimates: ~2 sqrt(2 ln k) sigma
            per_cycle = rel * math.sqrt(2.0 / per)
            # (at most 1: a signal this far under its noise -- a small EMA dwell on a
            # noisy LVDT -- is compensated as well as it can be, its sigma says how well)
            return min(1.0, max(cm.steady_tolerance,
                                (2.0 * math.sqrt(2.0 * math.log(max(k, 2))) + 2.0)
                                * per_cycle))

        err_coarse = rel * math.sqrt(2.0 / (coarse * per))
        err_fine = rel * math.sqrt(2.0 / (fine * per))
        dwell = max(base_dwell, fine)
        err_dwell = rel * math.sqrt(2.0 / (dwell * per))
        return replace(
            out,
            cycles_per_update=coarse,
            steady_tolerance=spread(coarse),
            converge_tolerance=min(0.1, max(cm.converge_tolerance, 2.5 * err_coarse)),
            fine_cycles=fine if fine > coarse else 0,
            fine_steady_tolerance=spread(fine),
            # during the dwell: only an error well beyond the fine estimate's is corrected
            fine_converge_tolerance=min(0.1, max(cm.converge_tolerance, 3.0 * err_fine)),
            dwell_cycles=dwell,
            compensate_timeout_s=max(sq.compensate_timeout_s,
                                     6.0 * (coarse + cm.settle_cycles) / f
                                     + 3.0 * (fine + cm.settle_cycles) / f),
            standard_error=err_dwell,
            sigma=math.hypot(err_fine if fine > coarse else err_coarse, err_dwell),
            # two estimates of the variance-optimal length 2 (rel / s)^2 (uncapped)
            minimum_s=fades_s + settle_s + max(base_dwell / f, 2.0 * 2.0 * (rel / s) ** 2 / fs),
        )

    def _run_plan(self, plan: Plan) -> list[DwellResult]:
        ctl = self.ctl
        for mode in plan.dwells:
            self.current = mode.index
            if ctl.tripped or self.abort_requested:
                self._finish(DwellResult(mode.index, mode.frequency_hz, mode.amplitude_m,
                                        "not-run"))
                continue
            try:
                r = self._run_mode(mode)
            except KeyboardInterrupt:
                # Ctrl-C inside a mode: it is on file as interrupted, never as "ok"
                self.abort_requested = True
                self._finish(DwellResult(mode.index, mode.frequency_hz, mode.amplitude_m,
                                        "tripped" if ctl.tripped else "aborted"))
                for rest in plan.dwells[mode.index:]:
                    self._finish(DwellResult(rest.index, rest.frequency_hz, rest.amplitude_m,
                                            "not-run"))
                ctl.analysis = "free"
                raise
            self._finish(r)
        ctl.analysis = "free"
        return self.results

    def _finish(self, r: DwellResult) -> None:
        self.results.append(r)
        if self.on_mode is not None:
            self.on_mode(r)
        self.progress(r.index, self.n_modes, "done", r.to_json())

    def _run_mode(self, mode: Dwell) -> DwellResult:
        ctl, sq = self.ctl, self.settings
        f, a = mode.frequency_hz, mode.amplitude_m
        res = DwellResult(mode.index, f, a, "ok", start_s=ctl.time_s)
        info = {"frequency_hz": f, "amplitude_mm": a * 1e3}
        if self.schedule is not None:
            kp, ti, td = self.schedule(f)
            ctl.set_gains(kp, ti, td)
        gains0 = ctl.gains  # what the mode is run with; a change during it voids it
        avg = self.averaging(f, a)
        res.sigma_pct = avg.sigma * 100.0
        res.minimum_s = avg.minimum_s
        ctl.set_compensator_averaging(avg.cycles_per_update, avg.steady_tolerance,
                                      avg.converge_tolerance)
        ctl.set_signal(Signal("sine", a, f))
        ctl.reset_compensator()
        self.progress(mode.index, self.n_modes, "fade-in", info)
        ctl.start_signal()
        ctl.run_until(lambda c: c.signal_at_full_amplitude or self._stopped(),
                      timeout_s=ctl.fade_s + 1.0)
        if not self._stopped():
            self.progress(mode.index, self.n_modes, "settle", info)
            ctl.run_until(lambda c: self._stopped(),
                          timeout_s=max(sq.settle_cycles / f, sq.settle_min_s))
        if self.compensate and not self._stopped():
            self.progress(mode.index, self.n_modes, "compensate", info)
            ok = ctl.run_until(
                lambda c: c.compensator.converged or self._stopped(),
                timeout_s=avg.compensate_timeout_s)
            if ok and avg.fine_cycles and not self._stopped():
                # one fine estimate and update (a converged tolerance it cannot meet):
                # the residual is then that estimate's error, half the variance allowed
                self.progress(mode.index, self.n_modes, "compensate-fine", info)
                u0 = ctl.compensator.updates
                ctl.set_compensator_averaging(avg.fine_cycles, avg.fine_steady_tolerance,
                                              1e-12)
                ok = ctl.run_until(
                    lambda c: c.compensator.updates > u0 or self._stopped(),
                    timeout_s=3.0 * (avg.fine_cycles + ctl.cfg.compensator.settle_cycles)
                    / f + 1.0)
                ctl.set_compensator_averaging(avg.fine_cycles, avg.fine_steady_tolerance,
                                              avg.fine_converge_tolerance)
                if ok and not self._stopped():  # its settling, before the dwell
                    ctl.run_until(lambda c: self._stopped(),
                                  timeout_s=ctl.cfg.compensator.settle_cycles / f)
            if not ok and not self._stopped():
                res.status = "timeout"
                comp = ctl.compensator
                ctl.note("compensator", f"mode {mode.index}: compensator did not converge "
                         f"in {avg.compensate_timeout_s:g} s (R_c {comp.ratio:.4f}, "
                         f"error {comp.error * 100:.4f} %)")
        if not self._stopped():
            cycles = avg.dwell_cycles
            self.progress(mode.index, self.n_modes, "dwell", {**info, "cycles": cycles})
            res.dwell_start_s = ctl.time_s
            ctl.start_capture()
            ctl.run_until(lambda c: self._stopped(),
                          timeout_s=cycles / f + 2 * ctl.block_ticks * ctl.dt)
            data = ctl.stop_capture()
            res.dwell_end_s = ctl.time_s
            if not self._stopped():
                self._analyse(res, data, mode, cycles)
                if self.on_dwell is not None:
                    self.on_dwell(mode, data)
        res.compensation_ratio = ctl.compensator.ratio
        res.compensator_updates = ctl.compensator.updates
        if ctl.gains != gains0 and res.status in ("ok", "timeout"):
            old = ", ".join(f"{v:g}" for v in gains0)
            new = ", ".join(f"{v:g}" for v in ctl.gains)
            res.status = "invalid"
            res.note = (f"gains changed during the mode (Kp, Ti, Td {old} -> {new}): its "
                        "compensation and dwell do not describe either set")
            ctl.note("modal", f"mode {mode.index} invalid: {res.note}")
        if ctl.tripped:
            res.status = "tripped"
            ctl.advance(sq.post_trip_record_s)
        else:
            if self.abort_requested:
                # interrupted (Abort, a lost client, Configure): never reported "ok"
                res.status = "aborted"
                ctl.note("modal", f"mode {mode.index} aborted")
            self.progress(mode.index, self.n_modes, "fade-out", info)
            ctl.stop_signal()
            ctl.run_until(lambda c: not c.running, timeout_s=ctl.fade_s + 2.0)
            if ctl.tripped:
                res.status = "tripped"
        res.end_s = ctl.time_s
        res.duration_s = res.end_s - res.start_s
        return res

    def _stopped(self) -> bool:
        return self.abort_requested or self.ctl.tripped is not None

    def _analyse(self, res: DwellResult, data: np.ndarray, mode: Dwell, cycles: int) -> None:
        fs = self.ctl.cfg.controller.rate_hz
        n = math.ceil(cycles * fs / mode.frequency_hz)
        raw = data["feedback_raw"][-n:] if data.shape[1] >= n else data["feedback_raw"]
        h = harmonics(raw, fs, mode.frequency_hz)
        a = mode.amplitude_m
        res.achieved_amplitude_m = h.fundamental
        res.main_harmonic_error_pct = (a - h.fundamental) / a * 100.0
        res.static_error_pct = (0.0 - h.static) / a * 100.0
        res.thd_pct = h.thd_pct
        res.dwell_cycles = h.periods
        x = data["position"][-n:]
        if np.all(np.isfinite(x)):
            ht = harmonics(x, fs, mode.frequency_hz)
            res.true_main_harmonic_error_pct = (a - ht.fundamental) / a * 100.0
