"""The NI-DAQmx driver as the backends see it: the real ``nidaqmx`` or the fake.

A :class:`Driver` is the handful of names the backends call — ``Task``, ``System``,
``WatchdogTask``, the expiration-state tuples, ``constants``, ``DaqError`` and
``wait_for_next_sample_clock`` — so that the very same backend code runs on the real
library (:func:`real_driver`) and on :mod:`hydromodal.rig.daqmx.fake` in CI.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from hydromodal.errors import RigError


@dataclass(frozen=True)
class Driver:
    """What the backends use of NI-DAQmx."""

    name: str
    Task: Any
    System: Any
    WatchdogTask: Any
    AOExpirationState: Any
    DOExpirationState: Any
    constants: Any
    DaqError: type
    wait_for_next_sample_clock: Any  #: ``(task, timeout_s) -> is_late``


def real_driver() -> Driver:
    """The installed ``nidaqmx`` package (NI-DAQmx Python API 1.x).

    Raises
    ------
    RigError
        The package is missing (the driver itself is looked for at the first call).
    """
    try:
        import nidaqmx
        import nidaqmx.constants
        import nidaqmx.errors
        from nidaqmx.system import System
        from nidaqmx.system.watchdog import (
            AOExpirationState,
            DOExpirationState,
            WatchdogTask,
        )
    except ImportError as exc:
        raise RigError(f"--rig daqmx needs the nidaqmx package ({exc}): pip install "
                       "nidaqmx, and NI-DAQmx from ni.com") from None
    from hydromodal.rig.daqmx.timing import wait_for_next_sample_clock

    return Driver("nidaqmx " + getattr(nidaqmx, "__version__", "?"), nidaqmx.Task, System,
                  WatchdogTask, AOExpirationState, DOExpirationState, nidaqmx.constants,
                  nidaqmx.errors.DaqError, wait_for_next_sample_clock)


def _pairs(flat) -> list[tuple[float, float]]:
    flat = list(flat or [])
    return [(float(flat[i]), float(flat[i + 1])) for i in range(0, len(flat) - 1, 2)]


def device_table(driver: Driver) -> dict[str, dict[str, Any]]:
    """Every device the driver sees: channels, lines, voltage ranges, sample modes.

    Raises
    ------
    RigError
        The driver is not installed or cannot list its devices.
    """
    try:
        devices = list(driver.System.local().devices)
        out = {}
        for d in devices:
            out[d.name] = {
                "product_type": d.product_type,
                "ai": [c.name for c in d.ai_physical_chans],
                "ao": [c.name for c in d.ao_physical_chans],
                "do": [c.name for c in d.do_lines],
                "di": [c.name for c in d.di_lines],
                "ai_ranges": _pairs(d.ai_voltage_rngs),
                "ao_ranges": _pairs(d.ao_voltage_rngs),
                "ai_samp_modes": [getattr(m, "name", str(m)) for m in d.ai_samp_modes]
                if d.ai_physical_chans else [],
                "ai_meas_types": [getattr(m, "name", str(m)) for m in d.ai_meas_types]
                if d.ai_physical_chans else [],
                "simulated": bool(getattr(d, "is_simulated", False)),
            }
        return out
    except RigError:
        raise
    except Exception as exc:  # DaqNotFoundError, DaqError, OSError from the driver
        raise RigError(f"NI-DAQmx cannot list its devices: {type(exc).__name__}: "
                       f"{str(exc).splitlines()[0] if str(exc) else ''}") from None
