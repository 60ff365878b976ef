"""The digital twin of several exciters on one structure (issue 22, docs/model-notes.md §41).

N exciters, each with its own plant, sensor and amplifier truth, manifold and scheduled
faults (:mod:`hydromodal.rig.simulated`'s records, one row each), stand on one structure
whose modal states take the sum of their modal forces (``phi`` at each mount:
:func:`~hydromodal.plant.compiled.plant_step_multi`).  One compiled block loop,
:func:`run_group_block`, runs each sample: every exciter's read and controller tick (one
``cs``/``cp`` row each, its own gains and safety), the group's shared safety
(:func:`~hydromodal.control.tick.group_trip`: one trip stops all in that tick), every
amplifier and manifold, one plant step for all, the record.  The structure's field
conditions (ambient forces, drift, amplitude-dependent modes, damping coupling, the
fixture at the first mount, sensor noise and faults) are those of the one-exciter twin,
whose structure side this group reuses (:attr:`SimulatedRigGroup.base`).

Each exciter is a :class:`TwinPort` (a :class:`~hydromodal.rig.base.Rig`): its
controller arms it, makes it safe and injects its faults there; only the group runs
blocks.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numba import njit

from hydromodal.config import RigConfig
from hydromodal.control.tick import group_trip, tick
from hydromodal.errors import InputError, RigError
from hydromodal.faults import RIG_FAULTS
from hydromodal.plant.compiled import (
    actuator_force,
    exciter_work,
    plant_params,
    plant_state,
    plant_step_multi,
    rates_multi,
    substeps,
)
from hydromodal.plant.structure import Structure
from hydromodal.rig.base import N_RECORD, Block, Measurement, Rig, RigGroup, record_sample
from hydromodal.rig.simulated import (
    TWIN_STATE,
    SimulatedRig,
    apply_outputs,
    rig_read,
    schedule_fault,
    sensor_accelerations,
    twin_params,
)
from hydromodal.typed import new_record, stack_records

if TYPE_CHECKING:
    from hydromodal.typed import Record

#: rows of the per-exciter scratch of :func:`run_group_block` (values at the tick instant)
_V, _X, _PL, _MAN, _IMEAS, _PS = range(6)


@njit(cache=True, error_model="numpy")
def run_group_block(css, cps, zs, qm, pps, rss, rps, modes, phis, coupling, fld, fam,
                    shapes, n, nsub, work, ew, fw, acc0, cur, tmp, out, j0, waves, wave_len):
    """``n`` lockstep ticks of N exciters on one structure, recorded into ``out``
    ``(N, rows, n)`` from column ``j0`` on.

    Per sample: every exciter ``k`` reads its inputs (:func:`rig_read` on its rows) and
    ticks (``css[k]``, ``cps[k]``, its wave ``waves[k, :wave_len[k]]``); then
    :func:`group_trip` (a trip of one latches every other one before any output is
    applied); then every amplifier and manifold (:func:`apply_outputs`), one
    :func:`plant_step_multi` for all and the record: exciter ``k``'s
    :data:`~hydromodal.rig.base.RECORD_FIELDS` and its load cell (the force into the
    structure [N]) in ``out[k]``, the accelerometers (true values, ``shapes`` rows) in
    ``out[0]`` only (the caller adds noise and copies them).
    """
    nx = css.shape[0]
    dt = rps[0].dt
    per_tick = fam.shape[0] == n
    for j in range(n):
        t = rss[0].t
        for k in range(nx):
            z = zs[k]
            rs = rss[k]
            tmp[_V, k] = z.v
            tmp[_X, k] = z.x
            tmp[_PL, k] = z.pl
            lv, ps, cycle, estop, i_meas = rig_read(z, pps[k], rs, rps[k])
            tmp[_MAN, k] = 1.0 if rs.manifold else 0.0  # the relay's read-back at t
            tmp[_IMEAS, k] = i_meas
            tmp[_PS, k] = ps
            tick(css[k], cps[k], lv, ps, cycle, estop, waves[k, :wave_len[k]], i_meas)
        group_trip(css)
        for k in range(nx):
            cur[k] = apply_outputs(pps[k], rss[k], rps[k], css[k].u, css[k].manifold)
        jf = j if per_tick else 0
        jo = j0 + j
        for k in range(nx):  # the load cells: the forces before the step
            out[k, N_RECORD, jo] = -actuator_force(tmp[_V, k], tmp[_X, k], tmp[_PL, k],
                                                   pps[k])
        plant_step_multi(zs, qm, pps, modes, phis, coupling, fld, fam, jf, cur, dt, nsub,
                         work, ew, fw, acc0)
        for k in range(nx):
            record_sample(out[k], jo, t, css[k], css[k].u, tmp[_IMEAS, k], tmp[_PS, k],
                          tmp[_MAN, k], tmp[_X, k], tmp[_V, k], acc0[k], tmp[_PL, k])
            rss[k].t = t + dt
        sensor_accelerations(out[0], jo, shapes, qm)


@njit(cache=True, error_model="numpy")
def _truth(zs, qm, pps, modes, phis, coupling, fld, fam, ew, fw, work):
    """The exciters' load cells [N] into ``fw[0]`` (negated below) and the modal
    accelerations into ``work[0].qd`` at the state now (no current: they do not depend
    on it)."""
    y, dy = ew[0], ew[1]
    for k in range(zs.shape[0]):
        z = zs[k]
        y[k, 0], y[k, 1], y[k, 2], y[k, 3], y[k, 4] = z.v, z.x, z.pl, z.dq, z.q
        fw[2, k] = 0.0
    rates_multi(y, fw[2], pps, qm, modes, phis, coupling, fld, fam, 0, dy, work[0], fw[0],
                fw[1])


class SimulatedRigGroup(RigGroup):
    """Digital twin of N exciters on one structure (the structure's exciter points).

    Parameters
    ----------
    cfgs
        One configuration per exciter (each exciter's truth: plant, sensor, amplifier,
        manifold delay, LVDT noise), or one for all; one sample rate for all (one clock).
        The first one's ``simulated_rig.seed`` seeds the structure's noise and field.
    structure
        The structure, with one exciter point per exciter (``[[exciter]]``).
    model
        ``"nonlinear"`` (default) or ``"linear"`` (every exciter).
    faults
        ``{exciter name or index: [(kind, time_s[, value]), ...]}`` (kinds of
        :data:`~hydromodal.faults.RIG_FAULTS`, as :class:`SimulatedRig`'s).
    manifold_open, start_m
        As :class:`SimulatedRig`'s, for every exciter.
    """

    def __init__(self, cfgs: RigConfig | list[RigConfig], structure: Structure,
                 model: str = "nonlinear", faults: dict | None = None,
                 manifold_open: bool = False, start_m: float = 0.0) -> None:
        names = structure.exciter_points
        nx = len(names)
        cfgs = [cfgs] * nx if isinstance(cfgs, RigConfig) else list(cfgs)
        if len(cfgs) != nx:
            raise InputError(f"structure {structure.name!r} has {nx} exciter points "
                             f"({', '.join(names)}) but {len(cfgs)} configurations were "
                             "given")
        rates = sorted({c.controller.rate_hz for c in cfgs})
        if len(rates) > 1:
            raise InputError(f"the exciters of one group run on one clock: controller."
                             f"rate_hz differs ({', '.join(f'{r:g}' for r in rates)} Hz)")
        self.names = names
        self.cfgs = cfgs
        self.structure = structure
        self.model = model
        self.rate_hz = cfgs[0].controller.rate_hz
        self.dt = 1.0 / self.rate_hz
        # the structure side (modes, sensors, field conditions, noise) and exciter 0
        self.base = b = SimulatedRig(cfgs[0], model, structure=structure,
                                     manifold_open=manifold_open, start_m=start_m)
        self.nsub = max(b.nsub, *[substeps(c) for c in cfgs])
        pps = [plant_params(c, model) for c in cfgs]
        rss = []
        for pp in pps:
            rs = new_record(TWIN_STATE)
            rs.manifold_cmd = rs.manifold = manifold_open
            pp.oil = manifold_open
            rss.append(rs)
        self.pps, self.pp_rows = stack_records(pps)
        self.zs, self.z_rows = stack_records([plant_state(start_m) for _ in cfgs])
        self.rss, self.rs_rows = stack_records(rss)
        self.rps, self.rp_rows = stack_records([twin_params(c) for c in cfgs])
        # exciter 0 of the base is row 0: its drift grid and time are the group's
        b.pp, b.z, b.rs, b.rp = self.pp_rows[0], self.z_rows[0], self.rs_rows[0], \
            self.rp_rows[0]
        self.phis = np.ascontiguousarray(structure.mount_shapes())
        self.ew, self.fw = exciter_work(nx)
        self.acc0, self.cur, self.tmp = np.zeros(nx), np.zeros(nx), np.zeros((6, nx))
        self.sensor_fields = tuple(f"acc_{s.name}" for s in structure.sensors)
        self.extra_fields = ("force", *self.sensor_fields)
        self.extra_units = ("N", *["m/s^2"] * len(structure.sensors))
        self.faults: list[tuple[str, str, float]] = []
        self.ports = tuple(TwinPort(self, k) for k in range(nx))
        #: the per-sample path: each port's command and manifold of this sample
        self._pending_u, self._pending_man = np.zeros(nx), np.zeros(nx, bool)
        self._read_cache: tuple[float, tuple] | None = None
        self._fam1 = np.zeros((1, len(structure.modes)))
        for who, fs in (faults or {}).items():
            for f in fs:
                self.inject(who, *f)

    # ---- state --------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        """Simulated time [s] (every exciter's)."""
        return self.rs_rows[0].t

    def index(self, exciter: str | int) -> int:
        """The index of an exciter given by name or index."""
        return self.structure.exciter_index(exciter)

    def inject(self, exciter: str | int, kind: str, time_s: float,
               value: float | None = None) -> None:
        """Schedule a fault on one exciter (as :meth:`SimulatedRig.inject`)."""
        k = self.index(exciter)
        if kind not in RIG_FAULTS:
            raise InputError(f"unknown rig fault {kind!r} (known: {', '.join(RIG_FAULTS)})")
        schedule_fault(self.rp_rows[k].fault, kind, time_s, value)
        self.faults.append((self.names[k], kind, time_s))

    def structure_truth(self) -> tuple[np.ndarray, np.ndarray]:
        """Every load cell [N] ``(N,)`` and the accelerometers' true values ``(S,)``
        [m/s^2] at the state now (what :meth:`run_block` records for the tick at this
        instant)."""
        b = self.base
        if b.field_on:
            b._apply_drift()
        _truth(self.zs, b.qm, self.pps, b.modes, self.phis, b.coupling, b.fld,
               b._forces_now(), self.ew, self.fw, b.work)
        return -self.fw[0].copy(), b.shapes @ b.work[0]["qd"]

    def structure_reading(self) -> tuple[np.ndarray, np.ndarray]:
        """The load cells [N] and the accelerometers [m/s^2] at the state now, as the
        per-sample path reads them (:meth:`SimulatedRig.structure_reading`: the sensors'
        noise from a generator of its own), once per sample."""
        t = self.time_s
        if self._read_cache is not None and self._read_cache[0] == t:
            return self._read_cache[1]
        forces, acc = self.structure_truth()
        b = self.base
        acc = acc[:, None]
        draws = b._rng_ps.standard_normal((acc.shape[0], 1)) if b.noise.any() else None
        b._measure(acc, t, draws)
        out = (forces, acc[:, 0].copy())
        self._read_cache = (t, out)
        return out

    def step(self) -> None:
        """Every port's command and manifold of this sample at once (the amplifiers, the
        manifold valves), one plant step for all, the next sample."""
        b = self.base
        for k in range(len(self.names)):
            self.cur[k] = apply_outputs(self.pp_rows[k], self.rs_rows[k], self.rp_rows[k],
                                        float(self._pending_u[k]),
                                        bool(self._pending_man[k]))
        fam = b._no_forces
        if b.field_on:
            b._apply_drift()
            if b.ambient is not None:
                self._fam1[0] = b.ambient.take(1)[:, 0]
                fam = self._fam1
        plant_step_multi(self.zs, b.qm, self.pps, b.modes, self.phis, b.coupling, b.fld, fam,
                         0, self.cur, self.dt, self.nsub, b.work, self.ew, self.fw,
                         self.acc0)
        for rs in self.rs_rows:
            rs.t += self.dt

    # ---- blocks -------------------------------------------------------------------------
    def run_block(self, css: np.ndarray, cps: np.ndarray, n: int, waves: np.ndarray,
                  wave_len: np.ndarray) -> list[Block]:
        nx = len(self.names)
        if css.shape != (nx,) or cps.shape != (nx,):
            raise ValueError(f"one controller state and settings row per exciter ({nx})")
        out = np.empty((nx, len(self.record_fields), n))
        b = self.base
        sens = out[0, N_RECORD + 1:]
        if b.field_on:
            t0 = self.time_s
            j = 0
            while j < n:
                b._apply_drift()
                m = min(n - j, b._ticks_to_drift_update())
                fam = (np.ascontiguousarray(b.ambient.take(m).T) if b.ambient is not None
                       else b._no_forces)
                self._run(css, cps, m, fam, out, j, waves, wave_len)
                j += m
            draws = (b._rng.standard_normal((b.noise.size, n)) if b.noise.any() else None)
            b._measure(sens, t0, draws)
        else:
            self._run(css, cps, n, b._no_forces, out, 0, waves, wave_len)
            if b.noise.any():
                sens += b.noise[:, None] * b._rng.standard_normal((b.noise.size, n))
        out[1:, N_RECORD + 1:] = sens  # one set of accelerometers, in every block
        return [Block(out[k], self.record_fields) for k in range(nx)]

    def _run(self, css, cps, n, fam, out, j0, waves, wave_len) -> None:
        b = self.base
        run_group_block(css, cps, self.zs, b.qm, self.pps, self.rss, self.rps, b.modes,
                        self.phis, b.coupling, b.fld, fam, b.shapes, n, self.nsub, b.work,
                        self.ew, self.fw, self.acc0, self.cur, self.tmp, out, j0, waves,
                        wave_len)


class TwinPort(Rig):
    """One exciter of a :class:`SimulatedRigGroup`: the rig its controller arms, makes
    safe and injects faults into.  It runs no block alone (the group does)."""

    fault_kinds = RIG_FAULTS

    def __init__(self, group: SimulatedRigGroup, k: int) -> None:
        self.group = group
        self.k = k
        self.name = group.names[k]
        self.rate_hz = group.rate_hz
        self.extra_fields = group.extra_fields
        self.extra_units = group.extra_units

    @property
    def rs(self) -> Record:
        return self.group.rs_rows[self.k]

    @property
    def time_s(self) -> float:
        return self.rs.t

    @property
    def manifold_open(self) -> bool:
        """Physical manifold state of this exciter (after its delay)."""
        return self.rs.manifold

    @property
    def position_m(self) -> float:
        """True piston position of this exciter [m]."""
        return self.group.z_rows[self.k].x

    def open(self) -> None:
        self.group.open()
        self.is_open = True

    def settle_after_manifold_s(self) -> float:
        return max(0.3, 2 * self.group.rp_rows[self.k].manifold_delay_s)

    def read(self) -> Measurement:
        """This exciter's inputs at the state now (the per-sample path: no time passes
        until the group's :meth:`SimulatedRigGroup.step`)."""
        g, k = self.group, self.k
        lv, ps, cycle, estop, i_meas = rig_read(g.z_rows[k], g.pp_rows[k], self.rs,
                                                g.rp_rows[k])
        forces, acc = g.structure_reading()
        return Measurement(self.time_s, lv, ps, cycle, i_meas, self.manifold_open,
                           bool(estop), (float(forces[k]), *map(float, acc)))

    def write(self, command_v: float, manifold_on: bool) -> None:
        """This exciter's command and manifold of this sample; applied, with every other
        exciter's, by the group's :meth:`SimulatedRigGroup.step`."""
        self.group._pending_u[self.k] = command_v
        self.group._pending_man[self.k] = manifold_on

    def run_block(self, cs, cp, n, wave=None):
        raise RigError(f"exciter {self.name!r} is one of a lockstep group: run it through "
                       "its ControllerGroup, never alone")

    def safe(self) -> None:
        """0 V and the manifold commanded closed (no time passes)."""
        rs = self.rs
        rs.manifold_cmd = False
        rs.manifold_cmd_t = rs.t
        rs.u = 0.0
        self.armed = False

    def inject(self, kind: str, time_s: float, value: float | None = None) -> None:
        self.group.inject(self.k, kind, time_s, value)

