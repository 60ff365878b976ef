"""The EMA run file (``ema.h5``): the whole survey kept, so it can be analysed again.

Layout::

    /raw/<channel>        float32, every block of the test (survey, refinements, dwells),
                          decimated from the tick rate to ``raw_rate_hz`` by an 8th-order
                          Butterworth low-pass at 0.4 x that rate run across blocks (the
                          same filter on force and responses, so FRFs from these channels
                          are unchanged by it); attributes ``rate_hz``, ``t0_s``, ``unit``
    /stages               table: stage, f_lo_hz, f_hi_hz, t_start_s
    /frf/frequency_hz     (F,)   the survey's FRF points (sorted)
    /frf/h_re, /frf/h_im  (S, F) accelerance [(m/s²)/N]
    /frf/noise            (S, F) its standard deviation
    /frf/source           (F,)   "multisine", "stepped", "refine 1", ...
    /multisine            attributes of the design (lines, period, peaks) if one ran
    attributes: config (TOML), structure (TOML text), sensor_names (JSON), range_hz,
                settings (JSON), software

A multi-input test (several exciters, :class:`SurveyStore` with ``exciters``; issue 22,
docs/model-notes.md §45) records ``/raw/<exciter>.reference``, ``<exciter>.feedback``,
``<exciter>.force`` per exciter, then ``/raw/acc_<sensor>``, and adds::

    /mimo/frequency_hz              (F,)       the survey's lines
    /mimo/h_re, /mimo/h_im          (S, N, F)  the FRF matrix [(m/s²)/N]
    /mimo/sigma                     (S, N, F)  its standard deviation
    /mimo/condition                 (F,)       cond(G_xx) per line
    /mimo/multiple_coherence        (S, F)
    /mimo/partial_coherence         (S, N, F)
    /mimo/cmif                      (min(S, N), F)
    /mimo/participation_re, _im     (R, N)     the modes' participation factors
    /mimo/shapes                    (S, R)     the modes' real shapes
    attributes of /mimo: exciter_names, sensor_names, modes, checks, survey, log (JSON)

and ``/frf`` holds the first exciter's column (``ema identify`` reads it as a
one-reference survey).

Plain h5py, HDFView and MATLAB read it: no compression filter beyond gzip, which every
HDF5 build has.  ``load_frf`` reads the FRF points back for ``ema identify``.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import h5py
import numpy as np
from scipy import signal as sps

from hydromodal import __version__
from hydromodal.ema.frf_data import FrfData
from hydromodal.errors import InputError

STAGE_DTYPE = np.dtype([("stage", "S32"), ("f_lo_hz", "f8"), ("f_hi_hz", "f8"),
                        ("t_start_s", "f8")])


class SurveyStore:
    """Streams an EMA run's channels into ``path`` (see the module notes)."""

    def __init__(self, path: str | Path, cfg, structure, structure_text: str = "",
                 raw_rate_hz: float = 200.0, settings=None, f_range=(0.0, 0.0),
                 exciters: tuple[str, ...] | None = None) -> None:
        self.path = Path(path)
        fs = cfg.controller.rate_hz
        self.decim = max(1, round(fs / raw_rate_hz))
        self.rate = fs / self.decim
        self.sos = sps.butter(8, 0.4 * self.rate, fs=fs, output="sos")
        #: several exciters: the group block's rows (``X.force``, ...) are recorded
        self.exciters = tuple(exciters) if exciters else None
        if self.exciters:
            self.names = [f"{x}.{f}" for x in self.exciters
                          for f in ("reference", "feedback", "force")]
            self.units = ["m", "m", "N"] * len(self.exciters)
        else:
            self.names = ["reference", "feedback", "force"]
            self.units = ["m", "m", "N"]
        self.names += [f"acc_{n}" for n in structure.sensor_names]
        self.units += ["m/s^2"] * len(structure.sensor_names)
        self.zi = None
        self.phase = 0
        self.t0: float | None = None
        self.buf: list[np.ndarray] = []
        self.buffered = 0
        self.f = h5py.File(self.path, "w")
        self.f.attrs["config"] = cfg.to_toml()
        self.f.attrs["structure"] = structure_text
        self.f.attrs["structure_name"] = structure.name
        self.f.attrs["sensor_names"] = json.dumps(structure.sensor_names)
        self.f.attrs["range_hz"] = np.asarray(f_range, float)
        self.f.attrs["settings"] = json.dumps(dataclasses.asdict(settings) if settings else {})
        self.f.attrs["software"] = f"hydromodal {__version__}"
        g = self.f.create_group("raw")
        for n, u in zip(self.names, self.units, strict=True):
            d = g.create_dataset(n, (0,), maxshape=(None,), dtype="f4", chunks=(8192,),
                                 compression="gzip", compression_opts=1, shuffle=True)
            d.attrs["unit"] = u
            d.attrs["rate_hz"] = self.rate
        self.stages = self.f.create_dataset("stages", (0,), maxshape=(None,),
                                            dtype=STAGE_DTYPE, chunks=(64,))

    def mark(self, stage: str, f_lo: float, f_hi: float, design=None,
             t_s: float | None = None) -> None:
        """A new stage starts (at the next block)."""
        t = t_s if t_s is not None else self.t_next
        n = self.stages.shape[0]
        self.stages.resize((n + 1,))
        self.stages[n] = (stage.encode()[:32], f_lo, f_hi, t)
        if design is not None:
            g = self.f.require_group("multisine")
            g.attrs["lines_hz"] = design.lines_hz
            g.attrs["amplitudes_m"] = design.amplitudes_m
            g.attrs["period_s"] = design.period_s
            g.attrs["peak_m"] = design.peak_m
            g.attrs["peak_velocity_m_s"] = design.peak_velocity_m_s
            g.attrs["peak_acceleration_m_s2"] = design.peak_acceleration_m_s2

    @property
    def t_next(self) -> float:
        return float(self.t0 + (self.written + self.buffered) / self.rate) if self.t0 is not \
            None else 0.0

    @property
    def written(self) -> int:
        return int(self.f["raw"][self.names[0]].shape[0])

    def append(self, block: np.ndarray) -> None:
        """A recorded block of the structure rig (record fields, force, accelerations)."""
        if self.exciters:  # a lockstep group's block: rows by name
            rows = np.vstack([block[n] for n in self.names])
        else:
            rows = np.vstack([block["reference"], block["feedback"], block.extra])
        if self.zi is None:
            # start in the steady state of the first sample: no filter transient
            self.zi = sps.sosfilt_zi(self.sos)[:, None, :] * rows[None, :, :1]
            self.t0 = float(block["time", 0])
        y, self.zi = sps.sosfilt(self.sos, rows, axis=1, zi=self.zi)
        start = (-self.phase) % self.decim
        keep = y[:, start::self.decim]
        self.phase = (self.phase + rows.shape[1]) % self.decim
        self.buf.append(keep.astype(np.float32))
        self.buffered += keep.shape[1]
        if self.buffered >= 2000:
            self.flush()

    def flush(self) -> None:
        if not self.buf:
            return
        data = np.hstack(self.buf)
        n0 = self.written
        for i, n in enumerate(self.names):
            d = self.f["raw"][n]
            d.resize((n0 + data.shape[1],))
            d[n0:] = data[i]
            d.attrs["t0_s"] = self.t0
        self.buf, self.buffered = [], 0
        self.f.flush()

    def write_frf(self, survey, sensor_names: list[str]) -> None:
        keep = survey.kept()
        f, h, noise = survey.arrays()
        g = self.f.require_group("frf")
        for k in ("frequency_hz", "h_re", "h_im", "noise", "source"):
            if k in g:
                del g[k]
        g["frequency_hz"] = f
        g["h_re"] = h.real
        g["h_im"] = h.imag
        g["noise"] = noise
        g["source"] = np.array([survey.source[j].encode() for j in keep], "S16")
        g.attrs["sensor_names"] = json.dumps(sensor_names)
        g.attrs["stages"] = json.dumps(survey.stages)

    def write_mimo(self, result) -> None:
        """A multi-input test's results (:class:`hydromodal.ema.mimo_run.MimoResult`):
        ``/mimo`` (see the module notes) and the first exciter's column as ``/frf``."""
        from hydromodal.jsonsafe import json_safe

        frf = result.frf
        g = self.f.require_group("mimo")
        for k in list(g):
            del g[k]
        g["frequency_hz"] = frf.freqs_hz
        g["h_re"], g["h_im"] = frf.h.real, frf.h.imag
        g["sigma"] = frf.sigma
        g["condition"] = frf.condition
        g["multiple_coherence"] = frf.multiple_coherence
        g["partial_coherence"] = frf.partial_coherence
        g["cmif"] = result.cmif
        part = np.array([m.participation for m in result.modes], complex).reshape(
            len(result.modes), len(result.exciter_names))
        g["participation_re"], g["participation_im"] = part.real, part.imag
        g["shapes"] = np.array([m.shape for m in result.modes], float).reshape(
            len(result.modes), len(result.sensor_names)).T
        g.attrs["exciter_names"] = json.dumps(result.exciter_names)
        g.attrs["sensor_names"] = json.dumps(result.sensor_names)
        g.attrs["modes"] = json.dumps(json_safe([m.to_json() for m in result.modes]))
        g.attrs["checks"] = json.dumps(json_safe(result.checks_json()))
        g.attrs["survey"] = json.dumps(json_safe(result.survey_json()))
        g.attrs["log"] = json.dumps(list(result.fit.log))
        g.attrs["dwells"] = json.dumps(json_safe(list(result.dwells)))
        f = self.f.require_group("frf")
        for k in ("frequency_hz", "h_re", "h_im", "noise", "source"):
            if k in f:
                del f[k]
        f["frequency_hz"] = frf.freqs_hz
        f["h_re"], f["h_im"] = frf.h[:, 0].real, frf.h[:, 0].imag
        f["noise"] = frf.sigma[:, 0]
        f["source"] = np.array([b"mimo"] * frf.freqs_hz.size, "S16")
        f.attrs["sensor_names"] = json.dumps(result.sensor_names)
        f.attrs["stages"] = json.dumps(json_safe(result.stages))
        f.attrs["reference"] = result.exciter_names[0]
        self.f.attrs["fit"] = json.dumps(json_safe(result.fit.to_json()))

    def write_trip(self, message: str, events: list[dict]) -> None:
        """A test stopped by a trip: why, and every event (``/`` attributes ``trip``,
        ``events``)."""
        from hydromodal.jsonsafe import json_safe

        self.f.attrs["trip"] = message
        self.f.attrs["events"] = json.dumps(json_safe(events))

    def write_fit(self, fit_json: dict) -> None:
        self.f.attrs["fit"] = json.dumps(fit_json)

    def write_field_checks(self, checks_json: dict) -> None:
        """What the field checks found (:func:`hydromodal.ema.checks.field_json`)."""
        self.f.attrs["field_checks"] = json.dumps(checks_json)

    def close(self) -> None:
        if self.f:
            self.flush()
            self.f.close()
            self.f = None


def load_frf(path: str | Path) -> FrfData:
    """The FRF points an ``ema run`` stored: frequency, H, noise, sensor names, range.

    A file edited by hand is checked before anything is identified (docs/model-notes.md
    §35): every dataset numeric and finite, the shapes ``(F,)`` and ``(S, F)`` agreeing
    with each other and with the ``S`` sensor names, the frequencies positive and strictly
    increasing (as ``ema run`` writes them: a reversed axis cannot be told from an axis
    reversed without its FRF columns, so it is refused, not guessed), the noise >= 0 and
    not every FRF zero.  Each problem is one :class:`InputError` line naming the file and
    the dataset.  A sensor whose FRF is zero at every point (a dead channel recorded as a
    flat 0) is kept and named in ``notes``.
    """
    p = Path(path)
    if p.is_dir():
        p = p / "ema.h5"
    if not p.exists():
        raise InputError(f"{p}: no such file (give the --out folder of an `ema run` or its "
                         "ema.h5)")
    try:
        with h5py.File(p, "r") as f:
            if "frf" not in f:
                raise InputError(f"{p}: not an `ema run` file (no /frf group)")
            g = f["frf"]
            arrays = {k: _numeric(p, g, k) for k in ("frequency_hz", "h_re", "h_im",
                                                     "noise")}
            names = _json_attr(p, g, "sensor_names", "/frf")
            stages = _json_attr(p, g, "stages", "/frf", "[]")
            rng = np.asarray(f.attrs["range_hz"])
            data = {
                "range_hz": rng,
                "structure": str(f.attrs.get("structure", "")),
                "structure_name": str(f.attrs.get("structure_name", "")),
                "stages": stages,
            }
    except OSError as exc:
        raise InputError(f"{p}: not a readable HDF5 file ({exc})") from None
    except KeyError as exc:
        raise InputError(f"{p}: incomplete `ema run` file (missing {exc})") from None
    return FrfData(**_checked_frf(p, arrays, names, data["range_hz"]),
                   **{k: v for k, v in data.items() if k != "range_hz"})


def _numeric(p: Path, g, key: str) -> np.ndarray:
    """``/frf/<key>`` as a float array (a one-line error if it is not numbers)."""
    a = g[key][()]
    if not isinstance(a, np.ndarray) or a.dtype.kind not in "iuf":
        raise InputError(f"{p}: /frf/{key} is not an array of numbers (dtype "
                         f"{getattr(a, 'dtype', type(a).__name__)})")
    return a.astype(float)


def _json_attr(p: Path, g, key: str, where: str, default: str | None = None):
    text = g.attrs[key] if default is None else g.attrs.get(key, default)
    try:
        return json.loads(text)
    except (TypeError, ValueError):
        raise InputError(f"{p}: {where} attribute {key} is not JSON") from None


def _checked_frf(p: Path, a: dict[str, np.ndarray], names, rng: np.ndarray) -> dict:
    """The checks of :func:`load_frf` on the arrays it read (see there)."""
    f, re_, im_, noise = (a[k] for k in ("frequency_hz", "h_re", "h_im", "noise"))
    if f.ndim != 1 or f.size < 2:
        raise InputError(f"{p}: /frf/frequency_hz must be one row of at least 2 "
                         f"frequencies (shape {f.shape})")
    n_f = f.size
    if not (isinstance(names, list) and names and all(isinstance(n, str) for n in names)):
        raise InputError(f"{p}: /frf attribute sensor_names must be a JSON list of names")
    want = (len(names), n_f)
    for k in ("h_re", "h_im", "noise"):
        if a[k].shape != want:
            raise InputError(f"{p}: /frf/{k} has shape {a[k].shape}, but /frf/frequency_hz "
                             f"has {n_f} points and sensor_names {len(names)} sensors: "
                             f"{want} expected (a trimmed or mismatched dataset)")
    for k, v in a.items():
        bad = ~np.isfinite(v)
        if bad.any():
            j = np.argwhere(bad)[0]
            at = (f"sensor {names[j[0]]!r}, point {j[1]}" if v.ndim == 2 else
                  f"point {j[0]}")
            raise InputError(f"{p}: /frf/{k} holds {int(bad.sum())} non-finite value(s) "
                             f"(inf or NaN; the first at {at}): every value must be a "
                             "finite number")
    if f[0] <= 0:
        raise InputError(f"{p}: /frf/frequency_hz starts at {f[0]:g} Hz: frequencies must "
                         "be > 0")
    step = np.diff(f)
    if np.any(step == 0):
        j = int(np.flatnonzero(step == 0)[0])
        raise InputError(f"{p}: /frf/frequency_hz repeats {f[j]:.6g} Hz (points {j} and "
                         f"{j + 1}): each frequency once")
    if np.any(step < 0):
        j = int(np.flatnonzero(step < 0)[0])
        what = "runs downwards" if np.all(step < 0) else "is not in increasing order"
        raise InputError(f"{p}: /frf/frequency_hz {what} ({f[j]:.6g} Hz at point {j}, "
                         f"{f[j + 1]:.6g} Hz at point {j + 1}): ema run writes it increasing, "
                         "and whether the columns of h_re, h_im and noise were reordered with "
                         "it cannot be told from the file (reordered alone, every FRF value "
                         "sits at another frequency): restore the increasing order of all "
                         "four datasets")
    if np.any(noise < 0):
        raise InputError(f"{p}: /frf/noise holds negative values (a standard deviation "
                         "is >= 0)")
    h = re_ + 1j * im_
    zero = ~np.any(h != 0, axis=1)
    if zero.all():
        raise InputError(f"{p}: /frf/h_re and /frf/h_im are zero for every sensor at every "
                         "point: no FRF to identify")
    try:
        r = np.asarray(rng, float).ravel()
    except (TypeError, ValueError):
        r = np.array([math.nan])
    if r.shape != (2,) or not np.all(np.isfinite(r)) or not 0 <= r[0] < r[1]:
        raise InputError(f"{p}: attribute range_hz must be two frequencies START < STOP "
                         f"(it is {np.asarray(rng).tolist()})")
    notes = [f"sensor {n!r}: FRF zero at every point (a dead or zeroed channel): its shape "
             "entries are 0" for n, z in zip(names, zero, strict=True) if z]
    return {"frequency_hz": f, "h": h, "noise": noise, "sensor_names": names,
            "range_hz": (float(r[0]), float(r[1])), "notes": notes}
