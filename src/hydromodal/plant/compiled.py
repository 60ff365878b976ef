"""Compiled time-domain plant: linear (eq. 1.27-1.31) and non-linear (eq. 1.52-1.56).

The two models differ only in the valve flow law, so one right-hand side serves both:

* linear: ``Q_L = Q_NL - C°_H Pl`` with the linearised slope of eq. 1.24 inside C°_H;
* non-linear: ``Q_L = Q_NL sqrt((Ps - sgn(Q_NL) Pl) / Ps) - C°_1 Pl`` — the square-root
  law of eq. 1.20/1.54 applied per flow direction, leakage C°_1 only (the linearised
  slope in C°_H is what the square root replaces; docs/model-notes.md).

The structure the exciter stands on is an option of the same plant (modal coupling,
:func:`_deriv`); with no modes it is the exciter alone.  Saturations of eq. 2.13-2.15
(end stops, ``|Pl| <= Ps``, ``|I| <= Isat``) are applied by :func:`plant_step`.
Parameters live in a flat float array (indices ``P_*``) so that the functions compile
with numba and run allocation-free.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from hydromodal.config import RigConfig
from hydromodal.plant.linear import coefficients, load_damping, load_stiffness

# ---- parameter layout ------------------------------------------------------------
P_M = 0  # M° [kg]
P_CL = 1  # load damping [N s/m]
P_KL = 2  # load stiffness [N/m]
P_AH1 = 3
P_AH2 = 4
P_B2V0 = 5  # 2 beta / V0
P_C1 = 6
P_CH = 7
P_C2 = 8
P_PS = 9  # supply minus return pressure [Pa]
P_KSV = 10
P_WSV = 11  # rad/s
P_DSV = 12
P_ISAT = 13
P_XMIN = 14
P_XMAX = 15
P_NONLIN = 16  # 1.0 non-linear flow law, 0.0 linear
P_OIL = 17  # 1.0 manifold open (oil supplied), 0.0 closed
P_STUCK = 18  # 1.0 servovalve spool stuck (fault): Q_NL frozen
P_IBIAS = 19  # servovalve null bias [A] (the current the spool adds to the command)
N_PLANT_PARAMS = 20

# ---- state layout (eq. 1.25 state vector) ----------------------------------------
Z_V, Z_X, Z_PL, Z_DQ, Z_Q = 0, 1, 2, 3, 4
N_PLANT_STATES = 5

MODELS = ("linear", "nonlinear")


def substeps(cfg: RigConfig, rho_h_max: float = 1.5) -> int:
    """RK4 sub-steps per controller tick: the configured count, or the automatic one.

    Automatic: the smallest ``n`` with ``(dt / n) * max|pole| <= rho_h_max`` where the
    poles are those of the linear model (the fastest is the upper hydraulic pole).
    RK4's stability interval on the negative real axis is 2.785, so 1.5 keeps a margin;
    ``tests/rig/test_simulate.py`` checks the accuracy against ``solve_ivp``.
    """
    n = cfg.controller.plant_substeps
    if n > 0:
        return n
    from hydromodal.plant.linear import pole_summary

    rho = float(np.max(np.abs(pole_summary(cfg).poles)))
    dt = 1.0 / cfg.controller.rate_hz
    return max(1, math.ceil(dt * rho / rho_h_max))


def plant_params(cfg: RigConfig, model: str = "nonlinear") -> np.ndarray:
    """Flat parameter array for the compiled plant."""
    if model not in MODELS:
        raise ValueError(f"model must be one of {MODELS}, not {model!r}")
    k = coefficients(cfg)
    p = np.zeros(N_PLANT_PARAMS)
    p[P_M] = k.m_total
    p[P_CL] = load_damping(cfg)
    p[P_KL] = load_stiffness(cfg)
    p[P_AH1] = k.a_h1
    p[P_AH2] = k.a_h2
    p[P_B2V0] = k.beta2_v0
    p[P_C1] = k.c_1
    p[P_CH] = k.c_h
    p[P_C2] = k.c_2
    p[P_PS] = cfg.hydraulics.supply_pressure_pa - cfg.hydraulics.return_pressure_pa
    p[P_KSV] = k.k_sv
    p[P_WSV] = k.omega_sv
    p[P_DSV] = k.delta_sv
    p[P_ISAT] = cfg.servovalve.saturation_current_a
    p[P_XMIN] = cfg.stroke_min_m
    p[P_XMAX] = cfg.stroke_max_m
    p[P_NONLIN] = 1.0 if model == "nonlinear" else 0.0
    p[P_OIL] = 1.0
    p[P_IBIAS] = cfg.servovalve.null_bias_a
    return p


@njit(cache=True, inline="always", error_model="numpy")
def chamber_dpl(v, pl, q, p):
    """dPl/dt of eq. 1.29 (linear flow law) or eq. 1.54 (square root per direction)."""
    ps = p[P_PS]
    if p[P_NONLIN] > 0.5:
        if ps > 0.0:
            sgn = 1.0 if q >= 0.0 else -1.0
            arg = (ps - sgn * pl) / ps
            if arg < 0.0:
                arg = 0.0
            flow = q * math.sqrt(arg)
        else:
            flow = 0.0
        leak = p[P_C1] * pl
    else:
        flow = q
        leak = p[P_CH] * pl
    flow *= p[P_OIL]
    return p[P_B2V0] * (-p[P_AH1] * v - leak + flow + ps * p[P_C2])


@njit(cache=True, inline="always", error_model="numpy")
def valve_dynamics(dq, q, current, p):
    """(d2Q_NL/dt2, dQ_NL/dt) of eq. 1.30-1.31 driven by the command plus the valve's
    null bias; a stuck spool (fault) freezes Q_NL."""
    if p[P_STUCK] > 0.5:
        return 0.0, 0.0
    w = p[P_WSV]
    return -2.0 * p[P_DSV] * w * dq - w * w * q + w * w * p[P_KSV] * (current + p[P_IBIAS]), dq


@njit(cache=True, inline="always", error_model="numpy")
def actuator_force(v, x, pl, p):
    """Force on the moving mass: Pl A_H1 + Ps A_H2 - C_l v - K_l x (eq. 1.16, 1.27)."""
    return pl * p[P_AH1] + p[P_PS] * p[P_AH2] - p[P_CL] * v - p[P_KL] * x


@njit(cache=True, inline="always", error_model="numpy")
def saturate(v, x, pl, p):
    """End stops (eq. 2.13, inelastic) and |Pl| <= Ps (eq. 2.14); returns (v, x, pl)."""
    if x > p[P_XMAX]:
        x = p[P_XMAX]
        if v > 0.0:
            v = 0.0
    elif x < p[P_XMIN]:
        x = p[P_XMIN]
        if v < 0.0:
            v = 0.0
    ps = p[P_PS]
    if pl > ps:
        pl = ps
    elif pl < -ps:
        pl = -ps
    return v, x, pl


@njit(cache=True, inline="always", error_model="numpy")
def _deriv(v, x, pl, dq, q, qm, current, p, modal, dqm):
    """Derivatives of the exciter states (returned) and of the modal ones (into ``dqm``).

    The exciter is a reaction-mass shaker on the structure (docs/model-notes.md §18):
    with ``F_a`` the actuator force, each mode ``r`` (rows of ``modal``: ``[omega, zeta,
    modal mass, shape at the mount]``) obeys ``m_r (q_r'' + 2 zeta_r w_r q_r' + w_r^2
    q_r) = -phi_r F_a``, the mount moves with ``y_s'' = sum_r phi_r q_r''`` and the piston,
    measured relative to the cylinder, with ``x'' = F_a / M - y_s''``.  With no modes the
    structure is rigid and this is eq. 1.27-1.31 / 1.52-1.56 as they stand.
    """
    fa = actuator_force(v, x, pl, p)
    ys_acc = 0.0
    for r in range(modal.shape[0]):
        w, zeta, phi = modal[r, 0], modal[r, 1], modal[r, 3]
        qd = qm[2 * r + 1]
        qdd = -phi * fa / modal[r, 2] - 2.0 * zeta * w * qd - w * w * qm[2 * r]
        dqm[2 * r] = qd
        dqm[2 * r + 1] = qdd
        ys_acc += phi * qdd
    ddq, dqq = valve_dynamics(dq, q, current, p)
    return fa / p[P_M] - ys_acc, v, chamber_dpl(v, pl, q, p), ddq, dqq


@njit(cache=True, error_model="numpy")
def rhs(z, current, p, modal, dz):
    """Right-hand side ``dz = f(z, I)`` of the state ``[v, x, Pl, dQ, Q, q_1, q_1', ...]``."""
    a, b, c, d, e = _deriv(z[0], z[1], z[2], z[3], z[4], z[5:], current, p, modal, dz[5:])
    dz[0] = a
    dz[1] = b
    dz[2] = c
    dz[3] = d
    dz[4] = e


@njit(cache=True, error_model="numpy")
def clamp_current(current, p):
    """Torque-motor saturation ``|I| <= Isat`` (eq. 2.15)."""
    isat = p[P_ISAT]
    if current > isat:
        return isat
    if current < -isat:
        return -isat
    return current


def plant_work(n_modes: int) -> np.ndarray:
    """Scratch for :func:`plant_step`: the four RK4 stages, a stage state and the modal
    derivatives at the start of the step (rows), one column per modal state."""
    return np.zeros((6, 2 * n_modes))


#: no structure: the exciter on a rigid foundation
NO_MODES = np.zeros((0, 4))


@njit(cache=True, error_model="numpy")
def plant_step(z, p, modal, current, dt, nsub, work):
    """Advance the plant by ``dt`` with ``nsub`` classical RK4 sub-steps, input held.

    ``z`` is ``[v, x, Pl, dQ, Q]`` followed by ``(q_r, q_r')`` per row of ``modal``
    (:data:`NO_MODES`: none).  The exciter's states are kept in scalars, so with no modes
    the step costs what the plain exciter costs.  After every sub-step the saturations
    of eq. 2.13-2.14 are applied: at an end stop the piston stops (inelastic contact) and
    ``|Pl| <= Ps``.  Returns the piston's acceleration at the start of the step (the
    first RK4 stage, eq. 1.27 / 1.52); ``work[5]`` then holds the modal derivatives there.
    """
    i = clamp_current(current, p)
    h = dt / nsub
    v, x, pl, dq, q = z[0], z[1], z[2], z[3], z[4]
    qm = z[5:]
    nm = qm.size
    k1, k2, k3, k4, tmp = work[0], work[1], work[2], work[3], work[4]
    acc0 = 0.0
    for n in range(nsub):
        a1 = _deriv(v, x, pl, dq, q, qm, i, p, modal, k1)
        if n == 0:
            acc0 = a1[0]
            for j in range(nm):
                work[5, j] = k1[j]
        for j in range(nm):
            tmp[j] = qm[j] + 0.5 * h * k1[j]
        a2 = _deriv(v + 0.5 * h * a1[0], x + 0.5 * h * a1[1], pl + 0.5 * h * a1[2],
                    dq + 0.5 * h * a1[3], q + 0.5 * h * a1[4], tmp, i, p, modal, k2)
        for j in range(nm):
            tmp[j] = qm[j] + 0.5 * h * k2[j]
        a3 = _deriv(v + 0.5 * h * a2[0], x + 0.5 * h * a2[1], pl + 0.5 * h * a2[2],
                    dq + 0.5 * h * a2[3], q + 0.5 * h * a2[4], tmp, i, p, modal, k3)
        for j in range(nm):
            tmp[j] = qm[j] + h * k3[j]
        a4 = _deriv(v + h * a3[0], x + h * a3[1], pl + h * a3[2], dq + h * a3[3],
                    q + h * a3[4], tmp, i, p, modal, k4)
        s = h / 6.0
        v += s * (a1[0] + 2.0 * a2[0] + 2.0 * a3[0] + a4[0])
        x += s * (a1[1] + 2.0 * a2[1] + 2.0 * a3[1] + a4[1])
        pl += s * (a1[2] + 2.0 * a2[2] + 2.0 * a3[2] + a4[2])
        dq += s * (a1[3] + 2.0 * a2[3] + 2.0 * a3[3] + a4[3])
        q += s * (a1[4] + 2.0 * a2[4] + 2.0 * a3[4] + a4[4])
        for j in range(nm):
            qm[j] += s * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
        v, x, pl = saturate(v, x, pl, p)
    z[0] = v
    z[1] = x
    z[2] = pl
    z[3] = dq
    z[4] = q
    return acc0


# ---- the structure in field conditions (issue 19, docs/model-notes.md §34) -------------
#: per-mode field terms (rows of ``nl``): cubic stiffness gamma [1/m^2], velocity damping
#: beta [s/m]
NL_GAMMA, NL_BETA = 0, 1
#: floor of the softening stiffness factor (as plant.field.STIFFNESS_FLOOR)
K_FLOOR = 0.25


@njit(cache=True, inline="always", error_model="numpy")
def _deriv_field(v, x, pl, dq, q, qm, current, p, modal, nl, cpl, gfix, fam, jf, dqm):
    """:func:`_deriv` with the field conditions of the structure.

    Modal equations ``(D + m_f phi phi^T) q'' = -phi F_a + f_amb - C q' - K(q) q`` with
    ``D = diag(m_r)``; ``C = diag(2 zeta_r w_r m_r (1 + beta_r |q_r'|)) + C_off``;
    ``K(q)_r = m_r w_r^2 max(1 + gamma_r q_r^2, 0.25)``; ``fam[jf]`` the ambient modal
    forces [N] of this tick.  ``cpl`` rows ``[r, s, C_rs / m_r]`` are the off-diagonal
    damping terms (both directions of a pair).  The fixture mass ``m_f`` at the mount enters by
    Sherman-Morrison with ``gfix = m_f / (1 + m_f sum phi_r^2 / m_r)``:
    ``q'' = y - gfix (phi . y) phi / m`` with ``y = D^-1 rhs``.
    """
    fa = actuator_force(v, x, pl, p)
    nr = modal.shape[0]
    sm = 0.0  # phi . y (the mount's acceleration before the fixture's correction)
    for r in range(nr):
        w = modal[r, 0]
        phi = modal[r, 3]
        qq = qm[2 * r]
        qd = qm[2 * r + 1]
        k = w * w * qq
        g = nl[r, NL_GAMMA]
        if g != 0.0:
            kf = 1.0 + g * qq * qq
            if kf < K_FLOOR:
                kf = K_FLOOR
            k *= kf
        c = 2.0 * modal[r, 1] * w * qd
        b = nl[r, NL_BETA]
        if b != 0.0:
            c *= 1.0 + b * abs(qd)
        y = (fam[jf, r] - phi * fa) / modal[r, 2] - c - k
        dqm[2 * r] = qd
        dqm[2 * r + 1] = y
        sm += phi * y
    for i in range(cpl.shape[0]):
        r = int(cpl[i, 0])
        dy = cpl[i, 2] * qm[2 * int(cpl[i, 1]) + 1]
        dqm[2 * r + 1] -= dy
        sm -= modal[r, 3] * dy
    ys_acc = sm
    if gfix != 0.0:
        gs = gfix * sm
        for r in range(nr):
            corr = gs * modal[r, 3] / modal[r, 2]
            dqm[2 * r + 1] -= corr
            ys_acc -= modal[r, 3] * corr
    ddq, dqq = valve_dynamics(dq, q, current, p)
    return fa / p[P_M] - ys_acc, v, chamber_dpl(v, pl, q, p), ddq, dqq


@njit(cache=True, error_model="numpy")
def rhs_field(z, current, p, modal, nl, cpl, gfix, fam, jf, dz):
    """:func:`rhs` with the field conditions (:func:`_deriv_field`)."""
    a, b, c, d, e = _deriv_field(z[0], z[1], z[2], z[3], z[4], z[5:], current, p, modal,
                                 nl, cpl, gfix, fam, jf, dz[5:])
    dz[0] = a
    dz[1] = b
    dz[2] = c
    dz[3] = d
    dz[4] = e


@njit(cache=True, error_model="numpy")
def plant_step_field(z, p, modal, nl, cpl, gfix, fam, jf, current, dt, nsub, work):
    """:func:`plant_step` with the structure's field conditions (:func:`_deriv_field`);
    the ambient modal forces ``fam[jf]`` ``(R,)`` are held over the step (``fam`` 2-D so
    that the block loop makes no array view per tick)."""
    i = clamp_current(current, p)
    h = dt / nsub
    v, x, pl, dq, q = z[0], z[1], z[2], z[3], z[4]
    qm = z[5:]
    nm = qm.size
    k1, k2, k3, k4, tmp = work[0], work[1], work[2], work[3], work[4]
    acc0 = 0.0
    for n in range(nsub):
        a1 = _deriv_field(v, x, pl, dq, q, qm, i, p, modal, nl, cpl, gfix, fam, jf, k1)
        if n == 0:
            acc0 = a1[0]
            for j in range(nm):
                work[5, j] = k1[j]
        for j in range(nm):
            tmp[j] = qm[j] + 0.5 * h * k1[j]
        a2 = _deriv_field(v + 0.5 * h * a1[0], x + 0.5 * h * a1[1], pl + 0.5 * h * a1[2],
                          dq + 0.5 * h * a1[3], q + 0.5 * h * a1[4], tmp, i, p, modal, nl,
                          cpl, gfix, fam, jf, k2)
        for j in range(nm):
            tmp[j] = qm[j] + 0.5 * h * k2[j]
        a3 = _deriv_field(v + 0.5 * h * a2[0], x + 0.5 * h * a2[1], pl + 0.5 * h * a2[2],
                          dq + 0.5 * h * a2[3], q + 0.5 * h * a2[4], tmp, i, p, modal, nl,
                          cpl, gfix, fam, jf, k3)
        for j in range(nm):
            tmp[j] = qm[j] + h * k3[j]
        a4 = _deriv_field(v + h * a3[0], x + h * a3[1], pl + h * a3[2], dq + h * a3[3],
                          q + h * a3[4], tmp, i, p, modal, nl, cpl, gfix, fam, jf, k4)
        s = h / 6.0
        v += s * (a1[0] + 2.0 * a2[0] + 2.0 * a3[0] + a4[0])
        x += s * (a1[1] + 2.0 * a2[1] + 2.0 * a3[1] + a4[1])
        pl += s * (a1[2] + 2.0 * a2[2] + 2.0 * a3[2] + a4[2])
        dq += s * (a1[3] + 2.0 * a2[3] + 2.0 * a3[3] + a4[3])
        q += s * (a1[4] + 2.0 * a2[4] + 2.0 * a3[4] + a4[4])
        for j in range(nm):
            qm[j] += s * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
        v, x, pl = saturate(v, x, pl, p)
    z[0] = v
    z[1] = x
    z[2] = pl
    z[3] = dq
    z[4] = q
    return acc0


def coupling_pairs(cmat: np.ndarray, modal: np.ndarray) -> np.ndarray:
    """Rows ``[r, s, C_rs / m_r]`` of the non-zero off-diagonal damping ``cmat`` [N s/m]
    (``modal`` rows ``[w, zeta, m, phi]``) for :func:`plant_step_field`."""
    rs = np.argwhere(cmat != 0.0)
    out = np.zeros((len(rs), 3))
    for k, (r, c) in enumerate(rs):
        out[k] = (r, c, cmat[r, c] / modal[r, 2])
    return out


def field_arrays(structure) -> tuple[np.ndarray, np.ndarray, float]:
    """``(nl, cpl, gfix)`` of a structure for :func:`plant_step_field`: per-mode
    ``[gamma, beta]``, the damping-coupling rows (:func:`coupling_pairs`) and the
    fixture term (all empty or zero when it has no field conditions)."""
    from hydromodal.plant.field import coupling_matrix

    md = structure.modal_array()
    nl = np.array([[m.cubic_stiffness_per_m2, m.damping_per_m_s] for m in structure.modes])
    cpl = coupling_pairs(coupling_matrix(structure), md)
    fc = structure.field
    mf = fc.fixture_mass_kg if fc is not None else 0.0
    gfix = 0.0
    if mf > 0:
        gfix = mf / (1.0 + mf * float(np.sum(md[:, 3] ** 2 / md[:, 2])))
    return nl.reshape(len(structure.modes), 2), cpl, gfix
