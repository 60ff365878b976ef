"""The sampled linear loop: the tick's PID and filter around the ZOH linear plant.

One description of the controlled system as python-control objects, used wherever the
linear model predicts the loop: the pre-flight's stability check and ultimate gain
(before motion), the tuning's K_u, and the controlled-system FRF of §4.2.

Volts in and out, as the tick (§2.3.1): the reference and the feedback reach the PID
through the transducer sensitivity ``K_w`` (eq. 2.10), its command reaches the valve
through the amplifier ``K_sa`` (eq. 2.11); the feedback passes the acquisition low-pass.
With ``C_e`` the part of the PID acting on the error and ``C_m`` the derivative acting on
the measurement (``controller.derivative_on = "measurement"``; zero otherwise):

    X/R = K_w K_sa G C_e / (1 + K_w K_sa G F (C_e + C_m))
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control as ct
import numpy as np

from hydromodal.config import RigConfig


def pid_tf(rate_hz: float, kp: float, ti: float, td: float,
           n: float) -> tuple[ct.TransferFunction, ct.TransferFunction]:
    """``(P + I, D)`` of ``control/pid.py`` as discrete transfer functions.

    Proportional ``Kp``; integral by forward Euler ``Kp h / Ti / (z - 1)`` (none for
    ``Ti = inf``); derivative through the first-order filter of time constant ``Td / N``
    by backward difference, ``Kp Td / (Tf + h) (z - 1) / (z - a)``, ``a = Tf / (Tf + h)``.
    """
    h = 1.0 / rate_hz
    z = ct.tf([1, 0], [1], h)
    pi = ct.tf([kp], [1], h)
    if math.isfinite(ti):
        pi = pi + kp * h / ti / (z - 1)
    d = ct.tf([0.0], [1], h)
    if td > 0:
        tf_ = td / n
        d = kp * td / (tf_ + h) * (z - 1) / (z - tf_ / (tf_ + h))
    return pi, d


_CACHE: dict[str, tuple[ct.TransferFunction, ct.TransferFunction]] = {}


def _plant_and_filter(cfg: RigConfig) -> tuple[ct.TransferFunction, ct.TransferFunction]:
    """``(K_w K_sa G12 (ZOH), F)`` of ``cfg``, cached on everything but the gains."""
    key = _plant_key(cfg)
    if key not in _CACHE:
        if len(_CACHE) > 64:
            _CACHE.clear()
        _CACHE[key] = _make_plant_and_filter(cfg)
    return _CACHE[key]


def _make_plant_and_filter(cfg: RigConfig):
    from hydromodal.control.acquisition import lowpass_coefficients
    from hydromodal.plant.linear import transfer_functions

    rate_hz = cfg.controller.rate_hz
    h = 1.0 / rate_hz
    g = cfg.kw_v_m * cfg.ksa_a_v * ct.c2d(transfer_functions(cfg)["G12"], h, "zoh")
    c = lowpass_coefficients(cfg.transducer.filter_cutoff_hz, rate_hz,
                             cfg.transducer.filter_order)
    f = ct.tf(list(c[:3]), [1.0, c[3], c[4]], h)
    return g, f


def _plant_key(cfg: RigConfig) -> str:
    # the gains do not change the plant: leave them out of the cache key
    d = cfg.to_dict()
    d["controller"] = {k: v for k, v in d["controller"].items()
                       if k not in ("kp", "ti_s", "td_s", "derivative_on")}
    return repr(d)


@dataclass(frozen=True)
class SampledLoop:
    """The loop of one gain set (discrete, volts; see the module docstring)."""

    plant: ct.TransferFunction  #: K_w K_sa G12 sampled with a zero-order hold
    feedback_filter: ct.TransferFunction  #: F, the acquisition low-pass
    pid_error: ct.TransferFunction  #: C_e
    pid_measurement: ct.TransferFunction  #: C_m

    @property
    def open_loop(self) -> ct.TransferFunction:
        """``(C_e + C_m) G F``: the loop whose margins decide stability."""
        return (self.pid_error + self.pid_measurement) * self.plant * self.feedback_filter

    @property
    def closed_loop(self) -> ct.StateSpace:
        """The controlled system ``X/R`` (position over reference), in state space.

        ``feedback(G, (C_e + C_m) F) C_e``: the interconnection in state space, because
        the product of the transfer functions' polynomials loses the poles clustered near
        ``z = 1`` to round-off (and ``minreal`` at its default tolerance cancels wrong
        pairs).
        """
        c_all = ct.ss(self.pid_error + self.pid_measurement)
        return ct.feedback(ct.ss(self.plant), c_all * ct.ss(self.feedback_filter)) * \
            ct.ss(self.pid_error)

    def characteristic(self) -> np.ndarray:
        """Coefficients of the closed loop's characteristic polynomial (positive powers)."""
        gf = self.plant * self.feedback_filter
        ng, dg = (np.atleast_1d(np.squeeze(v)) for v in ct.tfdata(gf))
        c = self.pid_error + self.pid_measurement
        nc, dc = (np.atleast_1d(np.squeeze(v)) for v in ct.tfdata(c))
        return np.polyadd(np.polymul(dc, dg), np.polymul(nc, ng))


def sampled_loop(cfg: RigConfig, kp: float | None = None, ti: float | None = None,
                 td: float | None = None) -> SampledLoop:
    """The sampled loop of ``cfg`` with its gains or the given ones."""
    c = cfg.controller
    kp = c.kp if kp is None else kp
    ti = c.ti_s if ti is None else ti
    td = c.td_s if td is None else td
    g, f = _plant_and_filter(cfg)
    pi, d = pid_tf(c.rate_hz, kp, ti, td, c.derivative_filter_n)
    zero = ct.tf([0.0], [1], 1.0 / c.rate_hz)
    if c.derivative_on == "measurement":
        return SampledLoop(g, f, pi, d)
    return SampledLoop(g, f, pi + d, zero)
