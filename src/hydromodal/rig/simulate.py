"""Closed-loop simulation: the compiled controller tick at its rate, the plant integrated
between ticks with the command held (zero-order hold), a whole run in one compiled call.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numba import njit

from hydromodal.config import RigConfig
from hydromodal.control.acquisition import position_to_volts
from hydromodal.control.params import Signal, controller_params, controller_state
from hydromodal.control.tick import amplifier, tick
from hydromodal.errors import InputError
from hydromodal.plant.compiled import (
    MODELS,
    N_PLANT_STATES,
    P_PS,
    Z_PL,
    Z_V,
    Z_X,
    clamp_current,
    plant_params,
    plant_step,
    substeps,
)
from hydromodal.plant.linear import loop_gain

# Rows of the output block
O_T, O_REF, O_FB, O_ERR, O_U, O_I, O_PL, O_V, O_A, O_X = range(10)
N_OUT = 10
FIELDS = (
    "time",
    "reference",
    "feedback",
    "error",
    "command",
    "valve_current",
    "load_pressure",
    "velocity",
    "acceleration",
    "position",
)
UNITS = ("s", "m", "m", "m", "V", "A", "Pa", "m/s", "m/s^2", "m")

MAX_DURATION_S = 3600.0


@njit(cache=True, error_model="numpy")
def run_block(cs, cp, z, pp, n_ticks, nsub, out, start):
    """Run ``n_ticks`` closed-loop ticks, writing columns ``start..`` of ``out``.

    Order per tick (DESIGN.md): read LVDT -> tick -> amplifier -> plant over one period.
    The columns hold the values at the tick instant; the command applies until the next.
    This is the pure-simulation loop (no supervisor, no faults): the rig's block loop in
    ``hydromodal.rig.simulated`` adds those around the same tick.
    """
    dt = cp.dt
    ps = pp[P_PS]
    for k in range(n_ticks):
        j = start + k
        t = cs.t
        lv = position_to_volts(z[Z_X], cp)
        u = tick(cs, cp, lv, ps, dt)
        i = clamp_current(amplifier(u, cp), pp)
        out[O_T, j] = t
        out[O_REF, j] = cs.ref
        out[O_FB, j] = cs.fb
        out[O_ERR, j] = cs.err
        out[O_U, j] = u
        out[O_I, j] = i
        out[O_PL, j] = z[Z_PL]
        out[O_V, j] = z[Z_V]
        out[O_X, j] = z[Z_X]
        out[O_A, j] = plant_step(z, pp, i, dt, nsub)


@dataclass
class SimResult:
    """Time series of one closed-loop run (SI units) and how it was made."""

    data: np.ndarray  #: shape (10, n): rows as :data:`FIELDS`
    config: RigConfig
    signal: Signal
    model: str
    sim_wall_s: float
    meta: dict = field(default_factory=dict)

    def __getattr__(self, name: str) -> np.ndarray:
        if name in FIELDS:
            return self.data[FIELDS.index(name)]
        raise AttributeError(name)

    def to_csv(self, path: str | Path) -> None:
        """Write every series as CSV with a unit row in the header names."""
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            names = [f"{n}_{u.replace('/', '_per_').replace('^', '')}"
                     for n, u in zip(FIELDS, UNITS, strict=True)]
            w.writerow(names)
            w.writerows(self.data.T.tolist())


def default_duration(cfg: RigConfig, sig: Signal) -> float:
    """Enough time to settle (ten closed-loop time constants) plus, for a sine, ten periods."""
    kl = loop_gain(cfg, cfg.controller.kp)
    tau = 1.0 / kl if kl > 0 else 1.0
    base = min(max(10.0 * tau, 0.2), 60.0)
    if sig.kind == "sine":
        return sig.start_s + base + 10.0 / sig.frequency_hz
    return sig.start_s + base


def simulate(
    cfg: RigConfig,
    sig: Signal,
    duration_s: float | None = None,
    model: str = "nonlinear",
) -> SimResult:
    """Simulate the controlled system from rest at the centre of the stroke.

    Parameters
    ----------
    cfg
        Validated rig configuration (controller gains and rate included).
    sig
        Generator settings.
    duration_s
        Simulated time; default from :func:`default_duration`.
    model
        ``"linear"`` (eq. 1.27-1.31) or ``"nonlinear"`` (eq. 1.52-1.56).
    """
    if model not in MODELS:
        raise InputError(f"--model must be one of {', '.join(MODELS)}, not {model!r}")
    sig.validate(cfg)
    if duration_s is None:
        duration_s = default_duration(cfg, sig)
    if not (math.isfinite(duration_s) and 0 < duration_s <= MAX_DURATION_S):
        raise InputError(f"duration {duration_s!r} s outside (0, {MAX_DURATION_S:g}] s")
    cp = controller_params(cfg, sig)
    pp = plant_params(cfg, model)
    n = int(round(duration_s * cfg.controller.rate_hz))
    out = np.empty((N_OUT, n))
    nsub = substeps(cfg)
    _warm_up(cp, pp, nsub)
    cs = controller_state()
    z = np.zeros(N_PLANT_STATES)
    z[Z_X] = sig.offset_m  # start at rest on the offset
    t0 = time.perf_counter()
    run_block(cs, cp, z, pp, n, nsub, out, 0)
    wall = time.perf_counter() - t0
    return SimResult(out, cfg, sig, model, wall, {"plant_substeps": nsub})


def _warm_up(cp: np.ndarray, pp: np.ndarray, nsub: int) -> None:
    """Compile (or load from cache) before timing."""
    run_block(controller_state(), cp.copy(), np.zeros(N_PLANT_STATES), pp.copy(), 1, nsub,
              np.empty((N_OUT, 1)), 0)


def simulate_solve_ivp(cfg: RigConfig, sig: Signal, duration_s: float,
                       model: str = "nonlinear", method: str = "DOP853", rtol: float = 1e-12,
                       atol: float = 1e-16) -> np.ndarray:
    """The same sampled-data loop with the plant solved by ``scipy.integrate.solve_ivp``.

    An independent integration of the same controller and plant right-hand side (one
    ``solve_ivp`` call per tick, command held): the accuracy reference of the tests and
    the speed peer of the benchmark.  Returns the piston position at each tick [m].
    """
    from scipy.integrate import solve_ivp

    from hydromodal.plant.compiled import rhs

    sig.validate(cfg)
    cp, pp, cs = controller_params(cfg, sig), plant_params(cfg, model), controller_state()
    dt = 1.0 / cfg.controller.rate_hz
    n = int(round(duration_s * cfg.controller.rate_hz))
    z, xs, dz = np.zeros(N_PLANT_STATES), np.empty(n), np.zeros(N_PLANT_STATES)
    z[Z_X] = sig.offset_m

    def f(_t, y, i):
        rhs(y, i, pp, dz)
        return dz.copy()

    for k in range(n):
        xs[k] = z[Z_X]
        u = tick(cs, cp, position_to_volts(z[Z_X], cp), pp[P_PS], dt)
        i = clamp_current(amplifier(u, cp), pp)
        z = solve_ivp(f, (0, dt), z, method=method, rtol=rtol, atol=atol, args=(i,)).y[:, -1]
    return xs


def with_gains(cfg: RigConfig, kp: float | None = None, ti: float | None = None,
               td: float | None = None) -> RigConfig:
    """Copy of ``cfg`` with other PID gains (validated)."""
    c = cfg.controller
    new_c = dataclasses.replace(
        c,
        kp=c.kp if kp is None else kp,
        ti_s=c.ti_s if ti is None else ti,
        td_s=c.td_s if td is None else td,
    )
    new = dataclasses.replace(cfg, controller=new_c)
    new.validate("gains")
    return new
