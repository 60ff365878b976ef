"""Linear servo-hydraulic model: state space eq. 1.25-1.32, transfer functions eq. 1.36-1.41.

State ``z = [Xc_dot, Xc, Pl, Q_NL_dot, Q_NL]`` and inputs ``u = [Ps, I, Qr]`` exactly as
in thesis §1.3.2.  The matrices are returned as :class:`control.StateSpace` objects so
that poles, margins and Bode data come from python-control.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from hydromodal.config import RigConfig

if TYPE_CHECKING:  # python-control imports matplotlib.pyplot: only where a model is built
    import control as ct

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class Coefficients:
    """Lumped coefficients of eq. 1.13, 1.16 and 1.32 (thesis notation)."""

    m_total: float  #: M° = Ml + Mc
    a_h1: float  #: A°_H1 = (A1 + A2) / 2
    a_h2: float  #: A°_H2 = (A1 - A2) / 2
    c_hat: float  #: Ĉ (eq. 1.4)
    c_1: float  #: C°_1 (eq. 1.13)
    c_2: float  #: C°_2 (eq. 1.13)
    c_h: float  #: C°_H = C°_1 + 3 Qr / (2 Ps0) (eq. 1.32)
    beta2_v0: float  #: 2 beta / V0
    k_sv: float  #: K_SV = Qr / Isat (eq. 1.18) x servovalve.flow_gain_scale
    omega_sv: float  #: rad/s
    delta_sv: float


def coefficients(cfg: RigConfig) -> Coefficients:
    """Coefficients of the model for a configuration (eq. 1.4, 1.13, 1.16, 1.32)."""
    a, h, sv = cfg.actuator, cfg.hydraulics, cfg.servovalve
    cil, cel = h.internal_leakage_m5_n_s, h.external_leakage_m5_n_s
    c_hat = cil + cel if a.double_rod else cil
    c_1 = (cel + c_hat + 3.0 * cil) / 4.0
    c_2 = (cil + cel - c_hat) / 4.0
    ps0 = h.supply_pressure_pa - h.return_pressure_pa
    return Coefficients(
        m_total=cfg.load.mass_kg + a.piston_mass_kg,
        a_h1=0.5 * (a.area_1_m2 + a.area_2_m2),
        a_h2=0.5 * (a.area_1_m2 - a.area_2_m2),
        c_hat=c_hat,
        c_1=c_1,
        c_2=c_2,
        c_h=c_1 + 3.0 * sv.rated_flow_m3_s / (2.0 * ps0),
        beta2_v0=2.0 * h.bulk_modulus_pa / a.chamber_volume_m3,
        k_sv=cfg.ksv_m3_s_a * sv.flow_gain_scale,  # measured loop gain (model-notes §7)
        omega_sv=TWO_PI * sv.natural_frequency_hz,
        delta_sv=sv.damping_ratio,
    )


def load_stiffness(cfg: RigConfig) -> float:
    """K_l of eq. 1.14 plus the piston's own stiffness (§4.1) [N/m]."""
    return cfg.load.stiffness_n_m + cfg.actuator.piston_stiffness_n_m


def load_damping(cfg: RigConfig) -> float:
    """C_l of eq. 1.14 plus the piston's own damping (§4.1) [N s/m]."""
    return cfg.load.damping_n_s_m + cfg.actuator.piston_damping_n_s_m


def matrices(cfg: RigConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """State-space matrices ``(A, B, C, D)`` of §1.3.2 with three inputs ``[Ps, I, Qr]``.

    The thesis prints ``B`` with the ``Ps`` and ``I`` columns only.  ``Qr`` enters the
    linearised valve law eq. 1.24 and the gain eq. 1.18 bilinearly; its column is the
    Jacobian at the linearisation point eq. 1.23 (``Pl = 2 Ps0 / 3``, ``Q_NL = Qr``,
    hence ``I = Isat``): ``-(2 beta / V0) * 3 Pl / (2 Ps0) = -(2 beta / V0)`` in the
    pressure row and ``omega_sv**2 * I / Isat = omega_sv**2`` in the valve row.
    """
    k = coefficients(cfg)
    cl, kl = load_damping(cfg), load_stiffness(cfg)
    m, w, d = k.m_total, k.omega_sv, k.delta_sv
    a = np.array(
        [
            [-cl / m, -kl / m, k.a_h1 / m, 0.0, 0.0],  # eq. 1.27
            [1.0, 0.0, 0.0, 0.0, 0.0],  # eq. 1.28
            [-k.a_h1 * k.beta2_v0, 0.0, -k.c_h * k.beta2_v0, 0.0, k.beta2_v0],  # eq. 1.29
            [0.0, 0.0, 0.0, -2.0 * d * w, -(w**2)],  # eq. 1.30
            [0.0, 0.0, 0.0, 1.0, 0.0],  # eq. 1.31
        ]
    )
    b = np.array(
        [
            [k.a_h2 / m, 0.0, 0.0],
            [0.0, 0.0, 0.0],
            [k.beta2_v0 * k.c_2, 0.0, -k.beta2_v0],
            [0.0, w**2 * k.k_sv, w**2],
            [0.0, 0.0, 0.0],
        ]
    )
    c = np.array([[0.0, 1.0, 0.0, 0.0, 0.0]])
    dmat = np.zeros((1, 3))
    return a, b, c, dmat


def state_space(cfg: RigConfig) -> ct.StateSpace:
    """The linear model as a python-control object, inputs ``Ps, I, Qr``, output ``Xc``."""
    import control as ct

    a, b, c, d = matrices(cfg)
    return ct.ss(
        a,
        b,
        c,
        d,
        inputs=["Ps", "I", "Qr"],
        outputs=["Xc"],
        states=["Xc_dot", "Xc", "Pl", "QNL_dot", "QNL"],
        name="servo_hydraulic",
    )


def transfer_functions(cfg: RigConfig) -> dict[str, ct.TransferFunction]:
    """``G11 = Xc/Ps``, ``G12 = Xc/I``, ``G13 = Xc/Qr`` (eq. 1.36-1.37)."""
    import control as ct

    sys = state_space(cfg)
    out = {}
    for j, name in enumerate(("G11", "G12", "G13")):
        g = ct.ss2tf(sys[0, j])
        num = np.atleast_1d(np.squeeze(g.num[0][0]))
        # Drop numerically-zero leading coefficients so that G11 = 0 prints as 0.
        scale = max(np.max(np.abs(num)), 1e-300)
        num = np.where(np.abs(num) < 1e-12 * scale, 0.0, num)
        if not np.any(num):
            num = np.array([0.0])
        out[name] = ct.tf(num, g.den[0][0], name=name)
    return out


def g12_eq_1_41(cfg: RigConfig) -> ct.TransferFunction:
    """Closed form of ``G12`` from eq. 1.41 (no load stiffness or damping)."""
    import control as ct

    k = coefficients(cfg)
    wh, dh = omega_h(cfg), delta_h(cfg)
    ws, ds = k.omega_sv, k.delta_sv
    num = [k.k_sv / k.a_h1]
    hyd = [1 / wh**2, 2 * dh / wh, 1.0]
    valve = [1 / ws**2, 2 * ds / ws, 1.0]
    den = np.polymul([1.0, 0.0], np.polymul(hyd, valve))
    return ct.tf(num, den, name="G12_eq1_41")


def omega_h(cfg: RigConfig) -> float:
    """Hydraulic natural frequency ``sqrt(2 A_H1^2 beta / (M V0))`` [rad/s], eq. 1.40."""
    k = coefficients(cfg)
    return math.sqrt(k.a_h1**2 * k.beta2_v0 / k.m_total)


def delta_h(cfg: RigConfig, at_null: bool = False) -> float:
    """Hydraulic damping ratio of eq. 1.40 (consistent with the state matrix eq. 1.32).

    ``at_null``: with the leakage coefficient C°_1 alone in place of C°_H — the
    non-linear flow law (eq. 1.54) linearised at the valve's null, where its
    flow-pressure slope vanishes: the damping the twin has for small motions, which is
    what the thesis's loaded-case tables reflect (ζ_h ≈ 1.1 at 450 kg; docs/model-notes.md
    §2a), where eq. 1.32's slope 3Q_r/(2P_s0) belongs to a working point far from null.
    """
    k = coefficients(cfg)
    beta = cfg.hydraulics.bulk_modulus_pa
    v0 = cfg.actuator.chamber_volume_m3
    cl = load_damping(cfg)
    c = k.c_1 if at_null else k.c_h
    return c / k.a_h1 * math.sqrt(k.m_total * beta / (2.0 * v0)) + cl / (
        2.0 * k.a_h1
    ) * math.sqrt(v0 / (2.0 * beta * k.m_total))


@dataclass(frozen=True)
class PoleSummary:
    """Pole magnitudes and limits of Tables 2.4 and 2.5 for one configuration."""

    poles: np.ndarray  #: all five poles [rad/s]
    hydraulic_poles: np.ndarray  #: the actuator/load poles (zero pole included)
    valve_poles: np.ndarray
    omega_h: float  #: rad/s
    delta_h: float  #: eq. 1.40 with eq. 1.32's slope (the thesis's Table 2.4)
    delta_h_null: float  #: the same at the valve's null (leakage only; the twin near rest)
    omega_h1: float  #: smaller non-zero hydraulic pole magnitude [rad/s]
    omega_h2: float  #: larger non-zero hydraulic pole magnitude [rad/s]
    omega_sv1: float
    omega_sv2: float
    td_limit_sv: float  #: 1 / omega_sv [s], Table 2.5
    td_limit_h1: float  #: 1 / omega_h1 [s], Table 2.5
    stability: str


def stability_class(poles: np.ndarray, rtol: float = 1e-9) -> str:
    """Stability class of §1.3.6: ``"stable"``, ``"marginal"`` or ``"unstable"``.

    The thesis writes the sign of the real part the wrong way round (``sigma_k > 0`` for
    stable); the usual convention is used: stable when every pole has a negative real
    part, marginal when simple poles lie on the imaginary axis and none to its right,
    unstable otherwise (a right-half-plane pole or a repeated pole on the axis).
    """
    poles = np.asarray(poles, dtype=complex)
    scale = max(float(np.max(np.abs(poles))), 1.0)
    tol = rtol * scale
    if np.any(poles.real > tol):
        return "unstable"
    axis = poles[np.abs(poles.real) <= tol]
    if axis.size == 0:
        return "stable"
    for i, p in enumerate(axis):
        if np.any(np.abs(np.delete(axis, i) - p) <= 1e3 * tol):
            return "unstable"
    return "marginal"


def pole_summary(cfg: RigConfig) -> PoleSummary:
    """Poles of the state matrix and the magnitudes reported in Tables 2.4-2.5.

    The state matrix is block-triangular, so the hydraulic poles are the eigenvalues
    of its upper 3x3 block and the servovalve poles those of its lower 2x2 block.
    """
    a, _, _, _ = matrices(cfg)
    hyd = np.linalg.eigvals(a[:3, :3])
    val = np.linalg.eigvals(a[3:, 3:])
    poles = np.concatenate([hyd, val])
    scale = max(float(np.max(np.abs(poles))), 1.0)
    nonzero = np.sort(np.abs(hyd[np.abs(hyd) > 1e-9 * scale]))
    if nonzero.size == 0:
        wh1 = wh2 = math.nan
    else:
        wh1, wh2 = float(nonzero[0]), float(nonzero[-1])
    vmag = np.sort(np.abs(val))
    return PoleSummary(
        poles=poles,
        hydraulic_poles=hyd,
        valve_poles=val,
        omega_h=omega_h(cfg),
        delta_h=delta_h(cfg),
        delta_h_null=delta_h(cfg, at_null=True),
        omega_h1=wh1,
        omega_h2=wh2,
        omega_sv1=float(vmag[0]),
        omega_sv2=float(vmag[1]),
        td_limit_sv=1.0 / float(vmag[0]),
        td_limit_h1=1.0 / wh1 if wh1 == wh1 else math.nan,
        stability=stability_class(poles),
    )


def velocity_gain(cfg: RigConfig) -> float:
    """Steady velocity per valve current ``K_SV / A_H1`` [m/s/A] (the integrator of G12)."""
    k = coefficients(cfg)
    return k.k_sv / k.a_h1


def loop_gain(cfg: RigConfig, kp: float) -> float:
    """Low-frequency loop gain ``Kp Kw Ksa K_SV / A_H1`` [1/s] of eq. 2.20 with P action.

    With P-only control the closed loop is, below the hydraulic and valve poles, a first
    order lag of time constant ``1 / loop_gain``.
    """
    return kp * cfg.kw_v_m * cfg.ksa_a_v * velocity_gain(cfg)


def open_loop_pd(cfg: RigConfig, kp: float, td: float = 0.0) -> ct.TransferFunction:
    """Open-loop ``OL_cs(s) = Kw Ksa Kp (1 + Td s) G12(s)`` (eq. 2.20, filter excluded)."""
    import control as ct

    g12 = transfer_functions(cfg)["G12"]
    return ct.tf([kp * td * cfg.kw_v_m * cfg.ksa_a_v, kp * cfg.kw_v_m * cfg.ksa_a_v], [1.0]) * g12
