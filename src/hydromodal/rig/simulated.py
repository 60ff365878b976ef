"""The embedded digital twin: the plant of ``hydromodal.plant`` behind the rig interface.

It integrates the non-linear (or linear) model between ticks, models the manifold valve
with its closing/opening delay, an optional LVDT noise, and injects faults at given
times (``estop``, ``lvdt-loss``/``lvdt-rail``, ``lvdt-stuck``, ``lvdt-nan``,
``pressure-drop``, ``valve-stuck``, ``overrun``).  Its :meth:`SimulatedRig.run_block`
runs tick and plant together in one compiled call; :meth:`read` / :meth:`write` give the
same physics one sample at a time for the paced, hardware-like runner.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from hydromodal.config import RigConfig
from hydromodal.control.acquisition import position_to_volts
from hydromodal.control.tick import amplifier, tick
from hydromodal.plant.compiled import (
    N_PLANT_STATES,
    P_OIL,
    P_PS,
    P_STUCK,
    Z_PL,
    Z_V,
    Z_X,
    clamp_current,
    plant_params,
    plant_step,
    substeps,
)
from hydromodal.rig.base import (
    N_RECORD,
    R_A,
    R_CMD,
    R_ERR,
    R_FB,
    R_I,
    R_MAN,
    R_MODE,
    R_PL,
    R_PS,
    R_RAW,
    R_RC,
    R_REF,
    R_TIME,
    R_TRIP,
    R_V,
    R_X,
    Measurement,
    Rig,
)

# ---- fault/rig parameter layout (rp) ------------------------------------------------
F_ESTOP_T = 0
F_LVDT_T = 1
F_LVDT_MODE = 2  # 1 rail, 2 stuck, 3 NaN
F_PDROP_T = 3
F_PDROP_PA = 4
F_STUCK_T = 5
F_OVERRUN_T = 6
F_OVERRUN_S = 7
F_MAN_DELAY = 8
F_NOISE_V = 9
F_PS_NOMINAL = 10
N_RIG_PARAMS = 11

# ---- rig state layout (rs) --------------------------------------------------------------
RS_T = 0
RS_MAN_CMD = 1
RS_MAN_T = 2  # time of the last command change
RS_MAN = 3  # physical manifold state
RS_LV_HELD = 4  # reading frozen by an lvdt-stuck fault
RS_OVERRUN_DONE = 5
RS_LAST_U = 6
RS_LAST_I = 7
N_RIG_STATES = 8

LVDT_MODES = {"lvdt-loss": 1.0, "lvdt-rail": 1.0, "lvdt-stuck": 2.0, "lvdt-nan": 3.0}
RIG_FAULTS = ("estop", "pressure-drop", "valve-stuck", "overrun", *LVDT_MODES)


@njit(cache=True, error_model="numpy")
def _seed(seed):
    np.random.seed(seed)  # noqa: NPY002 (numba keeps its own legacy-API generator)


@njit(cache=True, error_model="numpy")
def rig_read(z, pp, rs, rp, cp):
    """Sample the simulated inputs: ``(lvdt_v, supply_pa, cycle_s, estop_in)``; applies
    faults (``estop`` presses the hardware E-stop line of the electrical box)."""
    t = rs[RS_T]
    dt = cp.dt
    estop = 1.0 if t >= rp[F_ESTOP_T] - 0.5 * dt else 0.0
    if t >= rp[F_STUCK_T] - 0.5 * dt:
        pp[P_STUCK] = 1.0
    ps = rp[F_PS_NOMINAL]
    if t >= rp[F_PDROP_T] - 0.5 * dt:
        ps = rp[F_PDROP_PA]
    pp[P_PS] = ps
    lv = position_to_volts(z[Z_X], cp)
    if rp[F_NOISE_V] > 0.0:
        lv += rp[F_NOISE_V] * np.random.standard_normal()  # noqa: NPY002
    if t >= rp[F_LVDT_T] - 0.5 * dt:
        mode = rp[F_LVDT_MODE]
        if mode == 1.0:
            lv = cp.acq.lv_max + 0.5  # broken wire: conditioner output to its rail
        elif mode == 2.0:
            if math.isnan(rs[RS_LV_HELD]):
                rs[RS_LV_HELD] = lv
            lv = rs[RS_LV_HELD]
        else:
            lv = math.nan
    cycle = dt
    if t >= rp[F_OVERRUN_T] - 0.5 * dt and rs[RS_OVERRUN_DONE] < 0.5:
        rs[RS_OVERRUN_DONE] = 1.0
        cycle = rp[F_OVERRUN_S]
    return lv, ps, cycle, estop


@njit(cache=True, error_model="numpy")
def manifold_update(rs, rp, manifold_cmd, dt):
    """The manifold valve follows its command after ``F_MAN_DELAY``; returns its state."""
    t = rs[RS_T]
    if manifold_cmd != rs[RS_MAN_CMD]:
        rs[RS_MAN_CMD] = manifold_cmd
        rs[RS_MAN_T] = t
    if rs[RS_MAN] != rs[RS_MAN_CMD] and t - rs[RS_MAN_T] >= rp[F_MAN_DELAY] - 0.5 * dt:
        rs[RS_MAN] = rs[RS_MAN_CMD]
    return rs[RS_MAN]


@njit(cache=True, error_model="numpy")
def apply_outputs(pp, rs, rp, cp, u, manifold_cmd, dt):
    """Manifold valve (with its delay) and servo amplifier -> valve current [A]."""
    pp[P_OIL] = manifold_update(rs, rp, manifold_cmd, dt)
    i = clamp_current(amplifier(u, cp), pp)
    rs[RS_LAST_U] = u
    rs[RS_LAST_I] = i
    return i


@njit(cache=True, error_model="numpy")
def record_sample(out, j, t, cs, u, i, ps, man, x, v, acc, pl):
    """Column ``j`` of a recorded block (rows :data:`~hydromodal.rig.base.RECORD_FIELDS`)."""
    out[R_TIME, j] = t
    out[R_REF, j] = cs.ref
    out[R_FB, j] = cs.fb
    out[R_RAW, j] = cs.raw
    out[R_ERR, j] = cs.err
    out[R_CMD, j] = u
    out[R_I, j] = i
    out[R_PS, j] = ps
    out[R_MAN, j] = man
    out[R_MODE, j] = cs.mode
    out[R_TRIP, j] = cs.safety.trip
    out[R_RC, j] = cs.comp.rc
    out[R_X, j] = x
    out[R_V, j] = v
    out[R_A, j] = acc
    out[R_PL, j] = pl


@njit(cache=True, error_model="numpy")
def rig_write(z, pp, rs, rp, u, manifold_cmd, dt, nsub, cp):
    """Apply command and manifold, integrate the plant over one period; returns accel."""
    t = rs[RS_T]
    i = apply_outputs(pp, rs, rp, cp, u, manifold_cmd, dt)
    acc = plant_step(z, pp, i, dt, nsub)
    rs[RS_T] = t + dt
    return acc


@njit(cache=True, error_model="numpy")
def run_rig_block(cs, cp, z, pp, rs, rp, n, nsub, out, wave=None):
    """``n`` ticks of read -> tick -> write on the twin, recorded into ``out``."""
    dt = cp.dt
    for j in range(n):
        t = rs[RS_T]
        x, v, pl = z[Z_X], z[Z_V], z[Z_PL]
        lv, ps, cycle, estop = rig_read(z, pp, rs, rp, cp)
        u = tick(cs, cp, lv, ps, cycle, estop, wave)
        acc = rig_write(z, pp, rs, rp, u, cs.manifold, dt, nsub, cp)
        record_sample(out, j, t, cs, u, rs[RS_LAST_I], ps, rs[RS_MAN], x, v, acc, pl)


class SimulatedRig(Rig):
    """Digital twin of the rig (the embedded default).

    Parameters
    ----------
    cfg
        Rig configuration; the plant, the manifold delay and the LVDT noise come from it.
    model
        ``"nonlinear"`` (default) or ``"linear"``.
    faults
        ``[(kind, time_s), ...]`` or ``[(kind, time_s, value), ...]`` with a kind of
        :data:`RIG_FAULTS`; ``value`` is the dropped pressure [Pa] for
        ``pressure-drop`` (default 10 MPa) and the stall [s] for ``overrun``
        (default 0.2 s).
    """

    def __init__(self, cfg: RigConfig, model: str = "nonlinear",
                 faults: list[tuple] | None = None) -> None:
        self.cfg = cfg
        self.rate_hz = cfg.controller.rate_hz
        self.dt = 1.0 / self.rate_hz
        self.model = model
        self.z = np.zeros(N_PLANT_STATES)
        self.pp = plant_params(cfg, model)
        self.nsub = substeps(cfg)
        self.rs = np.zeros(N_RIG_STATES)
        self.rs[RS_LV_HELD] = math.nan
        rp = np.full(N_RIG_PARAMS, math.inf)
        rp[F_LVDT_MODE] = 0.0
        rp[F_PDROP_PA] = 10.0e6
        rp[F_OVERRUN_S] = 0.2
        rp[F_MAN_DELAY] = cfg.simulated_rig.manifold_delay_s
        rp[F_NOISE_V] = cfg.simulated_rig.lvdt_noise_v
        rp[F_PS_NOMINAL] = self.pp[P_PS]
        self.rp = rp
        self.faults: list[tuple[str, float]] = []
        for f in faults or []:
            self.inject(*f)
        _seed(cfg.simulated_rig.seed)
        self._pending_cp: np.ndarray | None = None

    def inject(self, kind: str, time_s: float, value: float | None = None) -> None:
        """Schedule a fault on the twin."""
        if kind not in RIG_FAULTS:
            raise ValueError(f"unknown rig fault {kind!r}")
        rp = self.rp
        if kind == "estop":
            rp[F_ESTOP_T] = time_s
        elif kind in LVDT_MODES:
            rp[F_LVDT_T] = time_s
            rp[F_LVDT_MODE] = LVDT_MODES[kind]
        elif kind == "pressure-drop":
            rp[F_PDROP_T] = time_s
            if value is not None:
                rp[F_PDROP_PA] = value
        elif kind == "valve-stuck":
            rp[F_STUCK_T] = time_s
        elif kind == "overrun":
            rp[F_OVERRUN_T] = time_s
            if value is not None:
                rp[F_OVERRUN_S] = value
        self.faults.append((kind, time_s))

    @property
    def time_s(self) -> float:
        """Simulated time [s]."""
        return float(self.rs[RS_T])

    @property
    def manifold_open(self) -> bool:
        """Physical manifold state (after its delay)."""
        return bool(self.rs[RS_MAN] > 0.5)

    @property
    def position_m(self) -> float:
        """True piston position [m]."""
        return float(self.z[Z_X])

    # ---- per-sample interface (hardware-like) --------------------------------------------
    def bind(self, cp: np.ndarray) -> None:
        """Give the rig the controller's parameter array (scales, E-stop line)."""
        self._pending_cp = cp

    def read(self) -> Measurement:
        cp = self._pending_cp
        if cp is None:
            raise RuntimeError("SimulatedRig.read() before bind(cp)")
        lv, ps, cycle, estop = rig_read(self.z, self.pp, self.rs, self.rp, cp)
        return Measurement(self.time_s, lv, ps, cycle, float(self.rs[RS_LAST_I]),
                           self.manifold_open, estop > 0.5)

    def write(self, command_v: float, manifold_on: bool) -> None:
        cp = self._pending_cp
        if cp is None:
            raise RuntimeError("SimulatedRig.write() before bind(cp)")
        rig_write(self.z, self.pp, self.rs, self.rp, command_v, 1.0 if manifold_on else 0.0,
                  self.dt, self.nsub, cp)

    def safe(self) -> None:
        """0 V and the manifold commanded closed, without advancing the twin's time."""
        self.rs[RS_MAN_CMD] = 0.0
        self.rs[RS_MAN_T] = self.rs[RS_T]
        self.rs[RS_LAST_U] = 0.0
        self.armed = False

    # ---- compiled fast path ---------------------------------------------------------------
    def run_block(self, cs: np.ndarray, cp: np.ndarray, n: int,
                  wave: np.ndarray | None = None) -> np.ndarray:
        out = np.empty((N_RECORD, n))
        run_rig_block(cs, cp, self.z, self.pp, self.rs, self.rp, n, self.nsub, out, wave)
        return out
