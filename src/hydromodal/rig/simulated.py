"""The embedded digital twin: the plant of ``hydromodal.plant`` behind the rig interface.

One compiled block loop (:func:`run_block`) serves every simulated path — the
supervised rig, the pure closed-loop simulation of ``rig.simulate`` (tuning,
``hydromodal simulate``) and the exciter on a structure for the EMA: read -> tick ->
amplifier -> plant over one period -> record, with the structure coupling an option of
the one plant (no modes: the exciter on a rigid foundation).  :meth:`SimulatedRig.read`
and :meth:`SimulatedRig.write` give the same physics one sample at a time, for the
hardware-like runner.

The twin measures and drives with its **own** truth — LVDT sensitivity and conditioner
range, servo-amplifier gain and ranges, taken from the configuration it was built with
— never with the controller's settings, so a wrong range typed into the controller
shows on the twin as it would on the rig.  It models the manifold valve with its
delay, an optional LVDT noise, a shunt measurement of the valve current, and injects
faults at given times (``estop``, ``lvdt-loss``/``lvdt-rail``, ``lvdt-stuck``,
``lvdt-nan``, ``pressure-drop``, ``valve-stuck``, ``overrun``).

Each recorded column holds the values at one tick instant ``t``: the plant's truth
before the step, the inputs read at ``t`` (among them the valve current the shunt
measures and the manifold relay's read-back, both still those of the previous
command), the tick's outputs, and the accelerations at ``t`` with this tick's current
applied; the same on the block and on the per-sample path.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numba import njit

from hydromodal.config import RigConfig
from hydromodal.control.acquisition import ACQ_PARAMS, position_to_volts
from hydromodal.control.params import set_amplifier, set_transducer
from hydromodal.control.tick import AMP_PARAMS, amplifier, tick
from hydromodal.faults import RIG_FAULTS
from hydromodal.plant.compiled import (
    NO_COUPLING,
    NO_MODES,
    actuator_force,
    clamp_current,
    field_terms,
    modal_state,
    plant_params,
    plant_state,
    plant_step,
    plant_work,
    rhs,
    substeps,
)
from hydromodal.plant.structure import Structure
from hydromodal.rig.base import N_RECORD, Measurement, Rig, record_sample
from hydromodal.typed import new_record

if TYPE_CHECKING:
    from hydromodal.typed import Record

#: what a scheduled LVDT fault does to the reading (``rp.fault.lvdt``)
LVDT_OK, LVDT_RAIL, LVDT_STUCK, LVDT_NAN = 0, 1, 2, 3
LVDT_FAULTS = {"lvdt-loss": LVDT_RAIL, "lvdt-rail": LVDT_RAIL, "lvdt-stuck": LVDT_STUCK,
               "lvdt-nan": LVDT_NAN}
assert set(LVDT_FAULTS) <= set(RIG_FAULTS)

#: the twin's scheduled faults (``rp.fault``): start times [s] (inf: never) and values
TWIN_FAULTS = np.dtype([
    ("estop_t", np.float64),  # the hardware E-stop line pressed
    ("lvdt_t", np.float64),  # the LVDT reading fails ...
    ("lvdt", np.int8),  # ... as LVDT_RAIL, LVDT_STUCK or LVDT_NAN
    ("pdrop_t", np.float64),  # the supply pressure drops ...
    ("pdrop_pa", np.float64),  # ... to this [Pa]
    ("stuck_t", np.float64),  # the servovalve spool sticks
    ("overrun_t", np.float64),  # one sample period overruns ...
    ("overrun_s", np.float64),  # ... to this [s]
], align=True)

#: the twin's truth (``rp``): its own sensor and amplifier, in the controller's own record
#: types so that one :func:`~hydromodal.control.acquisition.position_to_volts` and one
#: :func:`~hydromodal.control.tick.amplifier` serve both sides
TWIN_PARAMS = np.dtype([
    ("dt", np.float64),  # sample period [s]
    ("acq", ACQ_PARAMS),  # LVDT + conditioner: sensitivity, range, rail (eq. 2.10)
    ("amp", AMP_PARAMS),  # servo amplifier (eq. 2.11)
    ("manifold_delay_s", np.float64),  # the manifold valve follows its command after this
    ("noise_v", np.float64),  # LVDT noise [V rms] (0: none)
    ("ps_nominal", np.float64),  # supply minus return pressure [Pa]
    ("fault", TWIN_FAULTS),
], align=True)

#: the twin's state (``rs``)
TWIN_STATE = np.dtype([
    ("t", np.float64),  # twin time [s]
    ("manifold_cmd", np.bool_),  # the manifold relay's command ...
    ("manifold_cmd_t", np.float64),  # ... last changed at this time [s]
    ("manifold", np.bool_),  # the manifold valve's physical state (after its delay)
    ("lvdt_held", np.bool_),  # an lvdt-stuck fault froze the reading ...
    ("lvdt_held_v", np.float64),  # ... at this [V]
    ("overrun_done", np.bool_),  # the scheduled overrun has happened
    ("u", np.float64),  # command applied [V]
    ("i", np.float64),  # valve current flowing now [A] (what the shunt measures)
], align=True)


@njit(cache=True, error_model="numpy")
def _seed(seed):
    np.random.seed(seed)  # noqa: NPY002 (numba keeps its own legacy-API generator)


@njit(cache=True, error_model="numpy")
def rig_read(z, pp, rs, rp):
    """Sample the inputs: ``(lvdt_v, supply_pa, cycle_s, estop_in, valve_i)``.

    Applies the scheduled faults (``estop`` presses the hardware E-stop line of the
    electrical box).
    """
    t = rs.t
    f = rp.fault
    half = 0.5 * rp.dt
    estop = t >= f.estop_t - half
    if t >= f.stuck_t - half:
        pp.stuck = True
    ps = rp.ps_nominal
    if t >= f.pdrop_t - half:
        ps = f.pdrop_pa
    pp.ps = ps
    lv = position_to_volts(z.x, rp.acq)
    if rp.noise_v > 0.0:
        lv += rp.noise_v * np.random.standard_normal()  # noqa: NPY002
    if t >= f.lvdt_t - half:
        if f.lvdt == LVDT_RAIL:
            lv = rp.acq.lv_max + 0.5  # broken wire: conditioner output to its rail
        elif f.lvdt == LVDT_STUCK:
            if not rs.lvdt_held:
                rs.lvdt_held = True
                rs.lvdt_held_v = lv
            lv = rs.lvdt_held_v
        elif f.lvdt == LVDT_NAN:
            lv = math.nan
    cycle = rp.dt
    if t >= f.overrun_t - half and not rs.overrun_done:
        rs.overrun_done = True
        cycle = f.overrun_s
    return lv, ps, cycle, estop, rs.i


@njit(cache=True, error_model="numpy")
def apply_outputs(pp, rs, rp, u, manifold_cmd):
    """Manifold valve (following its command after ``rp.manifold_delay_s``) and servo
    amplifier; returns the valve current [A]."""
    t = rs.t
    if manifold_cmd != rs.manifold_cmd:
        rs.manifold_cmd = manifold_cmd
        rs.manifold_cmd_t = t
    if rs.manifold != rs.manifold_cmd and \
            t - rs.manifold_cmd_t >= rp.manifold_delay_s - 0.5 * rp.dt:
        rs.manifold = rs.manifold_cmd
    pp.oil = rs.manifold
    i = clamp_current(amplifier(u, rp.amp), pp)
    rs.u = u
    rs.i = i
    return i


@njit(cache=True, inline="always", error_model="numpy")
def sensor_accelerations(out, j, shapes, qm):
    """The accelerometers' true values at tick ``j``: the shapes (rows) times the modal
    accelerations :func:`~hydromodal.plant.compiled.plant_step` left in ``qm.qdd``."""
    for k in range(shapes.shape[0]):
        a = 0.0
        for r in range(shapes.shape[1]):
            a += shapes[k, r] * qm[r].qdd
        out[N_RECORD + 1 + k, j] = a


@njit(cache=True, error_model="numpy")
def run_block(cs, cp, z, qm, pp, rs, rp, modes, coupling, fld, fam, shapes, n, nsub, work,
              out, j0, wave=None):
    """``n`` ticks of read -> tick -> amplifier -> plant on the twin, recorded into ``out``
    from its column ``j0`` on.

    ``out`` rows: :data:`~hydromodal.rig.base.RECORD_FIELDS`, then — when the twin
    stands on a structure (``modes`` has rows) — the load-cell force into the structure
    [N] and one acceleration per sensor [m/s^2] (``shapes`` rows; noise-free: the
    accelerometers' noise and faults are added per block by
    :meth:`SimulatedRig.run_block`).  ``fam`` are the ambient modal forces [N], one row
    per tick ``(n, R)``, or one row held over the block (none: zeros).
    """
    dt = rp.dt
    extra = out.shape[0] > N_RECORD
    per_tick = fam.shape[0] == n
    for j in range(n):
        t = rs.t
        v, x, pl = z.v, z.x, z.pl
        lv, ps, cycle, estop, i_meas = rig_read(z, pp, rs, rp)
        man = rs.manifold  # the relay's read-back at t
        u = tick(cs, cp, lv, ps, cycle, estop, wave, i_meas)
        i = apply_outputs(pp, rs, rp, u, cs.manifold)
        if extra:
            fa = actuator_force(v, x, pl, pp)
        # (no conditional expression inside a call's arguments: numba would hold the
        # arrays before it across the branch, one incref/decref pair each per tick)
        jf = j if per_tick else 0
        acc = plant_step(z, qm, pp, modes, coupling, fld, fam, jf, i, dt, nsub, work)
        jo = j0 + j
        man_v = 1.0 if man else 0.0
        record_sample(out, jo, t, cs, u, i_meas, ps, man_v, x, v, acc, pl)
        if extra:
            out[N_RECORD, jo] = -fa  # load cell: the force into the structure
            sensor_accelerations(out, jo, shapes, qm)
        rs.t = t + dt


def twin_params(cfg: RigConfig) -> Record:
    """The twin's truth (sensor, amplifier, rate) and no scheduled fault."""
    rp = new_record(TWIN_PARAMS)
    rp.dt = 1.0 / cfg.controller.rate_hz
    set_transducer(rp.acq, cfg)
    set_amplifier(rp.amp, cfg)
    rp.manifold_delay_s = cfg.simulated_rig.manifold_delay_s
    rp.noise_v = cfg.simulated_rig.lvdt_noise_v
    rp.ps_nominal = cfg.hydraulics.supply_pressure_pa - cfg.hydraulics.return_pressure_pa
    f = rp.fault
    f.estop_t = f.lvdt_t = f.pdrop_t = f.stuck_t = f.overrun_t = math.inf
    f.lvdt = LVDT_OK
    f.pdrop_pa = 10.0e6
    f.overrun_s = 0.2
    return rp


def schedule_fault(f: Record, kind: str, time_s: float, value: float | None = None) -> None:
    """Schedule the fault ``kind`` at ``time_s`` in ``f``, a twin's :data:`TWIN_FAULTS`
    record (``rp.fault``): its start time and value."""
    if kind not in RIG_FAULTS:
        raise ValueError(f"unknown rig fault {kind!r}")
    if kind == "estop":
        f.estop_t = time_s
    elif kind in LVDT_FAULTS:
        f.lvdt_t = time_s
        f.lvdt = LVDT_FAULTS[kind]
    elif kind == "pressure-drop":
        f.pdrop_t = time_s
        if value is not None:
            f.pdrop_pa = value
    elif kind == "valve-stuck":
        f.stuck_t = time_s
    elif kind == "overrun":
        f.overrun_t = time_s
        if value is not None:
            f.overrun_s = value


class SimulatedRig(Rig):
    """Digital twin of the rig (the embedded default).

    Parameters
    ----------
    cfg
        The rig's truth: plant, sensor and amplifier, manifold delay, LVDT noise.  The
        controller's settings are its own; the twin never reads them.
    model
        ``"nonlinear"`` (default) or ``"linear"``.
    faults
        ``[(kind, time_s), ...]`` or ``[(kind, time_s, value), ...]`` with a kind of
        :data:`RIG_FAULTS`; ``value`` is the dropped pressure [Pa] for
        ``pressure-drop`` (default 10 MPa) and the stall [s] for ``overrun``
        (default 0.2 s).
    structure
        Stand the exciter on this structure (reaction-mass exciter): the record gains
        the load cell and one accelerometer per sensor (:attr:`extra_fields`).  Its
        field conditions (``structure.has_field``: ambient forces, amplitude-dependent
        modes, damping coupling, fixture mass, drift, sensor faults) are simulated,
        seeded by ``cfg.simulated_rig.seed`` (docs/model-notes.md §34).
    manifold_open
        Start with oil supplied (pure simulation); otherwise the manifold is closed until
        the controller opens it.
    start_m
        Initial piston position [m] (at rest).
    """

    fault_kinds = RIG_FAULTS

    def __init__(self, cfg: RigConfig, model: str = "nonlinear",
                 faults: list[tuple] | None = None, structure: Structure | None = None,
                 manifold_open: bool = False, start_m: float = 0.0) -> None:
        self.cfg = cfg
        self.rate_hz = cfg.controller.rate_hz
        self.dt = 1.0 / self.rate_hz
        self.model = model
        self.pp = plant_params(cfg, model)
        self.nsub = substeps(cfg)
        self.structure = structure
        self.field_on = structure is not None and structure.has_field
        if structure is None:
            self.modes, self.shapes, self.noise = NO_MODES, np.zeros((0, 0)), np.zeros(0)
        else:
            self.modes = structure.modal_array()
            self.shapes = structure.shape_matrix()
            self.noise = np.array([s.noise_density * math.sqrt(self.rate_hz / 2.0)
                                   for s in structure.sensors])
            # the structure's fastest mode must be resolved by the plant's steps as well
            wmax = float(np.max(self.modes["omega"]))
            self.nsub = max(self.nsub, math.ceil(wmax / self.rate_hz / 0.5))
            self.extra_fields = ("force", *[f"acc_{s.name}" for s in structure.sensors])
            self.extra_units = ("N", *["m/s^2"] * len(structure.sensors))
        nr = self.modes.shape[0]
        self.z = plant_state(start_m)
        self.qm = modal_state(nr)
        self.coupling, self.fld = NO_COUPLING, field_terms()  # the ideal structure
        self._no_forces = np.zeros((1, nr))  # no ambient forces
        self.work = plant_work(nr)
        self._dz, self._dqm = plant_state(), modal_state(nr)  # rates at the state now
        self.rs = new_record(TWIN_STATE)
        if manifold_open:
            self.rs.manifold_cmd = self.rs.manifold = True
        self.pp.oil = self.rs.manifold
        self.rp = twin_params(cfg)
        self.faults: list[tuple[str, float]] = []
        for f in faults or []:
            self.inject(*f)
        _seed(cfg.simulated_rig.seed)
        self._rng = np.random.default_rng(cfg.simulated_rig.seed)
        if structure is not None:
            seed = cfg.simulated_rig.seed
            # the per-sample path draws its sensor noise apart, so that reading one sample
            # (arming) leaves the block path's noise as it was
            self._rng_ps = np.random.default_rng([seed, 19, 3])
            self._read_cache: tuple[float, tuple] | None = None
            self.chain = None
        if self.field_on:
            self._init_field(structure, cfg.simulated_rig.seed)

    # ---- field conditions (issue 19) -------------------------------------------------------
    #: the drift updates the modal parameters on this grid of twin time [s]
    DRIFT_UPDATE_S = 1.0

    def _init_field(self, st: Structure, seed: int) -> None:
        from hydromodal.plant.field import (
            AmbientStream,
            SensorChain,
            field_arrays,
            stationary_modal_state,
        )

        self.seed = seed
        self.coupling, self.fld = field_arrays(st)
        self.modes0 = self.modes.copy()
        fc = st.field
        self.drift = fc.drift if fc is not None else None
        self.ambient = None
        if fc is not None and fc.ambient:
            phi = np.array([[m.shape[a.point] for a in fc.ambient] for m in st.modes])
            self.ambient = AmbientStream(fc.ambient, phi, self.rate_hz, seed)
            self.qm[:] = stationary_modal_state(st, self.rate_hz, seed)
        faults = [s.fault for s in st.sensors]
        self.chain = SensorChain(faults, self.rate_hz, seed) if any(faults) else None
        self._drift_t = math.nan
        self._apply_drift()

    def _apply_drift(self) -> None:
        """Modal frequencies and damping at the drift grid point at or before now."""
        if self.drift is None:
            return
        tg = math.floor(self.time_s / self.DRIFT_UPDATE_S + 1e-9) * self.DRIFT_UPDATE_S
        if tg == self._drift_t:
            return
        self._drift_t = tg
        ff, fz = self.drift.factors(tg, self.seed)
        self.modes["omega"] = self.modes0["omega"] * ff
        self.modes["zeta"] = self.modes0["zeta"] * fz
        if self.coupling.size:
            from hydromodal.plant.field import coupling_matrix, coupling_pairs

            self.coupling = coupling_pairs(
                coupling_matrix(self.structure, self.modes["omega"]), self.modes)

    def _ticks_to_drift_update(self) -> int:
        if self.drift is None:
            return 1 << 62
        nxt = (math.floor(self.time_s / self.DRIFT_UPDATE_S + 1e-9) + 1) * self.DRIFT_UPDATE_S
        return max(1, round((nxt - self.time_s) / self.dt))

    def _measure(self, acc: np.ndarray, t0: float, draws: np.ndarray | None) -> None:
        """Sensor noise and faults on the true accelerations ``(S, n)`` (in place)."""
        noise = None if draws is None else self.noise[:, None] * draws
        if self.chain is not None:
            self.chain.apply(acc, t0, noise)
        elif noise is not None:
            acc += noise

    def _forces_now(self) -> np.ndarray:
        """The ambient modal forces of the tick at this instant, ``(1, R)``, not taken."""
        if self.field_on and self.ambient is not None:
            return np.ascontiguousarray(self.ambient.peek())[None, :]
        return self._no_forces

    def structure_truth(self) -> tuple[float, np.ndarray]:
        """The load cell's force into the structure [N] and the accelerometers' true
        values ``(S,)`` [m/s^2] at the twin's state now: the plant's own modal
        accelerations (:func:`~hydromodal.plant.compiled.rhs`; they depend on the state
        only), what :meth:`run_block` records for the tick at this instant."""
        if self.field_on:
            self._apply_drift()  # the parameters the tick at this instant runs with
        z = self.z
        rhs(z, self.qm, 0.0, self.pp, self.modes, self.coupling, self.fld,
            self._forces_now(), 0, self._dz, self._dqm)
        fa = actuator_force(z.v, z.x, z.pl, self.pp)
        return float(-fa), self.shapes @ self._dqm["qd"]

    def structure_reading(self) -> tuple[float, ...]:
        """The load cell [N] and the accelerometers [m/s^2] at the twin's state now (the
        per-sample path: what :meth:`run_block` records for the tick at this instant,
        with the sensors' noise drawn from a generator of its own)."""
        t = self.time_s
        if self._read_cache is not None and self._read_cache[0] == t:
            return self._read_cache[1]
        force, acc = self.structure_truth()
        acc = acc[:, None]
        draws = self._rng_ps.standard_normal((acc.shape[0], 1)) if self.noise.any() else None
        self._measure(acc, t, draws)
        out = (force, *map(float, acc[:, 0]))
        self._read_cache = (t, out)
        return out

    def inject(self, kind: str, time_s: float, value: float | None = None) -> None:
        """Schedule a fault on the twin."""
        schedule_fault(self.rp.fault, kind, time_s, value)
        self.faults.append((kind, time_s))

    def settle_after_manifold_s(self) -> float:
        """At least 0.3 s, and twice the twin's manifold delay."""
        return max(0.3, 2 * self.rp.manifold_delay_s)

    @property
    def time_s(self) -> float:
        """Simulated time [s]."""
        return self.rs.t

    @property
    def manifold_open(self) -> bool:
        """Physical manifold state (after its delay)."""
        return self.rs.manifold

    @property
    def position_m(self) -> float:
        """True piston position [m]."""
        return self.z.x

    # ---- per-sample interface (hardware-like) --------------------------------------------
    def read(self) -> Measurement:
        lv, ps, cycle, estop, i_meas = rig_read(self.z, self.pp, self.rs, self.rp)
        extra = self.structure_reading() if self.structure is not None else ()
        return Measurement(self.time_s, lv, ps, cycle, i_meas, self.manifold_open,
                           bool(estop), extra)

    def write(self, command_v: float, manifold_on: bool) -> None:
        """Apply the command and the manifold, advance the plant by one period."""
        i = apply_outputs(self.pp, self.rs, self.rp, command_v, bool(manifold_on))
        fam = self._no_forces
        if self.field_on:
            self._apply_drift()
            if self.ambient is not None:
                fam = np.ascontiguousarray(self.ambient.take(1)[:, 0])[None, :]
        plant_step(self.z, self.qm, self.pp, self.modes, self.coupling, self.fld, fam, 0,
                   i, self.dt, self.nsub, self.work)
        self.rs.t += self.dt

    def safe(self) -> None:
        """0 V and the manifold commanded closed, without advancing the twin's time."""
        rs = self.rs
        rs.manifold_cmd = False
        rs.manifold_cmd_t = rs.t
        rs.u = 0.0
        self.armed = False

    # ---- compiled fast path ---------------------------------------------------------------
    def run_block(self, cs: Record, cp: Record, n: int,
                  wave: np.ndarray | None = None) -> np.ndarray:
        out = np.empty((len(self.record_fields), n))
        if self.field_on:
            return self.new_block(self._run_block_field(cs, cp, n, wave, out))
        self._run(cs, cp, n, self._no_forces, out, 0, wave)
        if self.noise.any():
            # accelerometer noise, white, one draw per sample: vectorised here, where
            # numpy's ziggurat is ~4x cheaper than numba's generator inside the loop
            out[N_RECORD + 1:] += self.noise[:, None] * self._rng.standard_normal(
                (self.noise.size, n))
        return self.new_block(out)

    def _run(self, cs: Record, cp: Record, n: int, fam: np.ndarray, out: np.ndarray,
             j0: int, wave: np.ndarray | None) -> None:
        run_block(cs, cp, self.z, self.qm, self.pp, self.rs, self.rp, self.modes,
                  self.coupling, self.fld, fam, self.shapes, n, self.nsub, self.work, out,
                  j0, wave)

    def _run_block_field(self, cs: Record, cp: Record, n: int, wave: np.ndarray | None,
                         out: np.ndarray) -> np.ndarray:
        """:meth:`run_block` in field conditions: the compiled loop in pieces that end on
        the drift grid, the ambient modal forces per tick, then the sensors' noise (the
        same draws as the plain path) and faults, vectorised."""
        t0 = self.time_s
        j = 0
        while j < n:
            self._apply_drift()
            m = min(n - j, self._ticks_to_drift_update())
            fam = (np.ascontiguousarray(self.ambient.take(m).T) if self.ambient is not None
                   else self._no_forces)
            self._run(cs, cp, m, fam, out, j, wave)
            j += m
        draws = (self._rng.standard_normal((self.noise.size, n)) if self.noise.any()
                 else None)
        self._measure(out[N_RECORD + 1:], t0, draws)
        return out
