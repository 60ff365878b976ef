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
from hydromodal.control.tick import tick
from hydromodal.plant.compiled import (
    N_PLANT_STATES,
    NO_MODES,
    P_OIL,
    P_PS,
    P_STUCK,
    Z_PL,
    Z_V,
    Z_X,
    actuator_force,
    clamp_current,
    field_arrays,
    plant_params,
    plant_step,
    plant_step_field,
    plant_work,
    rhs,
    rhs_field,
    substeps,
)
from hydromodal.plant.structure import Structure
from hydromodal.rig.base import N_RECORD, Measurement, Rig, record_sample

if TYPE_CHECKING:
    from hydromodal.control.records import Record

# ---- twin parameters (rp): its own truth and the scheduled faults ----------------------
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
T_DT = 11  # sample period [s]
T_KW = 12  # LVDT + conditioner sensitivity [V/m] (eq. 2.10)
T_XMIN = 13  # position at the conditioner's lower output [m]
T_LV_MIN = 14  # conditioner output at T_XMIN [V]
T_LV_MAX = 15  # conditioner rail [V] (a broken wire reads beyond it)
T_KSA = 16  # servo-amplifier gain [A/V] (eq. 2.11)
T_AMP_IN_MIN = 17
T_AMP_OUT_MIN = 18
T_AMP_OUT_MAX = 19
N_RIG_PARAMS = 20

# ---- twin state (rs) ------------------------------------------------------------------
RS_T = 0
RS_MAN_CMD = 1
RS_MAN_T = 2  # time of the last command change
RS_MAN = 3  # physical manifold state
RS_LV_HELD = 4  # reading frozen by an lvdt-stuck fault
RS_OVERRUN_DONE = 5
RS_LAST_U = 6
RS_LAST_I = 7  # valve current flowing now [A] (what the shunt measures)
N_RIG_STATES = 8

LVDT_MODES = {"lvdt-loss": 1.0, "lvdt-rail": 1.0, "lvdt-stuck": 2.0, "lvdt-nan": 3.0}
RIG_FAULTS = ("estop", "pressure-drop", "valve-stuck", "overrun", *LVDT_MODES)


@njit(cache=True, error_model="numpy")
def _seed(seed):
    np.random.seed(seed)  # noqa: NPY002 (numba keeps its own legacy-API generator)


@njit(cache=True, error_model="numpy")
def lvdt_volts(x, rp):
    """The twin's LVDT and conditioner: position [m] to volts (eq. 2.10)."""
    return rp[T_LV_MIN] + rp[T_KW] * (x - rp[T_XMIN])


@njit(cache=True, error_model="numpy")
def amplifier_current(u, rp):
    """The twin's servo amplifier: command volts to valve current [A] (eq. 2.11)."""
    i = rp[T_AMP_OUT_MIN] + rp[T_KSA] * (u - rp[T_AMP_IN_MIN])
    return min(max(i, rp[T_AMP_OUT_MIN]), rp[T_AMP_OUT_MAX])


@njit(cache=True, error_model="numpy")
def rig_read(z, pp, rs, rp):
    """Sample the inputs: ``(lvdt_v, supply_pa, cycle_s, estop_in, valve_i)``.

    Applies the scheduled faults (``estop`` presses the hardware E-stop line of the
    electrical box).
    """
    t = rs[RS_T]
    half = 0.5 * rp[T_DT]
    estop = 1.0 if t >= rp[F_ESTOP_T] - half else 0.0
    if t >= rp[F_STUCK_T] - half:
        pp[P_STUCK] = 1.0
    ps = rp[F_PS_NOMINAL]
    if t >= rp[F_PDROP_T] - half:
        ps = rp[F_PDROP_PA]
    pp[P_PS] = ps
    lv = lvdt_volts(z[Z_X], rp)
    if rp[F_NOISE_V] > 0.0:
        lv += rp[F_NOISE_V] * np.random.standard_normal()  # noqa: NPY002
    if t >= rp[F_LVDT_T] - half:
        mode = rp[F_LVDT_MODE]
        if mode == 1.0:
            lv = rp[T_LV_MAX] + 0.5  # broken wire: conditioner output to its rail
        elif mode == 2.0:
            if math.isnan(rs[RS_LV_HELD]):
                rs[RS_LV_HELD] = lv
            lv = rs[RS_LV_HELD]
        else:
            lv = math.nan
    cycle = rp[T_DT]
    if t >= rp[F_OVERRUN_T] - half and rs[RS_OVERRUN_DONE] < 0.5:
        rs[RS_OVERRUN_DONE] = 1.0
        cycle = rp[F_OVERRUN_S]
    return lv, ps, cycle, estop, rs[RS_LAST_I]


@njit(cache=True, error_model="numpy")
def apply_outputs(pp, rs, rp, u, manifold_cmd):
    """Manifold valve (following its command after ``F_MAN_DELAY``) and servo amplifier;
    returns the valve current [A]."""
    t = rs[RS_T]
    if manifold_cmd != rs[RS_MAN_CMD]:
        rs[RS_MAN_CMD] = manifold_cmd
        rs[RS_MAN_T] = t
    if rs[RS_MAN] != rs[RS_MAN_CMD] and t - rs[RS_MAN_T] >= rp[F_MAN_DELAY] - 0.5 * rp[T_DT]:
        rs[RS_MAN] = rs[RS_MAN_CMD]
    pp[P_OIL] = rs[RS_MAN]
    i = clamp_current(amplifier_current(u, rp), pp)
    rs[RS_LAST_U] = u
    rs[RS_LAST_I] = i
    return i


@njit(cache=True, inline="always", error_model="numpy")
def sensor_accelerations(out, j, shapes, work):
    """The accelerometers' true values at tick ``j``: the shapes (rows) times the modal
    accelerations :func:`plant_step` left in ``work[5]``."""
    for k in range(shapes.shape[0]):
        a = 0.0
        for r in range(shapes.shape[1]):
            a += shapes[k, r] * work[5, 2 * r + 1]
        out[N_RECORD + 1 + k, j] = a


@njit(cache=True, error_model="numpy")
def run_block(cs, cp, z, pp, rs, rp, modal, shapes, n, nsub, work, out, wave=None):
    """``n`` ticks of read -> tick -> amplifier -> plant on the twin, recorded into ``out``.

    ``out`` rows: :data:`~hydromodal.rig.base.RECORD_FIELDS`, then — when the twin
    stands on a structure (``modal`` has rows) — the load-cell force into the structure
    [N] and one acceleration per sensor [m/s^2] (``shapes`` rows; noise-free: the
    accelerometers' noise is added per block by :meth:`SimulatedRig.run_block`).
    """
    dt = rp[T_DT]
    extra = out.shape[0] > N_RECORD
    for j in range(n):
        t = rs[RS_T]
        v, x, pl = z[Z_V], z[Z_X], z[Z_PL]
        lv, ps, cycle, estop, i_meas = rig_read(z, pp, rs, rp)
        man = rs[RS_MAN]  # the relay's read-back at t
        u = tick(cs, cp, lv, ps, cycle, estop, wave, i_meas)
        i = apply_outputs(pp, rs, rp, u, 1.0 if cs.manifold else 0.0)
        if extra:
            fa = actuator_force(v, x, pl, pp)
        acc = plant_step(z, pp, modal, i, dt, nsub, work)
        record_sample(out, j, t, cs, u, i_meas, ps, man, x, v, acc, pl)
        if extra:
            out[N_RECORD, j] = -fa  # load cell: the force into the structure
            sensor_accelerations(out, j, shapes, work)
        rs[RS_T] = t + dt


@njit(cache=True, error_model="numpy")
def run_block_field(cs, cp, z, pp, rs, rp, modal, nl, cpl, gfix, fam, shapes, n, nsub,
                    work, out, j0, wave=None):
    """:func:`run_block` on a structure in field conditions (``plant_step_field``):
    ``fam`` ``(n, R)`` are the ambient modal forces of the ticks [N]; ``out`` always has
    the structure's rows (noise-free, fault-free true accelerations), written from its
    column ``j0`` on."""
    dt = rp[T_DT]
    for j in range(n):
        t = rs[RS_T]
        v, x, pl = z[Z_V], z[Z_X], z[Z_PL]
        lv, ps, cycle, estop, i_meas = rig_read(z, pp, rs, rp)
        man = rs[RS_MAN]
        u = tick(cs, cp, lv, ps, cycle, estop, wave, i_meas)
        i = apply_outputs(pp, rs, rp, u, 1.0 if cs.manifold else 0.0)
        fa = actuator_force(v, x, pl, pp)
        acc = plant_step_field(z, pp, modal, nl, cpl, gfix, fam, j, i, dt, nsub, work)
        jo = j0 + j
        record_sample(out, jo, t, cs, u, i_meas, ps, man, x, v, acc, pl)
        out[N_RECORD, jo] = -fa
        sensor_accelerations(out, jo, shapes, work)
        rs[RS_T] = t + dt


def twin_params(cfg: RigConfig) -> np.ndarray:
    """The twin's truth (sensor, amplifier, rate) and no scheduled fault."""
    rp = np.full(N_RIG_PARAMS, math.inf)
    rp[F_LVDT_MODE] = 0.0
    rp[F_PDROP_PA] = 10.0e6
    rp[F_OVERRUN_S] = 0.2
    rp[F_MAN_DELAY] = cfg.simulated_rig.manifold_delay_s
    rp[F_NOISE_V] = cfg.simulated_rig.lvdt_noise_v
    rp[F_PS_NOMINAL] = cfg.hydraulics.supply_pressure_pa - cfg.hydraulics.return_pressure_pa
    rp[T_DT] = 1.0 / cfg.controller.rate_hz
    rp[T_KW] = cfg.kw_v_m
    rp[T_XMIN] = cfg.stroke_min_m
    rp[T_LV_MIN] = cfg.transducer.output_min_v
    rp[T_LV_MAX] = cfg.transducer.output_max_v
    rp[T_KSA] = cfg.ksa_a_v
    rp[T_AMP_IN_MIN] = cfg.amplifier.input_min_v
    rp[T_AMP_OUT_MIN] = cfg.amplifier.output_min_a
    rp[T_AMP_OUT_MAX] = cfg.amplifier.output_max_a
    return rp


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
            self.modal, self.shapes, self.noise = NO_MODES, np.zeros((0, 0)), np.zeros(0)
        else:
            self.modal = structure.modal_array()
            self.shapes = structure.shape_matrix()
            self.noise = np.array([s.noise_density * math.sqrt(self.rate_hz / 2.0)
                                   for s in structure.sensors])
            # the structure's fastest mode must be resolved by the plant's steps as well
            wmax = float(np.max(self.modal[:, 0]))
            self.nsub = max(self.nsub, math.ceil(wmax / self.rate_hz / 0.5))
            self.extra_fields = ("force", *[f"acc_{s.name}" for s in structure.sensors])
            self.extra_units = ("N", *["m/s^2"] * len(structure.sensors))
        nr = self.modal.shape[0]
        self.z = np.zeros(N_PLANT_STATES + 2 * nr)
        self.z[Z_X] = start_m
        self.work = plant_work(nr)
        self.rs = np.zeros(N_RIG_STATES)
        self.rs[RS_LV_HELD] = math.nan
        if manifold_open:
            self.rs[RS_MAN_CMD] = self.rs[RS_MAN] = 1.0
            self.pp[P_OIL] = 1.0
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
            self._dz = np.zeros_like(self.z)
            self._read_cache: tuple[float, tuple] | None = None
            self.chain = None
        if self.field_on:
            self._init_field(structure, cfg.simulated_rig.seed)

    # ---- field conditions (issue 19) -------------------------------------------------------
    #: the drift updates the modal parameters on this grid of twin time [s]
    DRIFT_UPDATE_S = 1.0

    def _init_field(self, st: Structure, seed: int) -> None:
        from hydromodal.plant.field import AmbientStream, SensorChain, stationary_modal_state

        self.seed = seed
        self.nl, self.cpl, self.gfix = field_arrays(st)
        self.modal0 = self.modal.copy()
        fc = st.field
        self.drift = fc.drift if fc is not None else None
        self.ambient = None
        if fc is not None and fc.ambient:
            phi = np.array([[m.shape[a.point] for a in fc.ambient] for m in st.modes])
            self.ambient = AmbientStream(fc.ambient, phi, self.rate_hz, seed)
            self.z[N_PLANT_STATES:] = stationary_modal_state(st, self.rate_hz, seed)
        faults = [s.fault for s in st.sensors]
        self.chain = SensorChain(faults, self.rate_hz, seed) if any(faults) else None
        self._fam1 = np.zeros(self.modal.shape[0])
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
        self.modal[:, 0] = self.modal0[:, 0] * ff
        self.modal[:, 1] = self.modal0[:, 1] * fz
        if self.cpl.size:
            from hydromodal.plant.compiled import coupling_pairs
            from hydromodal.plant.field import coupling_matrix

            self.cpl = coupling_pairs(coupling_matrix(self.structure, self.modal[:, 0]),
                                      self.modal)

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

    def structure_reading(self) -> tuple[float, ...]:
        """The load cell [N] and the accelerometers [m/s^2] at the twin's state now (the
        per-sample path: what :meth:`run_block` records for the tick at this instant,
        with the sensors' noise drawn from a generator of its own)."""
        t = self.time_s
        if self._read_cache is not None and self._read_cache[0] == t:
            return self._read_cache[1]
        dz = self._dz
        if self.field_on:
            self._apply_drift()  # the parameters the tick at this instant runs with
            fam = self.ambient.peek() if self.ambient is not None else self._fam1
            rhs_field(self.z, 0.0, self.pp, self.modal, self.nl, self.cpl, self.gfix,
                      np.ascontiguousarray(fam)[None, :], 0, dz)
        else:
            rhs(self.z, 0.0, self.pp, self.modal, dz)
        acc = (self.shapes @ dz[N_PLANT_STATES + 1::2])[:, None]
        draws = self._rng_ps.standard_normal((acc.shape[0], 1)) if self.noise.any() else None
        self._measure(acc, t, draws)
        fa = actuator_force(self.z[Z_V], self.z[Z_X], self.z[Z_PL], self.pp)
        out = (float(-fa), *map(float, acc[:, 0]))
        self._read_cache = (t, out)
        return out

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
    def read(self) -> Measurement:
        lv, ps, cycle, estop, i_meas = rig_read(self.z, self.pp, self.rs, self.rp)
        extra = self.structure_reading() if self.structure is not None else ()
        return Measurement(self.time_s, lv, ps, cycle, i_meas, self.manifold_open,
                           estop > 0.5, extra)

    def write(self, command_v: float, manifold_on: bool) -> None:
        """Apply the command and the manifold, advance the plant by one period."""
        i = apply_outputs(self.pp, self.rs, self.rp, command_v, 1.0 if manifold_on else 0.0)
        if self.field_on:
            self._apply_drift()
            fam = self.ambient.take(1)[:, 0] if self.ambient is not None else self._fam1
            plant_step_field(self.z, self.pp, self.modal, self.nl, self.cpl, self.gfix,
                             np.ascontiguousarray(fam)[None, :], 0, i, self.dt, self.nsub,
                             self.work)
        else:
            plant_step(self.z, self.pp, self.modal, i, self.dt, self.nsub, self.work)
        self.rs[RS_T] += self.dt

    def safe(self) -> None:
        """0 V and the manifold commanded closed, without advancing the twin's time."""
        self.rs[RS_MAN_CMD] = 0.0
        self.rs[RS_MAN_T] = self.rs[RS_T]
        self.rs[RS_LAST_U] = 0.0
        self.armed = False

    # ---- compiled fast path ---------------------------------------------------------------
    def run_block(self, cs: Record, cp: Record, n: int,
                  wave: np.ndarray | None = None) -> np.ndarray:
        out = np.empty((N_RECORD + len(self.extra_fields), n))
        if self.field_on:
            return self._run_block_field(cs, cp, n, wave, out)
        run_block(cs, cp, self.z, self.pp, self.rs, self.rp, self.modal, self.shapes, n,
                  self.nsub, self.work, out, wave)
        if self.noise.any():
            # accelerometer noise, white, one draw per sample: vectorised here, where
            # numpy's ziggurat is ~4x cheaper than numba's generator inside the loop
            out[N_RECORD + 1:] += self.noise[:, None] * self._rng.standard_normal(
                (self.noise.size, n))
        return out

    def _run_block_field(self, cs: Record, cp: Record, n: int, wave: np.ndarray | None,
                         out: np.ndarray) -> np.ndarray:
        """:meth:`run_block` in field conditions: the compiled loop in pieces that end on
        the drift grid, the ambient modal forces per tick, then the sensors' noise (the
        same draws as the plain path) and faults, vectorised."""
        t0 = self.time_s
        j = 0
        nr = self.modal.shape[0]
        while j < n:
            self._apply_drift()
            m = min(n - j, self._ticks_to_drift_update())
            fam = (np.ascontiguousarray(self.ambient.take(m).T) if self.ambient is not None
                   else np.zeros((m, nr)))
            run_block_field(cs, cp, self.z, self.pp, self.rs, self.rp, self.modal, self.nl,
                            self.cpl, self.gfix, fam, self.shapes, m, self.nsub, self.work,
                            out, j, wave)
            j += m
        draws = (self._rng.standard_normal((self.noise.size, n)) if self.noise.any()
                 else None)
        self._measure(out[N_RECORD + 1:], t0, draws)
        return out
