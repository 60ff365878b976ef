"""Compiled time-domain plant: linear (eq. 1.27-1.31) and non-linear (eq. 1.52-1.56).

The two models differ only in the valve flow law, so one right-hand side serves both:

* linear: ``Q_L = Q_NL - C°_H Pl`` with the linearised slope of eq. 1.24 inside C°_H;
* non-linear: ``Q_L = Q_NL sqrt((Ps - sgn(Q_NL) Pl) / Ps) - C°_1 Pl`` — the square-root
  law of eq. 1.20/1.54 applied per flow direction, leakage C°_1 only (the linearised
  slope in C°_H is what the square root replaces; docs/model-notes.md).

The structure the exciter stands on is an option of the same plant (modal coupling,
:func:`_deriv`); with no modes it is the exciter alone.  Saturations of eq. 2.13-2.15
(end stops, ``|Pl| <= Ps``, ``|I| <= Isat``) are applied by :func:`plant_step`.
Parameters and state are typed records declared here (:data:`PLANT_PARAMS`,
:data:`PLANT_STATE`, :data:`MODE`, :data:`MODE_STATE`, :data:`COUPLING`; as
``control/pid.py`` declares ``PID_PARAMS``) so that the functions compile with numba,
read by name and run allocation-free.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from hydromodal.config import RigConfig
from hydromodal.plant.linear import coefficients, load_damping, load_stiffness
from hydromodal.typed import Record, new_record

PLANT_PARAMS = np.dtype([
    ("m", np.float64),  # M° [kg], the moving mass
    ("cl", np.float64),  # load damping [N s/m]
    ("kl", np.float64),  # load stiffness [N/m]
    ("ah1", np.float64),  # piston areas A_H1, A_H2 [m^2] (eq. 1.16)
    ("ah2", np.float64),
    ("b2v0", np.float64),  # 2 beta / V0 [Pa/m^3]
    ("c1", np.float64),  # leakage C°_1 [m^3/(s Pa)]
    ("ch", np.float64),  # C°_H: leakage plus the linearised valve slope (eq. 1.24)
    ("c2", np.float64),  # C°_2 [m^3/(s Pa)]
    ("ps", np.float64),  # supply minus return pressure [Pa]
    ("ksv", np.float64),  # servovalve flow gain [m^3/(s A)]
    ("wsv", np.float64),  # servovalve natural frequency [rad/s]
    ("dsv", np.float64),  # servovalve damping ratio
    ("isat", np.float64),  # torque-motor saturation [A] (eq. 2.15)
    ("ibias", np.float64),  # servovalve null bias [A] (the current the spool adds)
    ("xmin", np.float64),  # end stops [m] (eq. 2.13)
    ("xmax", np.float64),
    ("nonlinear", np.bool_),  # square-root flow law (eq. 1.54), else the linear one
    ("oil", np.bool_),  # manifold open: oil supplied
    ("stuck", np.bool_),  # servovalve spool stuck (fault): Q_NL frozen
], align=True)

#: the exciter's state, the state vector of eq. 1.25
PLANT_STATE = np.dtype([
    ("v", np.float64),  # piston velocity [m/s]
    ("x", np.float64),  # piston position [m] (relative to the cylinder)
    ("pl", np.float64),  # load pressure [Pa]
    ("dq", np.float64),  # dQ_NL/dt [m^3/s^2]
    ("q", np.float64),  # Q_NL, the valve's no-load flow [m^3/s]
], align=True)

#: one structural mode as the compiled plant sees it (rows of an ``(R,)`` array)
MODE = np.dtype([
    ("omega", np.float64),  # natural frequency [rad/s]
    ("zeta", np.float64),  # damping ratio
    ("mass", np.float64),  # modal mass [kg]
    ("phi", np.float64),  # shape at the exciter mount
    ("gamma", np.float64),  # field: cubic stiffness [1/m^2] (0: linear)
    ("beta", np.float64),  # field: velocity-dependent damping [s/m] (0: linear)
], align=True)

#: one mode's motion: what the RK4 integrates (``q``, ``qd``) and the modal acceleration
#: at the start of the last step (``qdd``, written by :func:`plant_step`); the RK4 stages'
#: rates use the same layout (``k.q`` = dq/dt, ``k.qd`` = dq'/dt)
MODE_STATE = np.dtype([
    ("q", np.float64),  # modal coordinate [m] (unit shape)
    ("qd", np.float64),  # its velocity [m/s]
    ("qdd", np.float64),  # its acceleration at the start of the last step [m/s^2]
], align=True)

#: the structure's field conditions as the modal equations read them
FIELD = np.dtype([
    ("on", np.bool_),  # any field term (the ideal structure skips them all)
    ("gfix", np.float64),  # the fixture mass's Sherman-Morrison term [kg] (0: no fixture)
], align=True)

#: an off-diagonal modal damping term (field conditions): ``C_rs / m_r`` on mode ``r``
#: from the velocity of mode ``s``
COUPLING = np.dtype([
    ("r", np.int64),
    ("s", np.int64),
    ("c_per_m", np.float64),  # C_rs / m_r [1/s]
], align=True)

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


def plant_params(cfg: RigConfig, model: str = "nonlinear") -> Record:
    """The compiled plant's parameters (:data:`PLANT_PARAMS`), manifold open."""
    if model not in MODELS:
        raise ValueError(f"model must be one of {MODELS}, not {model!r}")
    k = coefficients(cfg)
    p = new_record(PLANT_PARAMS)
    p.m = k.m_total
    p.cl = load_damping(cfg)
    p.kl = load_stiffness(cfg)
    p.ah1 = k.a_h1
    p.ah2 = k.a_h2
    p.b2v0 = k.beta2_v0
    p.c1 = k.c_1
    p.ch = k.c_h
    p.c2 = k.c_2
    p.ps = cfg.hydraulics.supply_pressure_pa - cfg.hydraulics.return_pressure_pa
    p.ksv = k.k_sv
    p.wsv = k.omega_sv
    p.dsv = k.delta_sv
    p.isat = cfg.servovalve.saturation_current_a
    p.ibias = cfg.servovalve.null_bias_a
    p.xmin = cfg.stroke_min_m
    p.xmax = cfg.stroke_max_m
    p.nonlinear = model == "nonlinear"
    p.oil = True
    return p


def plant_state(x_m: float = 0.0) -> Record:
    """The exciter at rest at position ``x_m`` (:data:`PLANT_STATE`)."""
    z = new_record(PLANT_STATE)
    z.x = x_m
    return z


@njit(cache=True, inline="always", error_model="numpy")
def chamber_dpl(v, pl, q, p):
    """dPl/dt of eq. 1.29 (linear flow law) or eq. 1.54 (square root per direction)."""
    ps = p.ps
    if p.nonlinear:
        if ps > 0.0:
            sgn = 1.0 if q >= 0.0 else -1.0
            arg = (ps - sgn * pl) / ps
            if arg < 0.0:
                arg = 0.0
            flow = q * math.sqrt(arg)
        else:
            flow = 0.0
        leak = p.c1 * pl
    else:
        flow = q
        leak = p.ch * pl
    if not p.oil:
        flow = 0.0
    return p.b2v0 * (-p.ah1 * v - leak + flow + ps * p.c2)


@njit(cache=True, inline="always", error_model="numpy")
def valve_dynamics(dq, q, current, p):
    """(d2Q_NL/dt2, dQ_NL/dt) of eq. 1.30-1.31 driven by the command plus the valve's
    null bias; a stuck spool (fault) freezes Q_NL."""
    if p.stuck:
        return 0.0, 0.0
    w = p.wsv
    return -2.0 * p.dsv * w * dq - w * w * q + w * w * p.ksv * (current + p.ibias), dq


@njit(cache=True, inline="always", error_model="numpy")
def actuator_force(v, x, pl, p):
    """Force on the moving mass: Pl A_H1 + Ps A_H2 - C_l v - K_l x (eq. 1.16, 1.27)."""
    return pl * p.ah1 + p.ps * p.ah2 - p.cl * v - p.kl * x


@njit(cache=True, inline="always", error_model="numpy")
def saturate(v, x, pl, p):
    """End stops (eq. 2.13, inelastic) and |Pl| <= Ps (eq. 2.14); returns (v, x, pl)."""
    if x > p.xmax:
        x = p.xmax
        if v > 0.0:
            v = 0.0
    elif x < p.xmin:
        x = p.xmin
        if v < 0.0:
            v = 0.0
    ps = p.ps
    if pl > ps:
        pl = ps
    elif pl < -ps:
        pl = -ps
    return v, x, pl


#: floor of the softening stiffness factor (as plant.field.STIFFNESS_FLOOR)
K_FLOOR = 0.25


@njit(cache=True, inline="always", error_model="numpy")
def _mode_terms(md, qq, qd, field):
    """``(k, c)``: one mode's restoring and damping accelerations ``w^2 q`` and
    ``2 zeta w q'``, with the field terms when ``field`` (softening cubic stiffness,
    floored at K_FLOOR; damping rising with |q'|): one place for both plant steps."""
    w = md.omega
    k = w * w * qq
    c = 2.0 * md.zeta * w * qd
    if field:
        if md.gamma != 0.0:
            kf = 1.0 + md.gamma * qq * qq
            if kf < K_FLOOR:
                kf = K_FLOOR
            k *= kf
        if md.beta != 0.0:
            c *= 1.0 + md.beta * abs(qd)
    return k, c


@njit(cache=True, inline="always", error_model="numpy")
def modal_rates(qm, fa, modes, coupling, fld, fam, jf, dqm):
    """The structure under the actuator force ``fa``: the rates of the modal state ``qm``
    into ``dqm``; returns the mount's acceleration ``y_s'' = sum_r phi_r q_r''``.

    The exciter is a reaction-mass shaker on the structure (docs/model-notes.md §18): each
    mode obeys ``m_r (q_r'' + 2 zeta_r w_r q_r' + w_r^2 q_r) = -phi_r F_a``.  In field
    conditions (issue 19, docs/model-notes.md §34) the modal equations are ``(D + m_f phi
    phi^T) q'' = -phi F_a + f_amb - C q' - K(q) q`` with ``D = diag(m_r)``; ``C =
    diag(2 zeta_r w_r m_r (1 + beta_r |q_r'|)) + C_off``; ``K(q)_r = m_r w_r^2 max(1 +
    gamma_r q_r^2, 0.25)``; ``fam[jf]`` the ambient modal forces [N] of this tick.
    ``coupling`` holds the off-diagonal damping terms (both directions of a pair).  The
    fixture mass ``m_f`` at the mount enters by Sherman-Morrison with ``fld.gfix = m_f /
    (1 + m_f sum phi_r^2 / m_r)``: ``q'' = y - gfix (phi . y) phi / m`` with ``y = D^-1
    rhs``.  Without field conditions (``fld.on`` false: :data:`FIELD`) none of these terms
    is evaluated and this is the linear modal model.
    """
    sm = 0.0  # phi . y (the mount's acceleration before the fixture's correction)
    field = fld.on
    for r in range(modes.shape[0]):
        md = modes[r]
        qd = qm[r].qd
        k, c = _mode_terms(md, qm[r].q, qd, field)
        f = -md.phi * fa
        if field:
            f += fam[jf, r]
        y = f / md.mass - c - k
        dqm[r].q = qd
        dqm[r].qd = y
        sm += md.phi * y
    if field:
        for i in range(coupling.shape[0]):
            cc = coupling[i]
            dy = cc.c_per_m * qm[cc.s].qd
            dqm[cc.r].qd -= dy
            sm -= modes[cc.r].phi * dy
    ys_acc = sm
    if field and fld.gfix != 0.0:
        gs = fld.gfix * sm
        for r in range(modes.shape[0]):
            corr = gs * modes[r].phi / modes[r].mass
            dqm[r].qd -= corr
            ys_acc -= modes[r].phi * corr
    return ys_acc


@njit(cache=True, inline="always", error_model="numpy")
def _deriv(v, x, pl, dq, q, current, p, qm, modes, coupling, fld, fam, jf, dqm):
    """Derivatives of the exciter states (returned) and of the modal ones (into ``dqm``);
    the structure's arguments are those of :func:`modal_rates`.

    The piston, measured relative to the cylinder, moves with ``x'' = F_a / M - y_s''``
    (:func:`modal_rates`).  With no modes the structure is rigid and this is eq.
    1.27-1.31 / 1.52-1.56 as they stand.
    """
    fa = actuator_force(v, x, pl, p)
    ys_acc = modal_rates(qm, fa, modes, coupling, fld, fam, jf, dqm)
    ddq, dqq = valve_dynamics(dq, q, current, p)
    return fa / p.m - ys_acc, v, chamber_dpl(v, pl, q, p), ddq, dqq


@njit(cache=True, error_model="numpy")
def rhs(z, qm, current, p, modes, coupling, fld, fam, jf, dz, dqm):
    """Right-hand side: the rates of the exciter's state ``z`` into ``dz`` (both
    :data:`PLANT_STATE`) and of the modal state ``qm`` into ``dqm`` (:data:`MODE_STATE`)."""
    a, b, c, d, e = _deriv(z.v, z.x, z.pl, z.dq, z.q, current, p, qm, modes, coupling,
                           fld, fam, jf, dqm)
    dz.v = a
    dz.x = b
    dz.pl = c
    dz.dq = d
    dz.q = e


@njit(cache=True, error_model="numpy")
def exciter_rates(y, current, p, dy):
    """The exciter alone on a rigid foundation as an ODE for a general solver (the
    ``solve_ivp`` reference of ``rig.simulate``): ``y`` and ``dy`` are the state vector of
    eq. 1.25 in its own order ``(v, x, Pl, dQ_NL, Q_NL)`` as flat arrays."""
    v, x, pl, dq, q = y[0], y[1], y[2], y[3], y[4]
    fa = actuator_force(v, x, pl, p)
    ddq, dqq = valve_dynamics(dq, q, current, p)
    dy[0] = fa / p.m
    dy[1] = v
    dy[2] = chamber_dpl(v, pl, q, p)
    dy[3] = ddq
    dy[4] = dqq


@njit(cache=True, error_model="numpy")
def clamp_current(current, p):
    """Torque-motor saturation ``|I| <= Isat`` (eq. 2.15)."""
    isat = p.isat
    if current > isat:
        return isat
    if current < -isat:
        return -isat
    return current


def field_terms(on: bool = False, gfix: float = 0.0) -> Record:
    """The structure's field terms (:data:`FIELD`); off by default (the ideal structure)."""
    fld = new_record(FIELD)
    fld.on = on
    fld.gfix = gfix
    return fld


def modal_state(n_modes: int) -> np.ndarray:
    """The modal state of ``n_modes`` modes at rest (:data:`MODE_STATE` rows)."""
    return np.zeros(n_modes, MODE_STATE)


def plant_work(n_modes: int) -> np.ndarray:
    """Scratch for :func:`plant_step`: the four RK4 stages' rates and a stage's modal
    state, ``(5, R)`` of :data:`MODE_STATE`."""
    return np.zeros((5, n_modes), MODE_STATE)


#: no structure: the exciter on a rigid foundation
NO_MODES = np.zeros(0, MODE)
NO_COUPLING = np.zeros(0, COUPLING)
NO_MODE_STATE = np.zeros(0, MODE_STATE)
#: no ambient forces on no modes (one tick)
NO_FORCES = np.zeros((1, 0))


@njit(cache=True, inline="always", error_model="numpy")
def _stage(out, qm, k, c):
    """``out = qm + c k`` over the modal states (an RK4 stage)."""
    for r in range(qm.shape[0]):
        out[r].q = qm[r].q + c * k[r].q
        out[r].qd = qm[r].qd + c * k[r].qd


@njit(cache=True, error_model="numpy")
def plant_step(z, qm, p, modes, coupling, fld, fam, jf, current, dt, nsub, work):
    """Advance the plant by ``dt`` with ``nsub`` classical RK4 sub-steps, input held.

    ``z`` is the exciter's state (:data:`PLANT_STATE`), ``qm`` the modal state of the
    structure's ``modes`` (:data:`MODE_STATE`, :data:`MODE`; :data:`NO_MODES`: none) with
    its field terms: ``fld`` (:data:`FIELD`: on, the fixture term), ``coupling``
    (:data:`COUPLING` rows) and ``fam[jf]`` the ambient modal forces ``(R,)`` held over
    the step (``fam`` 2-D so that
    the block loop makes no array view per tick; :func:`modal_rates`).  The exciter's
    states are kept in scalars, so with no modes the step costs what the plain exciter
    costs.  After every sub-step the saturations of eq. 2.13-2.14 are applied: at an end
    stop the piston stops (inelastic contact) and ``|Pl| <= Ps``.  Returns the piston's
    acceleration at the start of the step (the first RK4 stage, eq. 1.27 / 1.52);
    ``qm.qdd`` then holds the modal accelerations there.
    """
    i = clamp_current(current, p)
    h = dt / nsub
    v, x, pl, dq, q = z.v, z.x, z.pl, z.dq, z.q
    nm = qm.shape[0]
    k1, k2, k3, k4, tmp = work[0], work[1], work[2], work[3], work[4]
    acc0 = 0.0
    for n in range(nsub):
        a1 = _deriv(v, x, pl, dq, q, i, p, qm, modes, coupling, fld, fam, jf, k1)
        if n == 0:
            acc0 = a1[0]
            for r in range(nm):
                qm[r].qdd = k1[r].qd
        _stage(tmp, qm, k1, 0.5 * h)
        a2 = _deriv(v + 0.5 * h * a1[0], x + 0.5 * h * a1[1], pl + 0.5 * h * a1[2],
                    dq + 0.5 * h * a1[3], q + 0.5 * h * a1[4], i, p, tmp, modes, coupling,
                    fld, fam, jf, k2)
        _stage(tmp, qm, k2, 0.5 * h)
        a3 = _deriv(v + 0.5 * h * a2[0], x + 0.5 * h * a2[1], pl + 0.5 * h * a2[2],
                    dq + 0.5 * h * a2[3], q + 0.5 * h * a2[4], i, p, tmp, modes, coupling,
                    fld, fam, jf, k3)
        _stage(tmp, qm, k3, h)
        a4 = _deriv(v + h * a3[0], x + h * a3[1], pl + h * a3[2], dq + h * a3[3],
                    q + h * a3[4], i, p, tmp, modes, coupling, fld, fam, jf, k4)
        s = h / 6.0
        v += s * (a1[0] + 2.0 * a2[0] + 2.0 * a3[0] + a4[0])
        x += s * (a1[1] + 2.0 * a2[1] + 2.0 * a3[1] + a4[1])
        pl += s * (a1[2] + 2.0 * a2[2] + 2.0 * a3[2] + a4[2])
        dq += s * (a1[3] + 2.0 * a2[3] + 2.0 * a3[3] + a4[3])
        q += s * (a1[4] + 2.0 * a2[4] + 2.0 * a3[4] + a4[4])
        for r in range(nm):
            qm[r].q += s * (k1[r].q + 2.0 * k2[r].q + 2.0 * k3[r].q + k4[r].q)
            qm[r].qd += s * (k1[r].qd + 2.0 * k2[r].qd + 2.0 * k3[r].qd + k4[r].qd)
        v, x, pl = saturate(v, x, pl, p)
    z.v = v
    z.x = x
    z.pl = pl
    z.dq = dq
    z.q = q
    return acc0


# ---- several exciters on one structure (issue 22, docs/model-notes.md §41) ----------------
#: the exciter states of one RK4 stage as a float array ``(N, 5)``, columns in the order of
#: :data:`PLANT_STATE` (v, x, pl, dq, q)
N_EXCITER_STATES = 5


@njit(cache=True, inline="always", error_model="numpy")
def modal_rates_multi(qm, fa, phis, modes, coupling, fld, fam, jf, dqm, ys):
    """:func:`modal_rates` under the forces ``fa`` ``(N,)`` of N exciters at mounts whose
    shapes are the columns of ``phis`` ``(R, N)``: each mode takes ``-sum_k phi_rk F_k``;
    ``ys[k]`` receives the acceleration of mount ``k``, ``sum_r phi_rk q_r''``.

    The field terms are those of :func:`modal_rates`; the fixture mass (``fld.gfix``)
    stands at the first mount, whose shapes ``modes.phi`` must equal ``phis[:, 0]``.
    The mounts' accelerations are summed last, from the modal accelerations (a loop that
    stores only into ``dqm`` first: what keeps this within reach of the one-exciter
    step's cost).
    """
    nx = fa.shape[0]
    nm = modes.shape[0]
    field = fld.on
    sm = 0.0  # the first mount's acceleration before the fixture's correction
    for r in range(nm):
        md = modes[r]
        qd = qm[r].qd
        kk, c = _mode_terms(md, qm[r].q, qd, field)
        f = 0.0
        for k in range(nx):
            f -= phis[r, k] * fa[k]
        if field:
            f += fam[jf, r]
        y = f / md.mass - c - kk
        dqm[r].q = qd
        dqm[r].qd = y
        sm += md.phi * y
    if field:
        for i in range(coupling.shape[0]):
            cc = coupling[i]
            dy = cc.c_per_m * qm[cc.s].qd
            dqm[cc.r].qd -= dy
            sm -= modes[cc.r].phi * dy
        if fld.gfix != 0.0:
            gs = fld.gfix * sm
            for r in range(nm):
                dqm[r].qd -= gs * modes[r].phi / modes[r].mass
    for k in range(nx):
        a = 0.0
        for r in range(nm):
            a += phis[r, k] * dqm[r].qd
        ys[k] = a


@njit(cache=True, inline="always", error_model="numpy")
def rates_multi(y, ci, pps, qm, modes, phis, coupling, fld, fam, jf, dy, dqm, fa, ys):
    """The rates of N exciters on one structure: ``y``/``dy`` the exciters' states
    ``(N, 5)`` (:data:`N_EXCITER_STATES`), ``ci`` their valve currents (clamped), ``pps``
    their :data:`PLANT_PARAMS` rows; the modal rates into ``dqm``; ``fa``/``ys`` receive
    each actuator's force and each mount's acceleration.  Each piston moves with ``x_k''
    = F_k / M_k - y_k''`` (:func:`_deriv` per exciter, the mounts coupled through the
    modes)."""
    nx = y.shape[0]
    for k in range(nx):
        fa[k] = actuator_force(y[k, 0], y[k, 1], y[k, 2], pps[k])
    modal_rates_multi(qm, fa, phis, modes, coupling, fld, fam, jf, dqm, ys)
    for k in range(nx):
        p = pps[k]
        ddq, dqq = valve_dynamics(y[k, 3], y[k, 4], ci[k], p)
        dy[k, 0] = fa[k] / p.m - ys[k]
        dy[k, 1] = y[k, 0]
        dy[k, 2] = chamber_dpl(y[k, 0], y[k, 2], y[k, 4], p)
        dy[k, 3] = ddq
        dy[k, 4] = dqq


def exciter_work(n_exciters: int) -> tuple[np.ndarray, np.ndarray]:
    """Scratch for :func:`plant_step_multi`: the exciters' state and its four RK4 stages'
    rates and a stage's state ``(6, N, 5)``, and the forces, mount accelerations and
    clamped currents ``(3, N)``."""
    return (np.zeros((6, n_exciters, N_EXCITER_STATES)), np.zeros((3, n_exciters)))


@njit(cache=True, inline="always", error_model="numpy")
def _stage_x(out, y, k, c):
    """``out = y + c k`` over the exciters' states (an RK4 stage)."""
    for i in range(y.shape[0]):
        for m in range(N_EXCITER_STATES):
            out[i, m] = y[i, m] + c * k[i, m]


@njit(cache=True, error_model="numpy")
def plant_step_multi(zs, qm, pps, modes, phis, coupling, fld, fam, jf, currents, dt, nsub,
                     work, ew, fw, acc0):
    """:func:`plant_step` for N exciters on one structure: ``zs`` their states
    (:data:`PLANT_STATE` rows), ``pps`` their parameters, ``currents`` their commanded
    valve currents (clamped here, eq. 2.15), one set of modal states ``qm`` taking the
    sum of the exciters' modal forces (:func:`modal_rates_multi`, mounts ``phis``
    ``(R, N)``).  ``work`` is :func:`plant_work`'s, ``ew``/``fw`` :func:`exciter_work`'s.
    Each piston's acceleration at the start of the step goes into ``acc0[k]``; ``qm.qdd``
    then holds the modal accelerations there.  The saturations of eq. 2.13-2.14 act per
    exciter after every sub-step."""
    nx = zs.shape[0]
    nm = qm.shape[0]
    h = dt / nsub
    y, k1, k2, k3, k4, yt = ew[0], ew[1], ew[2], ew[3], ew[4], ew[5]
    fa, ys, ci = fw[0], fw[1], fw[2]
    w1, w2, w3, w4, tmp = work[0], work[1], work[2], work[3], work[4]
    for k in range(nx):
        z = zs[k]
        y[k, 0], y[k, 1], y[k, 2], y[k, 3], y[k, 4] = z.v, z.x, z.pl, z.dq, z.q
        ci[k] = clamp_current(currents[k], pps[k])
    for n in range(nsub):
        rates_multi(y, ci, pps, qm, modes, phis, coupling, fld, fam, jf, k1, w1, fa, ys)
        if n == 0:
            for k in range(nx):
                acc0[k] = k1[k, 0]
            for r in range(nm):
                qm[r].qdd = w1[r].qd
        _stage(tmp, qm, w1, 0.5 * h)
        _stage_x(yt, y, k1, 0.5 * h)
        rates_multi(yt, ci, pps, tmp, modes, phis, coupling, fld, fam, jf, k2, w2, fa, ys)
        _stage(tmp, qm, w2, 0.5 * h)
        _stage_x(yt, y, k2, 0.5 * h)
        rates_multi(yt, ci, pps, tmp, modes, phis, coupling, fld, fam, jf, k3, w3, fa, ys)
        _stage(tmp, qm, w3, h)
        _stage_x(yt, y, k3, h)
        rates_multi(yt, ci, pps, tmp, modes, phis, coupling, fld, fam, jf, k4, w4, fa, ys)
        s = h / 6.0
        for k in range(nx):
            for m in range(N_EXCITER_STATES):
                y[k, m] += s * (k1[k, m] + 2.0 * k2[k, m] + 2.0 * k3[k, m] + k4[k, m])
            y[k, 0], y[k, 1], y[k, 2] = saturate(y[k, 0], y[k, 1], y[k, 2], pps[k])
        for r in range(nm):
            qm[r].q += s * (w1[r].q + 2.0 * w2[r].q + 2.0 * w3[r].q + w4[r].q)
            qm[r].qd += s * (w1[r].qd + 2.0 * w2[r].qd + 2.0 * w3[r].qd + w4[r].qd)
    for k in range(nx):
        z = zs[k]
        z.v, z.x, z.pl, z.dq, z.q = y[k, 0], y[k, 1], y[k, 2], y[k, 3], y[k, 4]
