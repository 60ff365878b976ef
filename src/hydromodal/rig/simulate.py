"""Closed-loop simulation: a thin façade over the twin's one block loop.

:func:`simulate` puts the controller (safety off, CONTROL, manifold and valve on) on a
fresh :class:`~hydromodal.rig.simulated.SimulatedRig` with the manifold open and runs
the whole duration in one compiled call of :func:`hydromodal.rig.simulated.run_block` —
the same loop, plant and record layout as every supervised run.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hydromodal.config import RigConfig
from hydromodal.control.acquisition import position_to_volts
from hydromodal.control.params import Signal, controller_params, controller_state
from hydromodal.control.tick import amplifier, tick
from hydromodal.errors import InputError
from hydromodal.plant.compiled import MODELS, clamp_current, exciter_rates
from hydromodal.plant.linear import loop_gain
from hydromodal.rig.base import RECORD_FIELDS, RECORD_UNITS
from hydromodal.rig.simulated import SimulatedRig

FIELDS = RECORD_FIELDS
UNITS = RECORD_UNITS

MAX_DURATION_S = 3600.0


@dataclass
class SimResult:
    """Time series of one closed-loop run (SI units) and how it was made."""

    data: np.ndarray  #: shape (16, n): rows as :data:`FIELDS`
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
    n = int(round(duration_s * cfg.controller.rate_hz))
    _warm_up(cfg, cp, model)
    rig = SimulatedRig(cfg, model, manifold_open=True, start_m=sig.offset_m)
    t0 = time.perf_counter()
    out = rig.run_block(controller_state(), cp, n)
    wall = time.perf_counter() - t0
    return SimResult(out, cfg, sig, model, wall, {"plant_substeps": rig.nsub})


_WARM: set[str] = set()


def _warm_up(cfg: RigConfig, cp: np.ndarray, model: str) -> None:
    """Compile (or load from cache) before timing, once per process: the compiled loop
    depends on the argument types only, which every plain simulation shares."""
    if model in _WARM:
        return
    SimulatedRig(cfg, model, manifold_open=True).run_block(controller_state(), cp.copy(), 1)
    _WARM.add(model)


def simulate_solve_ivp(cfg: RigConfig, sig: Signal, duration_s: float,
                       model: str = "nonlinear", method: str = "DOP853", rtol: float = 1e-12,
                       atol: float = 1e-16) -> np.ndarray:
    """The same sampled-data loop with the plant solved by ``scipy.integrate.solve_ivp``.

    An independent integration of the same controller and plant right-hand side (one
    ``solve_ivp`` call per tick, command held): the accuracy reference of the tests and
    the speed peer of the benchmark.  Returns the piston position at each tick [m].
    """
    from scipy.integrate import solve_ivp

    sig.validate(cfg)
    cp, cs = controller_params(cfg, sig), controller_state()
    twin = SimulatedRig(cfg, model, manifold_open=True)
    pp, rp = twin.pp, twin.rp
    dt = 1.0 / cfg.controller.rate_hz
    n = int(round(duration_s * cfg.controller.rate_hz))
    xs, dy = np.empty(n), np.zeros(5)
    y = np.array([0.0, sig.offset_m, 0.0, 0.0, 0.0])  # (v, x, Pl, dQ, Q) of eq. 1.25

    def f(_t, y, i):
        exciter_rates(y, i, pp, dy)
        return dy.copy()

    for k in range(n):
        x = y[1]
        xs[k] = x
        u = tick(cs, cp, position_to_volts(x, rp.acq), pp.ps, dt)
        i = clamp_current(amplifier(u, rp.amp), pp)
        y = solve_ivp(f, (0, dt), y, method=method, rtol=rtol, atol=atol, args=(i,)).y[:, -1]
    return xs


def with_gains(cfg: RigConfig, kp: float | None = None, ti: float | None = None,
               td: float | None = None) -> RigConfig:
    """Copy of ``cfg`` with other PID gains (validated); they are then ``"fixed"``:
    another load mass no longer changes them."""
    c = cfg.controller
    new_c = dataclasses.replace(
        c,
        gain_set="fixed",
        kp=c.kp if kp is None else kp,
        ti_s=c.ti_s if ti is None else ti,
        td_s=c.td_s if td is None else td,
    )
    new = dataclasses.replace(cfg, controller=new_c)
    new.validate("gains")
    return new
