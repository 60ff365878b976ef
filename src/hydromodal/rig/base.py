"""Rig interface (like ros2_control's hardware interface) and its lifecycle.

A rig goes **open → arm → read/write (or run_block) → safe → close**:

* :meth:`Rig.open` acquires what the rig needs (devices, tasks, channels); a rig that
  cannot open raises :class:`~hydromodal.errors.RigError` naming what is missing;
* :meth:`Rig.arm` checks that the loop may be closed now (sensor inside its range and
  valid, supply pressure inside its window, E-stop released) and starts what protects
  the rig while it runs (the hardware watchdog); it raises ``RigError`` with the reason;
* :meth:`Rig.read` / :meth:`Rig.write` exchange one sample: measurements in volts and SI,
  the command volts and the manifold relay.  The controller tick is *not* part of the
  rig: the runner calls the one compiled :func:`hydromodal.control.tick.tick` between
  them.  A rig may instead offer :meth:`Rig.run_block`, a compiled fast path that runs
  the same tick and its own physics for many samples in one call (the twin does);
* :meth:`Rig.service` is called once per block (the watchdog is reset there);
* :meth:`Rig.safe` puts 0 V on the command and closes the manifold; every way out
  (normal end, trip, exception, Ctrl-C) ends there;
* :meth:`Rig.close` makes the rig safe and releases it.  ``with rig:`` opens and closes.

The rig measures with its *own* sensor and amplifier truth: it never reads the
controller's settings.  Nothing above the rig asks which kind of rig it is; what differs
is declared here (:attr:`Rig.clocked`, :attr:`Rig.fault_kinds`, :attr:`Rig.extra_fields`).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numba import njit

from hydromodal.errors import InputError

if TYPE_CHECKING:
    from hydromodal.control.records import Record


@dataclass(frozen=True)
class Measurement:
    """One sample of the rig's inputs."""

    time_s: float
    lvdt_v: float  #: conditioner output [V] (NaN if the acquisition failed)
    supply_pa: float  #: supply pressure at the manifold [Pa]
    cycle_s: float  #: time since the previous sample [s]
    valve_current_a: float  #: shunt measurement of the servovalve current [A] (NaN: none)
    manifold_on: bool  #: manifold relay state as fed back
    estop_pressed: bool = False  #: hardware emergency-stop line
    #: the rig's :attr:`Rig.extra_fields` at this sample (load cell [N], accelerometers
    #: [m/s^2]); empty when the rig has none
    extra: tuple[float, ...] = ()


class Rig(ABC):
    """What a controller needs from a rig (see the module docstring for the lifecycle)."""

    #: sample rate of :meth:`read` / :meth:`write` [Hz]
    rate_hz: float
    #: True when :meth:`read` waits for the rig's own sample clock (hardware-timed):
    #: the runner then does not pace the samples itself
    clocked: bool = False
    #: fault kinds :meth:`inject` accepts (the twin's; none on hardware)
    fault_kinds: tuple[str, ...] = ()
    #: rows recorded after :data:`RECORD_FIELDS` (load cell, accelerometers) and units
    extra_fields: tuple[str, ...] = ()
    extra_units: tuple[str, ...] = ()

    is_open: bool = False
    armed: bool = False

    @property
    def record_fields(self) -> tuple[str, ...]:
        """The rows of this rig's recorded blocks: :data:`RECORD_FIELDS` then
        :attr:`extra_fields`."""
        return (*RECORD_FIELDS, *self.extra_fields)

    def new_block(self, data: np.ndarray) -> Block:
        """``data`` (rows :attr:`record_fields`) as a :class:`Block`."""
        return Block(data, self.record_fields)

    def input_delay_s(self) -> tuple[float, ...]:
        """The acquisition's own delay of each :attr:`extra_fields` row [s]: a row holds
        the signal of this long ago (a delta-sigma ADC's filter, e.g. the NI 9234's
        38.4 / fs + 3 us).  An FRF between two rows is corrected by
        ``exp(j 2 pi f (delay_out - delay_in))``.  0 for every row by default."""
        return (0.0,) * len(self.extra_fields)

    # ---- lifecycle ----------------------------------------------------------------------
    def open(self) -> None:
        """Acquire the rig (idempotent)."""
        self.is_open = True

    def arm(self) -> None:
        """Check the rig may be driven now and start its protection (idempotent).

        Raises
        ------
        hydromodal.errors.RigError
            When the loop must not close (reason in the message).
        """
        if not self.is_open:
            self.open()
        self.armed = True

    def timing_summary(self) -> dict:
        """What the rig measured of its own timing for a run's summary (samples, the
        reference lag, ...); empty by default."""
        return {}

    def settle_after_manifold_s(self) -> float:
        """How long a run waits after it commands the manifold open before it moves
        (:meth:`hydromodal.runtime.controller.Controller.close_loop`): the valve's
        opening and the pressure's rise.  0.3 s by default; a rig that knows its
        manifold's delay says so."""
        return 0.3

    def pop_events(self) -> list[tuple[str, str, float]]:
        """What the rig noticed since the last call (the supervisor records it as events):
        ``(kind, message, time_s)`` — a watchdog expiry, late samples, a driver error."""
        return []

    def trip_cause(self) -> tuple[str, str, float] | None:
        """Why the rig stopped the loop itself, once, in the block it did so.

        A rig that trips on its own (a hardware watchdog, late samples, a driver error)
        makes the tick latch the trip through its E-stop input
        (:attr:`Measurement.estop_pressed`); the tick then knows only "emergency stop".
        This returns the real cause ``(kind, message, time_s)`` in the block whose samples
        carried it into the tick, so the supervisor names the trip after it; ``None`` when
        the rig did not trip itself (the default: a pressed E-stop is an E-stop).
        """
        return None

    def service(self) -> None:  # noqa: B027 - optional hook, nothing to do by default
        """Called by the runner once per block (hardware: reset the watchdog)."""

    def safe(self) -> None:
        """Command 0 V and close the manifold (used on every way out)."""
        if self.is_open:
            self.write(0.0, False)
        self.armed = False

    def close(self) -> None:
        """Make the rig safe and release it (idempotent)."""
        if self.is_open:
            self.safe()
        self.is_open = False

    def __enter__(self) -> Rig:
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ---- samples ------------------------------------------------------------------------
    @abstractmethod
    def read(self) -> Measurement:
        """Sample the inputs (blocks until the next sample on a clocked rig)."""

    @abstractmethod
    def write(self, command_v: float, manifold_on: bool) -> None:
        """Set the analog output and the manifold relay."""

    def run_block(self, cs: Record, cp: Record, n: int,
                  wave: np.ndarray | None = None) -> np.ndarray | None:
        """Optional compiled fast path: run ``n`` ticks, return the recorded block.

        ``wave`` is the period of a running ``"wave"`` signal (passed to the tick).
        Returns ``None`` when the rig has none; the runner then calls :meth:`read`,
        the tick and :meth:`write` once per sample.  A rig returns a :class:`Block`
        (:meth:`new_block`).
        """
        return None

    # ---- faults -------------------------------------------------------------------------
    def inject(self, kind: str, time_s: float, value: float | None = None) -> None:
        """Schedule a fault (only rigs that model faults take them)."""
        raise InputError(f"fault {kind!r}: faults can only be injected into the simulated "
                         f"rig, not {type(self).__name__}")


#: Rows of a recorded block (SI units).  ``position``, ``velocity``, ``acceleration`` and
#: ``load_pressure`` are the simulated plant's truth (NaN on hardware).
RECORD_FIELDS = (
    "time",
    "reference",
    "feedback",
    "feedback_raw",
    "error",
    "command",
    "valve_current",
    "supply_pressure",
    "manifold",
    "mode",
    "trip",
    "compensation_ratio",
    "position",
    "velocity",
    "acceleration",
    "load_pressure",
)
RECORD_UNITS = ("s", "m", "m", "m", "m", "V", "A", "Pa", "1", "1", "1", "1", "m", "m/s",
                "m/s^2", "Pa")
#: the row indices, for the compiled writer :func:`record_sample` only: everything else
#: reads a :class:`Block` by row name
(R_TIME, R_REF, R_FB, R_RAW, R_ERR, R_CMD, R_I, R_PS, R_MAN, R_MODE, R_TRIP, R_RC, R_X, R_V,
 R_A, R_PL) = range(len(RECORD_FIELDS))
N_RECORD = len(RECORD_FIELDS)


class Block(np.ndarray):
    """A recorded block: rows named by :attr:`names` (:data:`RECORD_FIELDS`, then the rig's
    :attr:`Rig.extra_fields`), one column per tick — a plain ``(rows, n)`` array that also
    answers to its row names, as python-control's ``NamedSignal`` does.

    ``block["feedback_raw"]`` is that row, ``block[["time", "reference"]]`` those rows and
    ``block["command", -100:]`` a part of one (plain arrays); ``block.extra`` the rows
    after the record fields (load cell, accelerometers).  Slicing columns keeps the names
    (``block[:, -n:]`` is a :class:`Block`); anything that selects rows, and arithmetic,
    gives a plain :class:`numpy.ndarray`.
    """

    names: tuple[str, ...]

    def __new__(cls, data: np.ndarray, names: tuple[str, ...] = RECORD_FIELDS) -> Block:
        obj = np.asarray(data).view(cls)
        if obj.ndim != 2 or obj.shape[0] != len(names):
            raise ValueError(f"a block of {len(names)} named rows, not shape {obj.shape}")
        obj.names = tuple(names)
        return obj

    def __array_finalize__(self, obj) -> None:
        self.names = getattr(obj, "names", RECORD_FIELDS)

    def __array_wrap__(self, arr, context=None, return_scalar=False):
        # arithmetic and reductions: plain arrays (the rows may no longer be the names)
        return arr[()] if return_scalar else np.asarray(arr)

    def row(self, name: str) -> int:
        """The index of the row ``name``."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no row {name!r} in this block (rows: {', '.join(self.names)})"
                           ) from None

    def _key(self, key):
        """``key`` with row names replaced by their indices, and its row part."""
        rows = key[0] if isinstance(key, tuple) and key else key
        if isinstance(rows, str):
            rows = self.row(rows)
        elif isinstance(rows, list) and rows and isinstance(rows[0], str):
            rows = [self.row(k) for k in rows]
        return ((rows, *key[1:]) if isinstance(key, tuple) and key else rows), rows

    def __setitem__(self, key, value) -> None:
        np.ndarray.__setitem__(self, self._key(key)[0], value)

    def __getitem__(self, key):
        key, rows = self._key(key)
        whole = isinstance(rows, slice) and rows == slice(None)
        out = np.ndarray.__getitem__(self, key)
        if isinstance(out, Block) and (not whole or out.ndim != 2):
            return out.view(np.ndarray)
        return out

    @property
    def extra(self) -> np.ndarray:
        """The rows after :data:`RECORD_FIELDS` (the rig's extra fields), plain."""
        return self.view(np.ndarray)[N_RECORD:]

    def __reduce__(self):
        return Block, (self.view(np.ndarray).copy(), self.names)


def extra_rows(block: np.ndarray) -> np.ndarray:
    """The rig's extra rows (load cell, accelerometers) of a recorded block: its
    :attr:`Block.extra`, or the rows after :data:`RECORD_FIELDS` of a plain array laid
    out the same way (a capture built by hand, a test's)."""
    return block.extra if isinstance(block, Block) else np.asarray(block)[N_RECORD:]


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


class RigGroup(ABC):
    """Several exciters on one structure, run in lockstep on one clock (issue 22,
    docs/model-notes.md §41).

    Each exciter is a :class:`Rig` of its own (:attr:`ports`, in the order of
    :attr:`names`: the structure's exciter points) with its own controller, gains and
    safety; the group runs their ticks together, one sample at a time for all of them,
    through :meth:`run_block`.  A port refuses to run a block alone.  The group's shared
    safety (:func:`hydromodal.control.tick.group_trip`) stops every exciter in the tick in
    which any of them trips.
    """

    #: the exciters' names (the structure's exciter points)
    names: tuple[str, ...]
    #: one rig per exciter, :attr:`names` order
    ports: tuple[Rig, ...]
    rate_hz: float
    #: rows of every port's block after :data:`RECORD_FIELDS` (its load cell, then every
    #: accelerometer of the structure, the same in each port's block)
    extra_fields: tuple[str, ...] = ()
    extra_units: tuple[str, ...] = ()
    #: the accelerometers' rows among :attr:`extra_fields` (the same in every port's block)
    sensor_fields: tuple[str, ...] = ()

    is_open: bool = False

    @property
    def record_fields(self) -> tuple[str, ...]:
        """The rows of each port's block: :data:`RECORD_FIELDS` then :attr:`extra_fields`."""
        return (*RECORD_FIELDS, *self.extra_fields)

    def open(self) -> None:
        """Acquire every exciter (idempotent)."""
        self.is_open = True

    def service(self) -> None:  # noqa: B027 - optional hook
        """Called once per lockstep block (hardware: reset the watchdogs)."""

    def safe(self) -> None:
        """0 V and the manifold closed on every exciter."""
        for p in self.ports:
            p.safe()

    def close(self) -> None:
        """Make every exciter safe and release the group (idempotent)."""
        if self.is_open:
            self.safe()
        for p in self.ports:
            p.is_open = False
        self.is_open = False

    def pop_events(self) -> list[tuple[str, str, float]]:
        """What the group noticed since the last call (as :meth:`Rig.pop_events`)."""
        return []

    def step(self) -> None:
        """The per-sample path (hardware-like): after every port's :meth:`Rig.read` and
        :meth:`Rig.write` of one sample, apply all the outputs at once and go on to the
        next sample.  A group without one raises."""
        raise NotImplementedError(f"{type(self).__name__} runs whole blocks only")

    @abstractmethod
    def run_block(self, css: np.ndarray, cps: np.ndarray, n: int, waves: np.ndarray,
                  wave_len: np.ndarray) -> list[Block]:
        """Run ``n`` lockstep ticks of every exciter: ``css``/``cps`` the controllers'
        state and settings rows ``(N,)`` (:func:`hydromodal.typed.stack_records`),
        ``waves[k, :wave_len[k]]`` exciter ``k``'s ``"wave"`` period (length 0: none).
        Returns one :class:`Block` per exciter (rows :attr:`record_fields`)."""


def group_fields(names: tuple[str, ...], extra_fields: tuple[str, ...],
                 sensor_fields: tuple[str, ...]) -> tuple[str, ...]:
    """The rows of a lockstep group's block (:func:`group_block`): ``time``, then for
    every exciter ``name`` its ``name.<field>`` rows (:data:`RECORD_FIELDS` after
    ``time``, then its own extra rows: the load cell ``name.force``), then the
    accelerometers once (``acc_<sensor>``)."""
    own = [f for f in extra_fields if f not in sensor_fields]
    rows = ["time"]
    for n in names:
        rows += [f"{n}.{f}" for f in (*RECORD_FIELDS[1:], *own)]
    return (*rows, *sensor_fields)


def group_block(names: tuple[str, ...], blocks: list[Block],
                sensor_fields: tuple[str, ...]) -> Block:
    """One :class:`Block` of a lockstep group's per-exciter blocks (same columns, one
    clock): rows :func:`group_fields`, e.g. ``blk["XB.force"]``, ``blk["X.command"]``,
    ``blk["acc_A1"]``."""
    b0 = blocks[0]
    fields, take = _group_layout(tuple(names), b0.names, tuple(sensor_fields))
    data = np.stack([b.view(np.ndarray) for b in blocks]).reshape(-1, b0.shape[1])
    return Block(data[take], fields)


_LAYOUTS: dict[tuple, tuple[tuple[str, ...], np.ndarray]] = {}


def _group_layout(names: tuple[str, ...], rows: tuple[str, ...],
                  sensor_fields: tuple[str, ...]) -> tuple[tuple[str, ...], np.ndarray]:
    """The group block's row names and, for each, its row in the stacked per-exciter
    blocks ``(N * rows, n)`` (computed once per layout)."""
    key = (names, rows, sensor_fields)
    hit = _LAYOUTS.get(key)
    if hit is None:
        m = len(rows)
        take = [0]
        for k in range(len(names)):
            take += [k * m + i for i in range(1, m) if rows[i] not in sensor_fields]
        take += [rows.index(f) for f in sensor_fields]
        hit = _LAYOUTS[key] = (group_fields(names, rows[N_RECORD:], sensor_fields),
                               np.array(take))
    return hit
