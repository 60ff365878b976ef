"""Seeded random modal structures and synthetic stepped-sine surveys (no rig).

* :func:`random_structure` -- a plate-like deck (length 1, width ``b``) with sensors and
  the exciter mount at random points; mode ``r`` has the shape
  ``sin(m pi x) * cos(n pi y / b)`` (distinct ``(m, n)``) perturbed smoothly, normalised
  to a largest entry of 1 over sensors and mount.  Frequencies in 1-10 Hz with, by
  choice of the seed, close pairs 1.0-1.5 half-power bandwidths apart (bandwidth
  ``2 zeta f``), modes 2-5 % inside either end of the range, weak mount participation
  (0.2-0.3 of the shape's largest entry), damping 0.3-5 % (log-uniform), modal masses
  10-500 t, sensor noise 1e-5-1e-4 (m/s^2)/sqrt(Hz), 3-12 sensors.  Shapes are redrawn
  (up to 300 times, then the least collinear draw is kept) until no two modes have a MAC
  above 0.9 at the sensors and every mode reaches 0.3 on some sensor.
* :func:`synthetic_survey` -- the true accelerance plus complex Gaussian noise of the
  sine-correlation estimator: white noise of density ``N_d`` gives a Fourier coefficient
  over a window ``T`` with complex std ``N_d sqrt(2 / T)``; ``T`` is the survey's window
  (``max(2, ceil(f / 2))`` whole cycles, as :func:`hydromodal.ema.run.stepped_sine`),
  divided by the force amplitude ``F = M w^2 A(f)`` with ``A(f)`` the exciter's envelope
  (:func:`hydromodal.ema.run.envelope_amplitude`, preset "450kg") and ``M`` the moving
  mass (load + piston).  Simplification: the structure's own motion is left out of the
  force (it is small against the exciter stroke for these masses) and the settling error
  of the rig survey (its quality figure) is not modelled.
* :func:`detectable` -- a mode is detectable when its own resonant response on its best
  sensor, ``max_k |phi_k phi_mount| / (2 zeta m) * F(f_r)`` [m/s^2], is at least 20 dB
  (a factor 10) above that sensor's noise on one survey point, ``N_d sqrt(2 / T(f_r))``.
* ``random_structure(seed, field=True)`` -- the same structure (the same draws) with
  field conditions drawn per seed (:func:`draw_field`, issue 19): ambient forces at an
  ambient-to-exciter response ratio 0-1 (:func:`ambient_ratio`), amplitude-dependent
  modes, damping coupling (complex modes), drift and 0-2 sensor faults.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import numpy as np

from hydromodal.plant.structure import ExciterPoint, Sensor, Structure, StructureMode

F_LO, F_HI = 1.0, 10.0


@dataclass(frozen=True)
class Exciter:
    """What sets the force of the synthetic survey."""

    moving_mass_kg: float
    envelope: object  #: callable f -> amplitude [m]
    #: the default EMA survey's multisine lines [Hz] and their amplitudes [m]
    #: (``design_multisine`` over 1-10 Hz at ``EmaSettings.line_spacing_hz``)
    survey_lines_hz: tuple = ()
    survey_amplitudes_m: tuple = ()

    def force(self, f_hz: np.ndarray) -> np.ndarray:
        """Force amplitude of a single sine at the envelope [N]."""
        f = np.atleast_1d(np.asarray(f_hz, float))
        return np.array([self.moving_mass_kg * (2 * math.pi * v) ** 2 * self.envelope(v)
                         for v in f])

    def survey_force(self) -> tuple[np.ndarray, np.ndarray]:
        """``(lines [Hz], force amplitude per line [N])`` of the default survey."""
        f = np.asarray(self.survey_lines_hz, float)
        return f, self.moving_mass_kg * (2 * math.pi * f) ** 2 * np.asarray(
            self.survey_amplitudes_m, float)


@functools.cache
def default_exciter() -> Exciter:
    """The 450 kg reaction-mass preset at its envelope."""
    from hydromodal.config import load_config
    from hydromodal.ema.multisine import design_multisine
    from hydromodal.ema.run import EmaSettings, envelope_amplitude

    cfg = load_config("450kg")
    d = design_multisine(cfg, F_LO, F_HI, EmaSettings().line_spacing_hz)
    return Exciter(cfg.load.mass_kg + cfg.actuator.piston_mass_kg,
                   lambda f: envelope_amplitude(cfg, f), tuple(d.lines_hz.tolist()),
                   tuple(d.amplitudes_m.tolist()))


def window_s(f_hz: np.ndarray) -> np.ndarray:
    """Sine-correlation window of the stepped-sine survey at ``f`` [s]."""
    f = np.asarray(f_hz, float)
    return np.maximum(2, np.ceil(0.5 * f)) / f


def _frequencies(rng: np.random.Generator, n: int, zetas: np.ndarray,
                 kind: set[str]) -> np.ndarray:
    for _ in range(1000):
        f = []
        if "low_end" in kind:
            f.append(F_LO * (1 + rng.uniform(0.02, 0.05)))
        if "high_end" in kind:
            f.append(F_HI * (1 - rng.uniform(0.02, 0.05)))
        while len(f) < n:
            f.append(math.exp(rng.uniform(math.log(1.1), math.log(9.4))))
        f = np.sort(np.array(f[:n]))
        if "close_pair" in kind and n >= 2:
            i = int(rng.integers(0, n - 1))
            bw = 2 * 0.5 * (zetas[i] + zetas[i + 1]) * f[i]
            f[i + 1] = f[i] + rng.uniform(1.0, 1.5) * bw
        order = np.argsort(f)
        f = f[order]
        bw = (zetas[order][:-1] + zetas[order][1:]) * f[:-1]
        if np.all(np.diff(f) >= 0.999 * bw) and f[0] >= F_LO * 1.02 and f[-1] <= F_HI * 0.98:
            return f
    raise RuntimeError("could not place the frequencies")


def random_structure(seed: int, field: bool = False, exciter: Exciter | None = None
                     ) -> Structure:
    """One random modal structure (deterministic for a seed).

    ``field=True``: the same structure with field conditions drawn by
    :func:`draw_field` from a generator of their own (``default_rng([seed, 19])``), so
    the clean and the field version of a seed share their modes and sensors; ``exciter``
    (default: the 450 kg preset) sets the force the ambient ratio and the nonlinearity
    are scaled to.
    """
    st = _ideal_structure(seed)
    return draw_field(st, seed, exciter) if field else st


def _ideal_structure(seed: int) -> Structure:
    rng = np.random.default_rng(seed)
    n_modes = int(rng.integers(2, 9))
    n_sens = int(rng.integers(3, 13))
    kind = {k for k, p in (("close_pair", 0.5), ("low_end", 0.3), ("high_end", 0.3),
                           ("weak", 0.4)) if rng.random() < p}
    zetas = np.exp(rng.uniform(math.log(0.003), math.log(0.05), n_modes))
    freqs = _frequencies(rng, n_modes, zetas, kind)
    b = rng.uniform(0.1, 0.4)
    pts = np.column_stack([rng.uniform(0.05, 0.95, n_sens + 1),
                           rng.uniform(0.0, b, n_sens + 1)])
    pts[0] = [rng.uniform(0.2, 0.45), rng.uniform(0.0, b)]  # the mount
    pairs = [(m, n) for m in range(1, 7) for n in range(0, 3)]
    best = (np.inf, None)
    for _ in range(300):
        chosen = rng.choice(len(pairs), n_modes, replace=False)
        shapes = []
        for c in chosen:
            m, n = pairs[c]
            ph = rng.uniform(-0.15, 0.15, 2)
            v = (np.sin(m * math.pi * pts[:, 0] + ph[0])
                 * np.cos(n * math.pi * pts[:, 1] / b + ph[1]))
            v = v + 0.05 * rng.standard_normal(v.size)
            shapes.append(v / np.max(np.abs(v)))
        shapes = np.array(shapes)  # (R, 1 + S)
        # mount participation between 0.2 and 1 of the largest entry
        for r in range(n_modes):
            mx = np.max(np.abs(shapes[r]))
            sgn = 1.0 if shapes[r, 0] >= 0 else -1.0
            if abs(shapes[r, 0]) < 0.2 * mx:
                shapes[r, 0] = sgn * 0.2 * mx
        if "weak" in kind:
            r = int(rng.integers(0, n_modes))
            shapes[r, 0] = math.copysign(rng.uniform(0.2, 0.3), shapes[r, 0] or 1.0)
        sens = shapes[:, 1:]
        g = sens @ sens.T
        nrm = np.sqrt(np.diag(g))
        macs = (g / np.outer(nrm, nrm)) ** 2
        np.fill_diagonal(macs, 0)
        worst = macs.max() + (1.0 if np.any(np.abs(sens).max(axis=1) <= 0.3) else 0.0)
        if worst < best[0]:
            best = (worst, shapes.copy())
        if worst < 0.9:
            break
    shapes = best[1]  # the least collinear draw if none reached MAC < 0.9
    shapes = shapes / np.max(np.abs(shapes), axis=1, keepdims=True)
    names = [f"S{k + 1}" for k in range(n_sens)]
    masses = np.exp(rng.uniform(math.log(1e4), math.log(5e5), n_modes))
    modes = tuple(StructureMode(f"mode {r + 1}", float(freqs[r]), float(zetas[r]),
                                float(masses[r]),
                                {"X": float(shapes[r, 0]),
                                 **{nm: float(shapes[r, 1 + k]) for k, nm in enumerate(names)}})
                  for r in range(n_modes))
    noise = np.exp(rng.uniform(math.log(1e-5), math.log(1e-4), n_sens))
    sensors = tuple(Sensor(nm, float(noise[k]), 100.0) for k, nm in enumerate(names))
    return Structure(f"random-{seed}", "X", modes, sensors)


def random_structures(n: int = 50, seed: int = 0, field: bool = False) -> list[Structure]:
    """``n`` structures from consecutive seeds ``seed, seed + 1, ...``."""
    return [random_structure(seed + i, field) for i in range(n)]


# ---- field conditions (issue 19) --------------------------------------------------------
#: the controller rate the ambient filters are designed at (the twin's default) [Hz]
FIELD_RATE_HZ = 5000.0
FAULT_KINDS = ("dead", "clipped", "flipped", "gain", "hum")


def resonant_amplitudes(structure: Structure, exciter: Exciter | None = None) -> np.ndarray:
    """``(R,)`` peak modal acceleration at unit shape [m/s^2] of each mode at resonance
    under the exciter's force at its envelope: ``|phi_mount| F(f_r) / (2 zeta m)`` (a
    sensor ``k`` sees ``|phi_k|`` times it)."""
    ex = exciter or default_exciter()
    return np.array([abs(m.shape[structure.exciter_point]) * ex.force([m.frequency_hz])[0]
                     / (2 * m.damping_ratio * m.modal_mass_kg) for m in structure.modes])


def ambient_ratio(structure: Structure, exciter: Exciter | None = None,
                  fs: float = FIELD_RATE_HZ) -> np.ndarray:
    """``(R,)`` ambient-to-exciter response ratio of each mode.

    The rms of the mode's own acceleration response to the structure's ambient forces in
    its band ``f_r (1 +- 10 zeta_r)`` (94 % of a resonance's power under a flat force),
    ``sqrt(int |w^2 H_r|^2 S_fr df)`` with ``H_r = 1 / (m_r (w_r^2 - w^2 + 2 j zeta_r w_r
    w))`` and ``S_fr`` the PSD of its ambient modal force
    (:func:`hydromodal.plant.field.modal_force_psd`), over the rms of its response in
    the same band to the exciter's survey, ``sqrt(sum_l |w_l^2 H_r(w_l) phi_mount F_l|^2
    / 2)`` over the default multisine's lines ``l`` there (:meth:`Exciter.survey_force`;
    at least the line nearest the resonance) — the ratio the EMA's ambient check
    measures (docs/model-notes.md §34.8).  Both scale with the same shape value, so the
    ratio is the same at every sensor.  Linear, proportional modes (the file's nominal
    ones); ``fs`` the twin's rate.
    """
    from hydromodal.plant.field import modal_force_psd

    ex = exciter or default_exciter()
    fl, force = ex.survey_force()
    u = np.linspace(-10, 10, 2001)
    bands = [m.frequency_hz * (1 + m.damping_ratio * u) for m in structure.modes]
    sf = modal_force_psd(structure, np.concatenate(bands), fs)
    out = np.zeros(len(structure.modes))
    for r, m in enumerate(structure.modes):
        f = bands[r]
        s = sf[r, r, r * u.size:(r + 1) * u.size]
        w, wr, z = 2 * math.pi * f, 2 * math.pi * m.frequency_hz, m.damping_ratio
        h2 = w**4 / np.abs(m.modal_mass_kg * (wr**2 - w**2 + 2j * z * wr * w)) ** 2
        inside = (fl >= f[0]) & (fl <= f[-1])
        if not inside.any():
            inside = np.abs(fl - m.frequency_hz) == np.min(np.abs(fl - m.frequency_hz))
        wl = 2 * math.pi * fl[inside]
        hl = wl**2 / np.abs(m.modal_mass_kg * (wr**2 - wl**2 + 2j * z * wr * wl))
        exc = math.sqrt(0.5 * float(np.sum(
            (hl * abs(m.shape[structure.exciter_point]) * force[inside]) ** 2)))
        out[r] = math.sqrt(float(np.trapezoid(h2 * s, f))) / max(exc, 1e-300)
    return out


def draw_field(structure: Structure, seed: int, exciter: Exciter | None = None
               ) -> Structure:
    """The structure with field conditions drawn for ``seed`` (``default_rng([seed,
    19])``; docs/model-notes.md §34.8):

    * ambient: pink force at a random sensor or the mount, plus with probability 0.3
      each a walking crowd (pacing 1.5-2.5 Hz) and traffic (1-20 Hz) at other points,
      scaled so that the largest :func:`ambient_ratio` over the modes is a ratio drawn
      uniformly in 0-1;
    * nonlinearity (probability 0.5, 1-2 modes): a frequency drop of 0.5-4 % and a
      damping rise of 0-50 % at the mode's resonant amplitude under the exciter's
      envelope force (:func:`resonant_amplitudes`), by harmonic balance
      (:func:`hydromodal.plant.field.equivalent_linear`);
    * complexity (probability 0.4): a damping coupling of the closest pair of modes,
      ``zeta_rs = +-(0.3-0.8) sqrt(zeta_r zeta_s)``;
    * drift (probability 0.5): -1..1 %/h of frequency, -10..10 %/h of damping, with
      probability 0.5 a random walk of 0-0.3 %/sqrt(h) (frequency) and 0-3 %/sqrt(h);
    * 0, 1 or 2 sensor faults (probability 0.4, 0.4, 0.2) on distinct sensors, kinds
      drawn from :data:`FAULT_KINDS`: dead (noise or zero), clipped at 0.2-0.6 of the
      sensor's largest resonant response, flipped, gain x1.3-3 or /1.3-3, 50/60 Hz hum of
      1e-4-1e-2 m/s^2 (3rd harmonic 0.3).

    The truth of what was drawn: :func:`hydromodal.plant.field.injected_truth`.
    """
    from hydromodal.plant.field import AmbientSource, Drift, FieldConditions, SensorFault

    rng = np.random.default_rng([seed, 19])
    modes, sensors = list(structure.modes), list(structure.sensors)
    names = [s.name for s in sensors]
    points = [structure.exciter_point, *names]
    amp = resonant_amplitudes(structure, exciter)
    # ambient
    target = float(rng.uniform(0.0, 1.0))
    pts = list(rng.permutation(points))
    srcs = [AmbientSource(str(pts[0]), "pink", 1.0, band_hz=(0.5, 50.0))]
    if rng.random() < 0.3:
        srcs.append(AmbientSource(str(pts[1 % len(pts)]), "crowd", float(rng.uniform(0.3, 1)),
                                  pacing_hz=float(rng.uniform(1.5, 2.5))))
    if rng.random() < 0.3:
        srcs.append(AmbientSource(str(pts[2 % len(pts)]), "traffic",
                                  float(rng.uniform(0.3, 1))))
    probe = dataclasses.replace(structure, field=FieldConditions(tuple(srcs)))
    ratio = float(np.max(ambient_ratio(probe, exciter)))
    k = target / ratio if ratio > 0 else 0.0
    srcs = tuple(dataclasses.replace(s, rms_n=s.rms_n * k) for s in srcs)
    # nonlinearity
    if rng.random() < 0.5:
        for r in rng.choice(len(modes), min(len(modes), int(rng.integers(1, 3))),
                            replace=False):
            m = modes[r]
            d = rng.uniform(0.005, 0.04)
            e = rng.uniform(0.0, 0.5)
            weq = 2 * math.pi * m.frequency_hz * (1 - d)
            q = amp[r] / weq**2
            gamma = ((1 - d) ** 2 - 1) / (0.75 * q * q)
            beta = e / (8 / (3 * math.pi) * weq * q)
            modes[r] = dataclasses.replace(m, cubic_stiffness_per_m2=float(gamma),
                                           damping_per_m_s=float(beta))
    # complexity
    coupling = ()
    if rng.random() < 0.4 and len(modes) >= 2:
        from hydromodal.plant.field import DampingCoupling

        f = np.array([m.frequency_hz for m in modes])
        i = int(np.argmin(np.diff(f) / f[:-1]))
        zr = math.sqrt(modes[i].damping_ratio * modes[i + 1].damping_ratio)
        zrs = float(rng.uniform(0.3, 0.8) * zr * rng.choice([-1.0, 1.0]))
        coupling = (DampingCoupling((modes[i].name, modes[i + 1].name), zrs),)
    # drift
    drift = None
    if rng.random() < 0.5:
        walk = rng.random() < 0.5
        drift = Drift(float(rng.uniform(-1, 1)), float(rng.uniform(-10, 10)),
                      float(rng.uniform(0, 0.3)) if walk else 0.0,
                      float(rng.uniform(0, 3)) if walk else 0.0)
    # sensor faults
    n_faults = min(len(sensors), int(rng.choice(3, p=[0.4, 0.4, 0.2])))
    for k_s in rng.choice(len(sensors), n_faults, replace=False):
        s = sensors[k_s]
        kind = str(rng.choice(FAULT_KINDS))
        peak = float(max(abs(m.shape[s.name]) * a for m, a in zip(modes, amp, strict=True)))
        if kind == "dead":
            fault = SensorFault(dead=str(rng.choice(["noise", "zero"])))
        elif kind == "clipped":
            fault = SensorFault(clip_m_s2=float(rng.uniform(0.2, 0.6) * peak))
        elif kind == "flipped":
            fault = SensorFault(flipped=True)
        elif kind == "gain":
            g = float(rng.uniform(1.3, 3.0))
            fault = SensorFault(gain_factor=g if rng.random() < 0.5 else 1 / g)
        else:
            fault = SensorFault(hum_m_s2=float(math.exp(rng.uniform(math.log(1e-4),
                                                                     math.log(1e-2)))),
                                hum_hz=float(rng.choice([50.0, 60.0])),
                                hum_harmonics=(1.0, 0.0, 0.3))
        sensors[k_s] = dataclasses.replace(s, fault=fault)
    fc = FieldConditions(srcs, coupling, drift, 0.0)
    return dataclasses.replace(structure, modes=tuple(modes), sensors=tuple(sensors),
                               field=fc)


def nonlinear_at_test(structure: Structure, seed: int, exciter: Exciter | None = None,
                      drop: tuple[float, float] = (0.015, 0.04), dwell_share: float = 0.6,
                      max_response_m_s2: float = 2.0) -> Structure:
    """``structure`` with 1-2 of its modes made amplitude-dependent where the EMA tests
    them: a frequency drop drawn in ``drop`` and a damping rise of 0-50 % at the mode's
    expected *dwell* amplitude (the validation of the amplitude-dependent flag,
    docs/model-notes.md §47).

    :func:`draw_field` calibrates its nonlinearity at the resonant amplitude under the
    exciter's whole envelope force, which the EMA never reaches: its dwells drive at
    ``dwell_share`` of the envelope and keep the predicted response under
    ``max_response_m_s2`` at every sensor (``EmaSettings``' defaults), so its drawn
    changes are mostly well under 1 % over the tested amplitudes.  Here the peak modal
    acceleration of the dwell is taken as ``min(dwell_share a_r, max_response_m_s2 /
    max_k |phi_kr|)`` (``a_r`` of :func:`resonant_amplitudes`) and the softening and the
    velocity damping are solved there by harmonic balance, as :func:`draw_field` does.
    The modes are drawn by ``default_rng([seed, 47])``; everything else of
    ``structure`` (its field conditions included) is kept.
    """
    rng = np.random.default_rng([seed, 47])
    modes = list(structure.modes)
    amp = resonant_amplitudes(structure, exciter)
    phis = structure.shape_matrix()
    for r in rng.choice(len(modes), min(len(modes), int(rng.integers(1, 3))), replace=False):
        m = modes[r]
        a = min(dwell_share * amp[r], max_response_m_s2 / float(np.max(np.abs(phis[:, r]))))
        d = rng.uniform(*drop)
        e = rng.uniform(0.0, 0.5)
        weq = 2 * math.pi * m.frequency_hz * (1 - d)
        q = a / weq**2
        gamma = ((1 - d) ** 2 - 1) / (0.75 * q * q)
        beta = e / (8 / (3 * math.pi) * weq * q)
        modes[r] = dataclasses.replace(m, cubic_stiffness_per_m2=float(gamma),
                                       damping_per_m_s=float(beta))
    return dataclasses.replace(structure, modes=tuple(modes))


def stepped_sine_sigma(f_hz: np.ndarray, force_n: np.ndarray,
                       noise_density: np.ndarray) -> np.ndarray:
    """``(S, F)`` complex std of stepped-sine FRF points from the sensor noise.

    ``N_d sqrt(2 / T(f)) / |F|`` with ``T`` the survey's window (:func:`window_s`): the
    ``noise`` to give :func:`hydromodal.analysis.modal.identify` for a rig survey
    (``force_n`` the measured force amplitude of each point, ``noise_density`` per
    sensor [(m/s^2)/sqrt(Hz)]).
    """
    f = np.asarray(f_hz, float)
    nd = np.asarray(noise_density, float)
    return nd[:, None] * np.sqrt(2 / window_s(f))[None, :] / np.abs(force_n)[None, :]


def noise_std(structure: Structure, f_hz: np.ndarray,
              exciter: Exciter | None = None) -> np.ndarray:
    """``(S, F)`` complex std of the FRF of one synthetic survey point."""
    ex = exciter or default_exciter()
    f = np.asarray(f_hz, float)
    return stepped_sine_sigma(f, ex.force(f), [s.noise_density for s in structure.sensors])


def synthetic_survey(structure: Structure, f_hz: np.ndarray, rng: np.random.Generator,
                     exciter: Exciter | None = None, noise_scale: float = 1.0,
                     rel_error: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Noisy stepped-sine FRFs ``(S, F)`` and their noise std ``(S, F)``.

    ``noise_scale`` multiplies the sensor noise; ``rel_error`` adds an independent
    complex error of std ``rel_error |H|`` per point (e.g. a survey's settling error,
    0.003 for the 0.3 % window agreement of :func:`hydromodal.ema.run.stepped_sine`),
    included in the returned std.
    """
    h = structure.accelerance(np.asarray(f_hz, float))
    sig = np.hypot(noise_scale * noise_std(structure, f_hz, exciter), rel_error * np.abs(h))
    n = (rng.standard_normal(h.shape) + 1j * rng.standard_normal(h.shape)) / math.sqrt(2)
    return h + sig * n, sig


def resonant_snr(structure: Structure, exciter: Exciter | None = None,
                 noise_scale: float = 1.0) -> np.ndarray:
    """``(R,)`` best-sensor resonant response of each mode over one point's noise."""
    ex = exciter or default_exciter()
    out = []
    for m in structure.modes:
        fr = np.array([m.frequency_hz])
        force = ex.force(fr)[0]
        noise = noise_scale * noise_std(structure, fr, ex)[:, 0] * force  # m/s^2
        resp = np.array([abs(m.shape[s.name] * m.shape[structure.exciter_point])
                         for s in structure.sensors]) / (2 * m.damping_ratio
                                                         * m.modal_mass_kg) * force
        out.append(float(np.max(resp / noise)))
    return np.array(out)


def detectable(structure: Structure, exciter: Exciter | None = None,
               noise_scale: float = 1.0) -> np.ndarray:
    """``(R,)`` bool: resonant response >= 20 dB above the noise on the best sensor."""
    return resonant_snr(structure, exciter, noise_scale) >= 10.0


def survey_grid(step_hz: float = 0.05, f_lo: float = F_LO, f_hi: float = F_HI) -> np.ndarray:
    """Coarse uniform grid ``f_lo:step:f_hi``."""
    return np.round(np.arange(f_lo, f_hi + 1e-9, step_hz), 6)


def zoom_grid(centres_hz, dampings, f_lo: float = F_LO, f_hi: float = F_HI,
              n: int = 21, half_widths: float = 4.0, min_half_width_hz: float = 0.004
              ) -> np.ndarray:
    """Points around each ``(f, zeta)``: ``n`` over +-``half_widths`` half-power
    half-widths ``zeta f`` (at least ``min_half_width_hz``), denser at the centre."""
    pts = []
    u = np.linspace(-1, 1, n)
    u = np.sign(u) * np.abs(u) ** 1.5
    for f, z in zip(centres_hz, dampings, strict=True):
        hw = max(half_widths * z * f, min_half_width_hz)
        pts.append(f + hw * u)
    if not pts:
        return np.zeros(0)
    g = np.concatenate(pts)
    return g[(g >= f_lo) & (g <= f_hi)]


def peak_frequencies(f_hz: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Local maxima of ``|H|`` on any channel and of the summed power (a survey's peaks)."""
    from scipy.signal import find_peaks

    out = []
    for row in [*np.abs(h), np.sqrt(np.sum(np.abs(h) ** 2, axis=0))]:
        lr = np.log(np.maximum(row, 1e-300))
        idx, _ = find_peaks(lr, prominence=0.05 * (np.max(lr) - np.min(lr)))
        out.extend(f_hz[idx])
    return np.unique(np.round(out, 6))


def zoomed_survey(structure: Structure, rng: np.random.Generator, identify_fn,
                  step_hz: float = 0.05, passes: int = 2, exciter: Exciter | None = None,
                  noise_scale: float = 1.0, rel_error: float = 0.0
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, object]:
    """Coarse survey, then ``passes`` zooms where the last fit puts modes or leaves
    response unexplained, and around every coarse peak; truth is not used.

    ``identify_fn(f, h, sigma)`` returns a :class:`hydromodal.analysis.modal.ModalFit`.
    Returns ``(f, h, sigma, fit)`` of the final pass.
    """
    f = survey_grid(step_hz)
    h, sig = synthetic_survey(structure, f, rng, exciter, noise_scale, rel_error)
    peaks = peak_frequencies(f, h)
    fit = identify_fn(f, h, sig)
    extra = zoom_grid(peaks, [0.0] * len(peaks), n=13, min_half_width_hz=0.03)
    for _ in range(passes):
        cent = [m.frequency_hz for m in fit.modes] + [u.f_center_hz for u in fit.unexplained]
        damp = [m.damping_ratio for m in fit.modes] + [0.003] * len(fit.unexplained)
        new = np.concatenate([extra, zoom_grid(cent, damp)])
        extra = np.zeros(0)
        new = new[np.min(np.abs(new[:, None] - f[None, :]), axis=1) > 2e-4] if f.size else new
        new = np.unique(np.round(new, 6))
        if new.size:
            hn, sn = synthetic_survey(structure, new, rng, exciter, noise_scale, rel_error)
            f = np.concatenate([f, new])
            h = np.concatenate([h, hn], axis=1)
            sig = np.concatenate([sig, sn], axis=1)
            o = np.argsort(f)
            f, h, sig = f[o], h[:, o], sig[:, o]
        fit = identify_fn(f, h, sig)
    return f, h, sig, fit


# ---- several exciters (issue 22) ---------------------------------------------------------
def mimo_accelerance(structure: Structure, exciter_points, f_hz: np.ndarray) -> np.ndarray:
    """``(S, N, F)`` true accelerance, sensor acceleration over the force at each of the
    ``N`` exciter points, from the modes (the formula of
    :meth:`~hydromodal.plant.structure.Structure.accelerance` for every column):

        ``H_si(w) = sum_r -w^2 phi_s,r phi_i,r / (m_r (w_r^2 - w^2 + 2 j zeta_r w_r w))``

    An exciter point is the structure's ``exciter_point`` or any point its shapes name
    (an ``unmeasured_points`` entry, until the structure file has several exciter
    points)."""
    pts = list(exciter_points)
    w = 2 * math.pi * np.asarray(f_hz, float)
    h = np.zeros((len(structure.sensors), len(pts), w.size), complex)
    for m in structure.modes:
        missing = [p for p in pts if p not in m.shape]
        if missing:
            raise ValueError(f"mode {m.name!r} has no shape value at {missing[0]!r}")
        wr = 2 * math.pi * m.frequency_hz
        rec = -(w**2) / (m.modal_mass_kg * (wr**2 - w**2 + 2j * m.damping_ratio * wr * w))
        phi_s = np.array([m.shape[s.name] for s in structure.sensors])
        phi_i = np.array([m.shape[p] for p in pts])
        h += np.outer(phi_s, phi_i)[:, :, None] * rec[None, None, :]
    return h


@dataclass(frozen=True)
class SymmetricCase:
    """A seeded symmetric structure with a repeated or close pair and two exciters."""

    structure: Structure  #: exciter points ``X`` and ``X2`` (``[[exciter]]``: both driven)
    exciter_points: tuple[str, ...]  #: ("X", "X2")
    pair: tuple[int, int]  #: indices of the pair's modes in ``structure.modes``
    kind: str  #: "repeated" (equal frequencies) or "split" (0.1 % apart)


#: relative frequency split of the "split" pair
PAIR_SPLIT = 0.001
#: the kinds of pair :func:`symmetric_structure` makes
PAIR_KINDS = ("repeated", "split", "degenerate")


def symmetric_structure(seed: int, kind: str | None = None) -> SymmetricCase:
    """A square plate-like deck with a repeated (or 0.1 %-split) pair of modes.

    Deterministic for a seed (``default_rng([seed, 22])``; not the stream of
    :func:`random_structure`).  A unit square deck, sensors (6-12) and two exciter points
    at random places.  The pair is the degenerate ``(m, n)`` / ``(n, m)`` plate pair
    (``sin(m pi x) sin(n pi y)`` and its mirror, ``m != n``), rotated within its plane
    so that the two shapes are exactly orthogonal at the sensors (any combination of a
    degenerate pair is a mode; this one has MAC 0).  ``kind`` (default: ``"repeated"`` for
    an even seed, ``"split"`` for an odd one): equal frequencies, the damping ratios
    5-15 % apart (equal poles would make the pair's basis arbitrary: docs/model-notes.md
    §42), or frequencies :data:`PAIR_SPLIT` apart with damping ratios within +-20 %, or
    (``"degenerate"``, only on request) equal frequencies and damping: a two-dimensional
    eigenspace, scored by subspace.  Besides the pair 1-3 other modes (``m = n`` or
    another pair's single member), at least 3 half-power bandwidths from every other
    mode; frequencies 1.5-9 Hz, damping 0.5-2 % (log-uniform; the pair's second mode up
    to 3 %), modal masses 10-300 t, sensor noise 1e-5-1e-4 (m/s^2)/sqrt(Hz).  The
    exciter points are redrawn (up to 500 times) until the pair's 2 x 2 participation
    matrix has a condition number below 4 and every mode reaches 0.3
    of its largest entry at one exciter point: two exciters can separate the pair.
    """
    rng = np.random.default_rng([seed, 22])
    kind = kind or ("repeated" if seed % 2 == 0 else "split")
    if kind not in PAIR_KINDS:
        raise ValueError(f"kind = {kind!r} must be one of {', '.join(PAIR_KINDS)}")
    n_sens = int(rng.integers(6, 13))
    n_other = int(rng.integers(1, 4))
    sens = rng.uniform(0.05, 0.95, (n_sens, 2))
    pm, pn = [(1, 2), (1, 3), (2, 3)][int(rng.integers(0, 3))]
    singles = [(1, 1), (2, 2), (3, 3), (1, 4), (4, 1), (2, 4)]
    others = [singles[i] for i in rng.choice(len(singles), n_other, replace=False)]

    def plate(mn, xy):
        return np.sin(mn[0] * math.pi * xy[:, 0]) * np.sin(mn[1] * math.pi * xy[:, 1])

    for _ in range(500):
        exc = rng.uniform(0.05, 0.95, (2, 2))
        pts = np.vstack([exc, sens])  # X, X2, sensors
        pa, pb = plate((pm, pn), pts), plate((pn, pm), pts)
        g = np.array([[pa[2:] @ pa[2:], pa[2:] @ pb[2:]], [pb[2:] @ pa[2:], pb[2:] @ pb[2:]]])
        q = np.linalg.eigh(g)[1]
        pair = np.column_stack([pa, pb]) @ q  # orthogonal at the sensors
        shapes = [pair[:, 0], pair[:, 1]] + [plate(mn, pts) for mn in others]
        shapes = [v / np.max(np.abs(v)) for v in shapes]
        part = np.array([[v[0], v[1]] for v in shapes[:2]])
        ok = np.linalg.cond(part) < 4 and all(
            max(abs(v[0]), abs(v[1])) >= 0.3 for v in shapes)
        if ok:
            break
    else:
        raise RuntimeError(f"seed {seed}: no exciter points separate the pair")
    z_pair = math.exp(rng.uniform(math.log(0.005), math.log(0.02)))
    f_pair = float(rng.uniform(2.5, 7.0))
    if kind == "repeated":
        f2, z2 = f_pair, z_pair * float(rng.uniform(1.05, 1.15))
    elif kind == "degenerate":
        f2, z2 = f_pair, z_pair
    else:
        f2, z2 = f_pair * (1 + PAIR_SPLIT), z_pair * float(rng.uniform(0.8, 1.25))
    freqs, zetas = [f_pair, f2], [z_pair, z2]
    for _ in range(n_other):
        z = math.exp(rng.uniform(math.log(0.005), math.log(0.02)))
        for _ in range(1000):
            fo = math.exp(rng.uniform(math.log(1.5), math.log(9.0)))
            if all(abs(fo - fx) >= 3 * (z + zx) * max(fo, fx)
                   for fx, zx in zip(freqs, zetas, strict=True)):
                break
        else:
            raise RuntimeError(f"symmetric_structure({seed}): no frequency 3 half-power "
                               "bandwidths from the others in 1000 draws")
        freqs.append(fo)
        zetas.append(z)
    masses = np.exp(rng.uniform(math.log(1e4), math.log(3e5), len(freqs)))
    names = [f"S{k + 1}" for k in range(n_sens)]
    modes = []
    for r, v in enumerate(shapes):
        nm = "pair a" if r == 0 else "pair b" if r == 1 else f"mode {r - 1}"
        modes.append(StructureMode(nm, float(freqs[r]), float(zetas[r]), float(masses[r]),
                                   {"X": float(v[0]), "X2": float(v[1]),
                                    **{s: float(v[2 + k]) for k, s in enumerate(names)}}))
    order = np.argsort([m.frequency_hz for m in modes], kind="stable")
    modes = [modes[i] for i in order]
    pair_idx = (int(np.nonzero(order == 0)[0][0]), int(np.nonzero(order == 1)[0][0]))
    noise = np.exp(rng.uniform(math.log(1e-5), math.log(1e-4), n_sens))
    sensors = tuple(Sensor(nm, float(noise[k]), 100.0) for k, nm in enumerate(names))
    st = Structure(f"symmetric-{seed}", "X", tuple(modes), sensors,
                   extra_exciters=(ExciterPoint("X2"),))
    return SymmetricCase(st, ("X", "X2"), pair_idx, kind)


def synthetic_mimo_survey(structure: Structure, exciter_points, f_hz: np.ndarray,
                          rng: np.random.Generator, exciter: Exciter | None = None,
                          noise_scale: float = 1.0, rel_error: float = 0.0
                          ) -> tuple[np.ndarray, np.ndarray]:
    """Noisy FRF matrix ``(S, N, F)`` and its std ``(S, N, F)``: the true accelerance
    (:func:`mimo_accelerance`) plus complex Gaussian noise of the std of one stepped-sine
    survey point per column (:func:`noise_std`: each exciter at the 450 kg preset's
    envelope, the sensors' noise density) times ``noise_scale``, and an independent error
    of std ``rel_error |H|`` per point (as :func:`synthetic_survey`), both in the std."""
    f = np.asarray(f_hz, float)
    h = mimo_accelerance(structure, exciter_points, f)
    sig = np.hypot(noise_scale * noise_std(structure, f, exciter)[:, None, :],
                   rel_error * np.abs(h))
    n = (rng.standard_normal(h.shape) + 1j * rng.standard_normal(h.shape)) / math.sqrt(2)
    return h + sig * n, np.array(sig)
