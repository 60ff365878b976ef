"""Rig interface (like ros2_control's hardware interface): read -> tick -> write.

A rig exposes measurements in volts and SI units and takes the command volts and the
manifold relay state.  The controller tick is *not* part of the rig: the runner calls
the one compiled :func:`hydromodal.control.tick.tick` between ``read`` and ``write``.
A rig may also offer :meth:`Rig.run_block`, a compiled fast path that runs the same tick
and its own physics for many samples in one call (the simulated rig does).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Measurement:
    """One sample of the rig's inputs."""

    time_s: float
    lvdt_v: float  #: conditioner output [V] (NaN if the acquisition failed)
    supply_pa: float  #: supply pressure at the manifold [Pa]
    cycle_s: float  #: time since the previous sample [s]
    valve_current_a: float  #: shunt measurement of the servovalve current [A]
    manifold_on: bool  #: manifold relay state as fed back
    estop_pressed: bool = False  #: hardware emergency-stop line


class Rig(ABC):
    """What a controller needs from a rig."""

    rate_hz: float

    @abstractmethod
    def read(self) -> Measurement:
        """Sample the inputs (blocks until the next sample on hardware)."""

    @abstractmethod
    def write(self, command_v: float, manifold_on: bool) -> None:
        """Set the analog output and the manifold relay."""

    def run_block(self, cs: np.ndarray, cp: np.ndarray, n: int,
                  wave: np.ndarray | None = None) -> np.ndarray | None:
        """Optional compiled fast path: run ``n`` ticks, return the recorded block.

        ``wave`` is the period of a running ``"wave"`` signal (passed to the tick).
        Returns ``None`` when the rig has none; the runner then calls :meth:`read`,
        the tick and :meth:`write` once per sample.
        """
        return None

    def safe_state(self) -> None:
        """Command 0 V and close the manifold (used on shutdown and on errors)."""
        self.write(0.0, False)

    def close(self) -> None:
        """Release the hardware."""
        self.safe_state()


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
(R_TIME, R_REF, R_FB, R_RAW, R_ERR, R_CMD, R_I, R_PS, R_MAN, R_MODE, R_TRIP, R_RC, R_X, R_V,
 R_A, R_PL) = range(len(RECORD_FIELDS))
N_RECORD = len(RECORD_FIELDS)
