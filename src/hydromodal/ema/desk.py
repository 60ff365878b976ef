"""The EMA at the operator's desk: one automatic test run in the background, watched live.

What the panel's EMA page (``ui/ema_routes.py``) talks to; the page never imports the
EMA, it is handed an :class:`EmaDesk` (``hydromodal serve`` builds it), so the dependency
rule holds (docs/architecture.md).  The desk

* reads and validates a structure file (bundled or uploaded) and its geometry;
* pre-flights a test: the settings a rig-time budget allows, the least and the most rig
  time the test may take, the range against the survey's grid and the rig's limits, the
  multisine's peaks against the envelope (docs/model-notes.md §39);
* runs :func:`~hydromodal.ema.run.run_ema` in a background thread on a fresh twin of the
  structure, with its hooks: the stage, the rig time used, the FRFs filling in and their
  coherence (:class:`LiveFrf`), Abort (the signal fades out, then the test ends) and the
  E-stop (the test's own E-stop word, latched by its next tick);
* writes each run into its own folder under the runs folder (``ema.h5``, ``dwells.h5``,
  ``report.md`` and its figures, ``ema.uff``), as ``hydromodal ema run`` does;
* opens past runs (their ``ema.h5``) and identifies them again with other settings,
  without the rig.

Everything handed out is JSON-able and SI (frequencies in Hz).
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from scipy import signal as sps

from hydromodal.config import RigConfig
from hydromodal.errors import ConfigError, InputError
from hydromodal.jsonsafe import json_safe
from hydromodal.plant.structure import Structure, default_structure_path, load_structure

#: FRF points handed to the page per sensor at most (the rest decimated for the chart)
MAX_CHART_POINTS = 1200
#: the live view's sample rate [Hz]: what the multisine's lines need (they end at 100 Hz)
LIVE_RATE_HZ = 200.0
#: upload size of a structure file [bytes] (a 500-sensor file is ~100 kB)
MAX_STRUCTURE_BYTES = 1_000_000


class EmaStopped(Exception):
    """The test was ended from the desk (Abort or E-stop): raised between two blocks."""


def _json(obj):
    return json_safe(obj, inf_as_text=True)


def bundled_structures() -> dict[str, Path]:
    """The structure files shipped in the package (``data/structure-*.toml``)."""
    d = default_structure_path().parent
    return {p.stem.removeprefix("structure-"): p for p in sorted(d.glob("structure-*.toml"))}


def parse_structure(name: str, text: str) -> Structure:
    """A structure file's text validated as :func:`load_structure` does (the upload's
    file name in every message)."""
    if len(text.encode("utf-8", "replace")) > MAX_STRUCTURE_BYTES:
        raise InputError(f"{name}: larger than {MAX_STRUCTURE_BYTES} bytes")
    safe = "".join(c for c in Path(name).name if c.isalnum() or c in "-_.") or "structure"
    try:
        data = text.encode("utf-8")
    except UnicodeEncodeError as exc:  # a lone surrogate (JSON's "\ud800") is no text
        raise InputError(f"{safe}: not UTF-8 text (character {exc.start} is a lone "
                         "surrogate)") from None
    with tempfile.TemporaryDirectory() as tmp:
        p = Path(tmp) / safe
        p.write_bytes(data)
        try:
            return load_structure(p)
        except ConfigError as exc:  # the message names the temporary path: name the upload
            raise ConfigError(str(exc).replace(str(p), safe)) from None


# ---- the plan a budget allows ------------------------------------------------------------
def plan_settings(cfg: RigConfig, structure: Structure, f_lo: float, f_hi: float,
                  budget_s: float, line_spacing_hz: float = 0.02, dwell: bool = True,
                  survey: str = "auto", rest_s: float = 20.0):
    """``(settings, plan)``: the :class:`EmaSettings` that keep the whole test within
    ``budget_s`` of rig time, and what it will cost (docs/model-notes.md §39).

    The test's rig time is at most ``rest + S + R + d (rest + N + R)``: ``N`` the survey at
    its least (:data:`~hydromodal.ema.run.NOMINAL_PERIODS` periods of ``2 / spacing``),
    ``S`` the multisine's cap (``max_survey_s``, the averaging an ambient load asks for),
    ``R = N / 2`` the refinement's (``auto``), ``d`` the dwell budget's share.  The budget
    sets ``S``; a budget below the least the test needs (``S = N``) is refused.
    """
    from hydromodal.analysis.modal.identify import MAX_BAND_MODES
    from hydromodal.ema.multisine import design_multisine
    from hydromodal.ema.run import NOMINAL_PERIODS, EmaSettings, check_range

    if not 0 < f_lo < f_hi:
        raise InputError(f"range {f_lo:g}-{f_hi:g} Hz: need 0 < START < STOP")
    if f_hi > cfg.limits.max_frequency_hz:
        raise InputError(f"range: {f_hi:g} Hz above limits.max_frequency_hz "
                         f"{cfg.limits.max_frequency_hz:g}")
    st = EmaSettings(survey=survey, line_spacing_hz=line_spacing_hz, dwell=dwell,
                     rest_s=rest_s)
    st.validate()
    check_range(st, f_lo, f_hi)
    n_modes = sum(f_lo <= m.frequency_hz <= f_hi for m in structure.modes)
    if n_modes > MAX_BAND_MODES:
        raise InputError(f"{structure.name}: {n_modes} modes in {f_lo:g}-{f_hi:g} Hz, more "
                         f"than the {MAX_BAND_MODES} one identification can report: test "
                         "the range in parts")
    period = 2.0 / line_spacing_hz
    nominal = NOMINAL_PERIODS * period if survey != "stepped" else 0.0
    refine = 0.5 * nominal if survey == "auto" else 0.0
    share = st.dwell_budget if dwell else 0.0
    least = rest_s + nominal + refine + share * (rest_s + nominal + refine)
    cap = budget_s - rest_s - refine - share * (rest_s + nominal + refine)
    if survey == "stepped":
        raise InputError("the EMA page runs the multisine survey (auto or multisine); "
                         "a stepped survey: hydromodal ema run --survey stepped")
    if cap < max(nominal, 60.0):
        raise InputError(f"rig-time budget {budget_s:g} s: this test needs at least "
                         f"{max(least, least - nominal + 60.0):.0f} s ({rest_s:g} s at rest, "
                         f"{NOMINAL_PERIODS} multisine periods of {period:g} s"
                         + (", the refinement" if refine else "")
                         + (", the dwells" if share else "") + "); raise the budget, "
                         "make the line spacing coarser or leave out the dwells")
    st.max_survey_s = min(cap, 36000.0)
    st.validate()
    design = design_multisine(cfg, f_lo, f_hi, line_spacing_hz)
    lim = cfg.limits
    plan = {
        "range_hz": [f_lo, f_hi], "budget_s": budget_s, "least_s": least,
        "most_s": rest_s + st.max_survey_s + refine + share * (rest_s + nominal + refine),
        "period_s": design.period_s, "lines": int(design.lines_hz.size),
        "modes_in_range_of_the_twin": n_modes,
        "peaks": {"displacement_mm": design.peak_m * 1e3,
                  "stroke_mm": cfg.usable_half_stroke_m * 1e3,
                  "velocity_mm_s": design.peak_velocity_m_s * 1e3,
                  "critical_speed_mm_s": cfg.critical_speed_m_s * 1e3,
                  "acceleration_m_s2": design.peak_acceleration_m_s2,
                  "max_acceleration_m_s2": lim.max_acceleration_m_s2},
        "settings": dataclasses.asdict(st),
        "stages": [s for s in (f"at rest {rest_s:g} s" if rest_s else "",
                               f"multisine: at least {nominal:g} s, at most "
                               f"{st.max_survey_s:.0f} s",
                               f"refinement: at most {refine:.0f} s" if refine else "",
                               f"tuned dwells: at most {share:g} x the test before them"
                               if share else "") if s],
    }
    return st, plan


# ---- the live view --------------------------------------------------------------------------
class LiveFrf:
    """The FRFs as they fill in, from the test's own blocks (the page's view; the result
    is :func:`run_ema`'s).

    The force and the accelerations are low-passed (8th-order Butterworth, 0.4 x the live
    rate) and kept at :data:`LIVE_RATE_HZ` for the last multisine period.  The FRF at the
    multisine's lines is the DFT of the latest whole period (any period of a periodic
    steady state gives the same ratio); each completed period after the first (the
    fade-in) is kept, averaged (``mean Y / mean F``) and gives the coherence.  Stepped
    points (the refinement) are the phasors of the last whole cycles at their frequency.
    """

    def __init__(self, cfg: RigConfig, n_sensors: int, design=None) -> None:
        fs = cfg.controller.rate_hz
        self.decim = max(1, round(fs / LIVE_RATE_HZ))
        self.rate = fs / self.decim
        self.sos = sps.butter(8, 0.4 * self.rate, fs=fs, output="sos")
        self.zi = None
        self.phase = 0
        self.ns = n_sensors
        self.design = design
        self.lock = threading.Lock()
        self.m = int(round(design.period_s * self.rate)) if design is not None else 0
        # a period and a margin (the periods are cut from it between blocks)
        self.buf = np.zeros((1 + n_sensors, self.m + int(20 * self.rate)), np.float32)
        self.filled = 0  # samples written in all
        self.started_at: int | None = None  # sample count when the multisine began
        self.periods: list[tuple[np.ndarray, np.ndarray]] = []
        self.skipped = 0
        self.active = False
        self.points: list[dict] = []
        self.bins = np.asarray(design.bins) if design is not None else np.zeros(0, int)

    def start_multisine(self) -> None:
        with self.lock:
            self.started_at = self.filled
            self.active = True

    def end_multisine(self) -> None:
        """The survey is over: what follows (refinement, dwells) is no multisine period."""
        with self.lock:
            self.active = False

    def add(self, block) -> None:
        """A block of the test's rig (force, then one acceleration per sensor)."""
        rows = np.asarray(block.extra[: 1 + self.ns], float)
        if self.zi is None:
            self.zi = sps.sosfilt_zi(self.sos)[:, None, :] * rows[None, :, :1]
        y, self.zi = sps.sosfilt(self.sos, rows, axis=1, zi=self.zi)
        keep = y[:, (-self.phase) % self.decim::self.decim]
        self.phase = (self.phase + rows.shape[1]) % self.decim
        n = keep.shape[1]
        if n == 0:
            return
        with self.lock:
            size = self.buf.shape[1]
            idx = (self.filled + np.arange(n)) % size
            self.buf[:, idx] = keep
            self.filled += n
            while self.active and self.m:
                k = 1 + len(self.periods) + self.skipped  # period 0 is the fade-in
                end = self.started_at + (k + 1) * self.m
                if end > self.filled:
                    break
                if self.filled - end > size - self.m:  # overwritten already: skipped
                    self.skipped += 1
                    continue
                self.periods.append(self._spectra(end))

    def _window(self, end: int, n: int) -> np.ndarray:
        size = self.buf.shape[1]
        return self.buf[:, (end - n + np.arange(n)) % size].astype(float)

    def _spectra(self, end: int) -> tuple[np.ndarray, np.ndarray]:
        x = self._window(end, self.m)
        sp = np.fft.rfft(x, axis=1)[:, self.bins]
        return sp[0], sp[1:]

    def stepped_point(self, f: float, stage: str) -> None:
        """The phasor at ``f`` of the last whole cycles (at least 2 s): one refinement point."""
        with self.lock:
            n_cyc = max(2, math.ceil(2.0 * f))
            n = int(round(n_cyc * self.rate / f))
            if n > min(self.filled, self.buf.shape[1]) or n < 4:
                return
            x = self._window(self.filled, n)
        t = np.arange(n) / self.rate
        c = x @ np.exp(-2j * np.pi * f * t)
        if abs(c[0]) == 0:
            return
        h = c[1:] / c[0]
        self.points.append({"frequency_hz": float(f), "stage": stage,
                            "abs": np.abs(h).tolist()})

    def snapshot(self) -> dict:
        """The FRFs so far: lines, |H| per sensor, coherence (from 2 averaged periods on)."""
        out: dict = {"points": list(self.points), "periods": len(self.periods)}
        if self.design is None or self.started_at is None:
            return out
        with self.lock:
            have = self.filled - self.started_at
            periods = list(self.periods)
            latest = self._spectra(self.filled) if have >= self.m and self.active else None
        lines = self.design.lines_hz
        if periods:
            fa = np.array([p[0] for p in periods])
            ya = np.array([p[1] for p in periods])
            h = ya.mean(axis=0) / fa.mean(axis=0)[None, :]
        elif latest is not None:
            h = latest[1] / latest[0][None, :]
        else:
            out["filling"] = have / max(self.m, 1)
            return out
        out.update(_thin(lines, np.abs(h)))
        out["filling"] = 1.0
        if len(periods) >= 2:
            syf = np.sum(ya * np.conj(fa)[:, None, :], axis=0)
            coh = np.abs(syf) ** 2 / np.maximum(
                np.sum(np.abs(fa) ** 2, axis=0)[None, :] * np.sum(np.abs(ya) ** 2, axis=0),
                1e-300)
            out["coherence"] = _thin(lines, coh)["abs"]
        return out


def _thin(f: np.ndarray, a: np.ndarray) -> dict:
    """At most :data:`MAX_CHART_POINTS` columns of ``a`` (S, F) for a chart."""
    step = max(1, math.ceil(f.size / MAX_CHART_POINTS))
    return {"frequency_hz": np.asarray(f)[::step].tolist(),
            "abs": np.asarray(a)[:, ::step].astype(float).tolist()}


# ---- results as the page shows them -------------------------------------------------------
def _mode_row(i: int, m, dwell: dict | None = None) -> dict:
    d = dwell or {}
    return {"mode": i + 1, "frequency_hz": m.frequency_hz,
            "frequency_std_hz": m.frequency_std_hz, "damping_pct": m.damping_ratio * 100,
            "damping_std_pct": m.damping_std * 100, "confidence": m.confidence,
            "stable_orders": m.stable_orders, "mpc": m.mpc, "mpd_deg": m.mpd_deg,
            "source": m.source, "shape": [float(v) for v in m.shape],
            "dwell_status": d.get("status"), "dwell_reason": d.get("reason") or "",
            "refined_frequency_hz": d.get("refined_frequency_hz")}


def fit_view(fit, modes, candidates, f, h, dwells=None, flags=(), coherence=None) -> dict:
    """What the page draws of an identification: FRFs with the fit, the stabilisation
    diagram, the mode table, the MAC matrix, the candidates and the flags."""
    from hydromodal.analysis.modal import mac

    f = np.asarray(f, float)
    fg = np.linspace(f[0], f[-1], min(MAX_CHART_POINTS, 4 * f.size))
    names = list(fit.sensor_names)
    syn = np.abs(fit.synthesise(fg)) if fit.modes or fit.poles.size else None
    st = fit.to_json()["stabilisation"]
    shapes = [np.asarray(m.shape, float) for m in modes]
    flag_rows = [fl.to_json() for fl in flags]
    rows = [_mode_row(i, m, (dwells or [{}] * len(modes))[i] if dwells else None)
            for i, m in enumerate(modes)]
    for r in rows:
        r["flags"] = [fl["kind"] for fl in flag_rows if fl["subject"] == f"mode {r['mode']}"]
    return _json({
        "sensors": names, "frequency_hz_range": [float(f[0]), float(f[-1])],
        "frf": {**_thin(f, np.abs(h)), "fit_frequency_hz": fg.tolist(),
                "fit_abs": syn.tolist() if syn is not None else None,
                "coherence": _thin(f, coherence)["abs"] if coherence is not None else None},
        "stabilisation": {k: st[k] for k in ("order", "frequency_hz", "stable")},
        "modes": rows,
        "mac": [[float(mac(a, b)) for b in shapes] for a in shapes],
        "candidates": [_mode_row(i, m) for i, m in enumerate(candidates)],
        "unexplained": [u.to_json() for u in fit.unexplained],
        "outside_range": fit.outside_modes,
        "flags": flag_rows,
        "chi2_reduced": fit.chi2_reduced,
    })


# ---- one test in the background ------------------------------------------------------------
class EmaJob:
    """One automatic test on a fresh twin of ``structure``, in a background thread."""

    def __init__(self, cfg: RigConfig, structure: Structure, structure_text: str,
                 f_lo: float, f_hi: float, settings, plan: dict, out: Path,
                 client: str = "") -> None:
        from hydromodal.ema.multisine import design_multisine

        self.cfg, self.structure, self.text = cfg, structure, structure_text
        self.f_lo, self.f_hi, self.settings, self.plan, self.out = (f_lo, f_hi, settings,
                                                                    plan, out)
        self.client = client
        self.state = "starting"  # running, writing, finished, aborted, tripped, failed
        self.stage, self.stage_i, self.stage_n, self.stage_f = "starting", 0, 0, f_lo
        self.message = ""
        self.ctl = None
        self.t_wall0 = time.time()
        self.wall_s = 0.0
        self.rig_time_s = 0.0
        self._abort = False
        self._abort_reason = ""
        self._estop = False
        self._done = False
        #: the test's thread is inside a controller block (between its before-block hook
        #: and its listeners): only then can a tick move the twin (docs/model-notes.md §39)
        self._in_block = False
        #: the tuned dwells run: a trip there ends them, the test keeps what it has
        self._dwelling = False
        self.live = LiveFrf(cfg, len(structure.sensors), design_multisine(
            cfg, f_lo, f_hi, settings.line_spacing_hz))
        self.result_view: dict | None = None
        self.files: dict[str, Path] = {}
        self.events: list[dict] = []
        self.thread = threading.Thread(target=self._run, name="hydromodal-ema", daemon=True)

    # -- operator's hands --
    def abort(self, reason: str = "aborted by the operator") -> None:
        """Fade the signal out and end the test (between two blocks of the test)."""
        self._abort_reason = reason
        self._abort = True

    def press_estop(self) -> None:
        """The test's E-stop word, written at once: its next tick latches the trip."""
        self._estop = True
        ctl = self.ctl
        if ctl is not None:
            ctl.press_estop()

    @property
    def moving(self) -> bool:
        """True while the test may move the exciter."""
        return self.state in ("starting", "running")

    def estop_latched(self) -> bool:
        """The test cannot move the exciter: it is over (or writing its files), its trip
        is latched, or the E-stop word is written and no block is under way (the test's
        thread identifies between multisine periods, or its controller is shut down):
        the next tick, if any, latches it before anything moves."""
        ctl = self.ctl
        if not self.moving or (ctl is not None and ctl.tripped is not None):
            return True
        return self._estop and (ctl is None or not self._in_block)

    # -- the thread --
    def _hooks(self, ctl) -> None:
        self.ctl = ctl
        if self._estop:
            ctl.press_estop()

        def before() -> None:
            self._in_block = True  # a block follows (its ticks may move the twin)
            if self._done:  # the test is over: the desk's shutdown runs on
                return
            self.rig_time_s = ctl.time_s
            if self._estop:
                ctl.press_estop()
            if ctl.tripped is not None and not self._dwelling:
                # (a trip in the dwells ends them: the test keeps what it has, as
                # `ema run` does)
                raise EmaStopped(f"the rig tripped: {ctl.tripped}")
            if self._abort:
                if ctl.running:
                    if ctl.cp.gen.run:
                        ctl.stop_signal()
                        self.stage = "aborting: the signal fades out"
                    return
                raise EmaStopped(self._abort_reason)

        def after(_block) -> None:
            self._in_block = False

        ctl.add_before_block(before)
        ctl.add_listener(after)
        ctl.add_listener(self.live.add)

    def _progress(self, stage: str, i: int, n: int, f: float) -> None:
        if stage.startswith("dwell"):
            self._dwelling = True
        if stage == "multisine":
            (self.live.start_multisine if i == 0 else self.live.end_multisine)()
        if stage.startswith("refine") and i > 0:
            self.live.stepped_point(f, stage)
        self.stage, self.stage_i, self.stage_n, self.stage_f = stage, i, n, f

    def _run(self) -> None:
        from hydromodal.ema.checks import field_json
        from hydromodal.ema.report import write_report
        from hydromodal.ema.run import compare_with_truth, run_ema
        from hydromodal.ema.store import SurveyStore
        from hydromodal.ema.uff import write_uff
        from hydromodal.rig.factory import make_twin
        from hydromodal.runtime.recorder import Recorder

        st, cfg = self.structure, self.cfg
        self.state = "running"
        rig = None
        store = rec = None
        try:
            self.out.mkdir(parents=True, exist_ok=False)
            rig = make_twin(cfg, structure=st)
            rec = Recorder(self.out / "dwells.h5", cfg, "", meta={
                "command": "serve (EMA page)", "rig": "sim", "structure": st.name},
                extra_fields=rig.extra_fields)
            store = SurveyStore(self.out / "ema.h5", cfg, st, self.text,
                                settings=self.settings, f_range=(self.f_lo, self.f_hi))
            result = run_ema(cfg, st, self.f_lo, self.f_hi, self.settings, recorder=rec,
                             survey_recorder=store, progress=self._progress, rig=rig,
                             on_controller=self._hooks)
            # run_ema has shut its controller down: nothing moves from here on
            self.state = "writing"
            self.stage = "writing the files"
            self._in_block = False
            store.write_frf(result.survey, st.sensor_names)
            store.write_fit(result.fit.to_json())
            store.write_field_checks(field_json(result))
        except EmaStopped as exc:
            self._ended(exc, rig)
            return
        except Exception as exc:  # noqa: BLE001 - shown on the page, the rig left safe
            # the E-stop word refuses what came next before a tick latched it (a signal's
            # start): the test was E-stopped, it did not fail
            self._ended(EmaStopped("the E-stop was pressed") if self._estop else exc, rig,
                        failed=not self._estop)
            return
        finally:
            for h in (rec, store):
                if h is not None:
                    try:
                        h.close()
                    except Exception:  # noqa: BLE001
                        pass
            self.wall_s = time.time() - self.t_wall0
        self.events = result.events[-200:]
        self.rig_time_s = result.simulated_s
        try:
            f, h, _ = result.survey.arrays()
            uff = write_uff(self.out / "ema.uff", st, f, h, result.modes,
                            f_range=(self.f_lo, self.f_hi))
            truth = compare_with_truth(result, st)
            write_report(result, st, self.out, truth)
            coh = _survey_coherence(result, f)
            self.result_view = {**fit_view(result.fit, result.modes, result.candidates, f, h,
                                           result.dwells, result.flags, coh),
                                "stages": _json(result.stages),
                                "rig_time_s": result.simulated_s}
            self.files = {"report": self.out / "report.md", "ema.h5": self.out / "ema.h5",
                          "uff": uff}
            self.state = "finished" if not result.trips else "tripped"
            self.stage = self.state
            if result.trips:
                self.message = (f"the rig tripped ({result.trips[0].get('kind')}) during "
                                "the dwells: the identification so far is kept")
        except Exception as exc:  # noqa: BLE001
            self.message = f"the test ran; its files failed: {type(exc).__name__}: {exc}"
            self.state = "failed"
        finally:
            if rig is not None:
                rig.close()

    def _ended(self, exc: BaseException, rig, failed: bool = False) -> None:
        ctl = self.ctl
        try:
            if ctl is not None:
                self._done = True
                if ctl.running and not ctl.tripped:
                    ctl.stop_signal()
                    ctl.run_until(lambda c: not c.running, 30.0)
                ctl.shutdown()
                self.rig_time_s = ctl.time_s
                self.events = [e.to_json() for e in ctl.events][-200:]
        except Exception:  # noqa: BLE001 - the twin is closed below regardless
            pass
        finally:
            if rig is not None:
                rig.close()
        tripped = ctl is not None and ctl.tripped is not None
        self.state = "failed" if failed else ("tripped" if tripped else "aborted")
        self.stage = self.state
        self.message = (f"{type(exc).__name__}: {exc}" if failed else str(exc)).splitlines()[0]
        # what was measured stays on disk (ema.h5 holds the blocks up to the stop)
        if (self.out / "ema.h5").exists():
            self.files = {"ema.h5": self.out / "ema.h5"}

    def rig_state(self) -> dict | None:
        """The test's own rig as the header shows the controller view's: mode, manifold,
        servovalve, signal, trip, command (None before its controller exists)."""
        ctl = self.ctl
        if ctl is None:
            return None
        return {"mode": ctl.state, "manifold_on": ctl.manifold_on, "valve_on": ctl.valve_on,
                "running": ctl.running, "trip": ctl.tripped, "command_v": float(ctl.cs.u)}

    def status(self) -> dict:
        plan = self.plan
        left = max(plan["most_s"] - self.rig_time_s, 0.0) if self.moving else 0.0
        return _json({"state": self.state, "stage": self.stage, "stage_i": self.stage_i,
                      "stage_n": self.stage_n, "stage_frequency_hz": self.stage_f,
                      "rig_time_s": self.rig_time_s, "rig_time_left_s": left,
                      "least_s": plan["least_s"], "most_s": plan["most_s"],
                      "wall_s": (time.time() - self.t_wall0) if self.moving else self.wall_s,
                      "message": self.message, "run": self.out.name,
                      "structure": self.structure.name, "range_hz": [self.f_lo, self.f_hi],
                      "files": sorted(self.files), "rig": self.rig_state()})


def _has_frf(path: Path) -> bool:
    """The file holds a survey's FRFs (``/frf``): a test stopped before it does not."""
    import h5py

    try:
        with h5py.File(path, "r") as f:
            return "frf" in f
    except (OSError, ValueError):
        return False


def _survey_coherence(result, f: np.ndarray) -> np.ndarray | None:
    """The multisine's coherence at the survey points (NaN at stepped points)."""
    ms = result.multisine
    if ms is None:
        return None
    out = np.full((len(result.sensor_names), f.size), np.nan)
    idx = np.searchsorted(ms.freqs, f)
    ok = (idx < ms.freqs.size) & (np.abs(ms.freqs[np.minimum(idx, ms.freqs.size - 1)] - f)
                                  < 1e-9)
    out[:, ok] = ms.coherence[:, idx[ok]]
    return out


# ---- the desk -------------------------------------------------------------------------------
class EmaDesk:
    """Structures, pre-flight, the one running test, and the past runs of a runs folder."""

    def __init__(self, cfg: RigConfig, runs_dir: str | Path) -> None:
        self.cfg = cfg
        self.runs_dir = Path(runs_dir)
        self.job: EmaJob | None = None
        self.lock = threading.Lock()
        self.initial_run: str | None = None  #: the run the page opens first (serve --open)

    # -- structures --
    def structures(self) -> list[str]:
        return list(bundled_structures())

    def structure(self, name: str | None, text: str | None) -> tuple[Structure, str, str]:
        """``(structure, its text, its name)``: a bundled one by name, or an upload."""
        if text is not None:
            return parse_structure(name or "upload.toml", text), text, name or "upload.toml"
        files = bundled_structures()
        if name not in files:
            raise InputError(f"structure {name!r}: one of {', '.join(files)}, or upload a "
                             "file")
        p = files[name]
        return load_structure(p), p.read_text(encoding="utf-8"), p.name

    def describe(self, st: Structure) -> dict:
        return _json({"name": st.name, "sensors": st.sensor_names,
                      "modes_of_the_twin": len(st.modes),
                      "geometry": st.geometry_json()})

    # -- the test --
    def preflight(self, st: Structure, msg: dict,
                  cfg: RigConfig | None = None) -> tuple[object, dict]:
        """The settings and plan of a test (``cfg``: the panel's configuration now, the
        Configure tab's changes in it; the desk's own when omitted)."""
        f_lo, f_hi = msg["f_lo_hz"], msg["f_hi_hz"]
        settings, plan = plan_settings(cfg or self.cfg, st, f_lo, f_hi, msg["budget_s"],
                                       msg.get("line_spacing_hz", 0.02),
                                       msg.get("dwell", True), msg.get("survey", "auto"),
                                       msg.get("rest_s", 20.0))
        return settings, plan

    def start(self, st: Structure, text: str, msg: dict, client: str,
              cfg: RigConfig | None = None, check=None) -> EmaJob:
        """Start a test (``cfg``: as :meth:`preflight`).

        ``check()`` (the panel's: the client has control, the rig is free, no trip or
        E-stop) raises if the test may not start; it is called under the desk's lock
        once the new job is the desk's, so an E-stop or a control release that comes
        after it reaches the job (they write their word first, then look for the job),
        and one that came before it refuses the start.
        """
        cfg = cfg or self.cfg
        with self.lock:
            if self.job is not None and self.job.moving:
                raise InputError("an EMA is already running: abort it first")
            settings, plan = self.preflight(st, msg, cfg)
            out = self._new_run_dir()
            job = EmaJob(cfg, st, text, msg["f_lo_hz"], msg["f_hi_hz"], settings, plan, out,
                         client)
            old, self.job = self.job, job
            try:
                if check is not None:
                    check()
                if job._estop or job._abort:  # pressed while it was being made
                    raise InputError("the E-stop was pressed (or control given up): "
                                     "nothing was started")
            except BaseException:
                self.job = old
                raise
            job.thread.start()
            return job

    def _new_run_dir(self) -> Path:
        self.runs_dir.mkdir(parents=True, exist_ok=True)
        stamp = time.strftime("ema-%Y%m%d-%H%M%S")
        out, k = self.runs_dir / stamp, 1
        while out.exists():
            k += 1
            out = self.runs_dir / f"{stamp}-{k}"
        return out

    @property
    def moving(self) -> bool:
        return self.job is not None and self.job.moving

    def press_estop(self) -> None:
        if self.job is not None:
            self.job.press_estop()

    def estop_latched(self) -> bool:
        return self.job is None or self.job.estop_latched()

    def close(self, timeout_s: float = 30.0) -> None:
        """The panel shuts down: a running test is aborted (faded out) and waited for."""
        job = self.job
        if job is not None and job.moving:
            job.abort("the panel was shut down: the test was aborted")
        if job is not None and job.thread.is_alive():  # (or writing its files)
            job.thread.join(timeout=timeout_s)

    def client_lost(self) -> None:
        """The controlling client is gone: nothing moves unasked (the test is aborted)."""
        if self.moving:
            self.job.abort("the controlling client was lost: the test was aborted (the "
                           "signal faded out)")

    # -- past runs --
    def runs(self) -> list[dict]:
        """The runs in the runs folder (a folder holding an ``ema.h5``), newest first."""
        if not self.runs_dir.is_dir():
            return []
        out = []
        for d in self.runs_dir.iterdir():
            p = d / "ema.h5"
            if d.is_dir() and not d.is_symlink() and p.is_file():
                running = self.job is not None and self.job.moving and self.job.out == d
                out.append({"name": d.name, "mtime": p.stat().st_mtime, "running": running,
                            "openable": not running and _has_frf(p),
                            "files": sorted(n for n in ("report.md", "ema.h5", "ema.uff")
                                            if (d / n).is_file())})
        return sorted(out, key=lambda r: r["mtime"], reverse=True)

    def run_dir(self, name: str) -> Path:
        """A run's folder in the runs folder (no path, no link out of it), or refused."""
        safe = Path(name).name
        d = self.runs_dir / safe
        if safe != name or safe.startswith(".") or d.is_symlink() or not (d / "ema.h5"
                                                                           ).is_file():
            raise InputError(f"no run {name!r} in {self.runs_dir}")
        if self.job is not None and self.job.moving and self.job.out == d:
            raise InputError(f"run {name} is still running")
        return d

    def open_run(self, name: str, f_lo: float | None = None, f_hi: float | None = None,
                 max_modes: int | None = None) -> dict:
        """A past run's FRFs identified again (its range, or another), without the rig."""
        from hydromodal.analysis.modal import identify
        from hydromodal.ema.run import split_confident
        from hydromodal.ema.store import load_frf

        d = self.run_dir(name)
        if not _has_frf(d / "ema.h5"):
            raise InputError(f"run {name}: its ema.h5 holds no FRFs (the test ended before "
                             "its survey was done): nothing to identify")
        data = load_frf(d / "ema.h5")
        lo0, hi0 = data.range_hz
        lo, hi = (lo0 if f_lo is None else f_lo), (hi0 if f_hi is None else f_hi)
        f = data.frequency_hz
        sel = (f >= lo) & (f <= hi)
        if not 0 < lo < hi or sel.sum() < 8:
            raise InputError(f"range {lo:g}-{hi:g} Hz: fewer than 8 survey points inside "
                             f"(the run covers {f.min():g}-{f.max():g} Hz)")
        if max_modes is not None and not 1 <= max_modes <= 60:
            raise InputError("max modes: 1 to 60")
        fit = identify(f, data.h, noise=data.noise, f_lo=lo, f_hi=hi,
                       sensor_names=data.sensor_names, max_modes=max_modes)
        modes, candidates = split_confident(fit.modes)
        try:
            st = parse_structure("structure.toml", data.structure)
            geometry = st.geometry_json()
        except (ConfigError, InputError):
            geometry = None
        return {**fit_view(fit, modes, candidates, f[sel], data.h[:, sel]),
                "run": name, "range_hz": [lo, hi], "recorded_range_hz": [lo0, hi0],
                "structure": data.structure_name, "geometry": _json(geometry),
                "notes": data.notes,
                "files": sorted(n for n in ("report", "ema.h5", "uff") if (d / {
                    "report": "report.md", "ema.h5": "ema.h5", "uff": "ema.uff"}[n]
                ).is_file())}

    def file(self, run: str, kind: str) -> Path:
        """A run's report, ``ema.h5`` or UFF file."""
        names = {"report": "report.md", "ema.h5": "ema.h5", "uff": "ema.uff"}
        if kind not in names:
            raise InputError(f"file {kind!r}: one of {', '.join(names)}")
        p = self.run_dir(run) / names[kind]
        if not p.is_file():
            raise InputError(f"run {run} has no {names[kind]}")
        return p
