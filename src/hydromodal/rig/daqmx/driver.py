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
    Device: Any = None  #: ``nidaqmx.system.Device`` (by name: ``reset_device``)
    #: ``nidaqmx.stream_readers`` / ``stream_writers``: preallocated arrays, no channel
    #: attribute queried per call (``Task.read``/``write`` query several)
    AnalogMultiChannelReader: Any = None
    AnalogSingleChannelWriter: Any = None
    DigitalSingleChannelReader: Any = None
    DigitalSingleChannelWriter: Any = None
    #: several exciters (issue 22): one AO task of N commands, one DI task of E-stop lines
    AnalogMultiChannelWriter: Any = None
    DigitalMultiChannelReader: Any = None
    #: ``(task) -> None``: DAQmxSetRealTimeConvLateErrorsToWarnings(task, True)
    convert_late_errors_to_warnings: Any = None
    DaqWarning: type = Warning  #: ``nidaqmx.errors.DaqWarning``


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
        from nidaqmx.stream_readers import (
            AnalogMultiChannelReader,
            DigitalMultiChannelReader,
            DigitalSingleChannelReader,
        )
        from nidaqmx.stream_writers import (
            AnalogMultiChannelWriter,
            AnalogSingleChannelWriter,
            DigitalSingleChannelWriter,
        )
        from nidaqmx.system import Device, System
        from nidaqmx.system.watchdog import (
            AOExpirationState,
            DOExpirationState,
            WatchdogTask,
        )
    except ImportError as exc:
        raise RigError(f"--rig daqmx needs the nidaqmx package ({exc}): pip install "
                       "nidaqmx, and NI-DAQmx from ni.com") from None
    from hydromodal.rig.daqmx.timing import (
        convert_late_errors_to_warnings,
        wait_for_next_sample_clock,
    )

    return Driver("nidaqmx " + getattr(nidaqmx, "__version__", "?"), nidaqmx.Task, System,
                  WatchdogTask, AOExpirationState, DOExpirationState, nidaqmx.constants,
                  nidaqmx.errors.DaqError, wait_for_next_sample_clock, Device=Device,
                  AnalogMultiChannelReader=AnalogMultiChannelReader,
                  AnalogSingleChannelWriter=AnalogSingleChannelWriter,
                  DigitalSingleChannelReader=DigitalSingleChannelReader,
                  DigitalSingleChannelWriter=DigitalSingleChannelWriter,
                  AnalogMultiChannelWriter=AnalogMultiChannelWriter,
                  DigitalMultiChannelReader=DigitalMultiChannelReader,
                  convert_late_errors_to_warnings=convert_late_errors_to_warnings,
                  DaqWarning=nidaqmx.errors.DaqWarning)


def _pairs(flat) -> list[tuple[float, float]]:
    flat = list(flat or [])
    return [(float(flat[i]), float(flat[i + 1])) for i in range(0, len(flat) - 1, 2)]


def _query(d, attr: str, default):
    """One device property; ``default`` where the device does not support it (NI-DAQmx
    refuses, e.g. -200197, the AI ranges of a chassis or a DIO module)."""
    try:
        return getattr(d, attr)
    except Exception:  # noqa: BLE001 (DaqError of the driver: attribute not supported)
        return default


def device_table(driver: Driver) -> dict[str, dict[str, Any]]:
    """Every device the driver sees: channels, lines, voltage ranges, sample modes.

    Each capability is queried only where the device has such channels, and a property
    the device refuses reads as none (a chassis has no AI ranges; a DIO module none
    either).  ``hwtsp_ai``/``hwtsp_ao``: hardware-timed single point offered.

    Raises
    ------
    RigError
        The driver is not installed or cannot list its devices.
    """
    try:
        devices = list(driver.System.local().devices)
        out = {}
        for d in devices:
            ai = [c.name for c in _query(d, "ai_physical_chans", [])]
            ao = [c.name for c in _query(d, "ao_physical_chans", [])]

            def names(modes):
                return [getattr(m, "name", str(m)) for m in modes]

            ai_modes = names(_query(d, "ai_samp_modes", [])) if ai else []
            ao_modes = names(_query(d, "ao_samp_modes", [])) if ao else []
            out[d.name] = {
                "product_type": _query(d, "product_type", "?"),
                "ai": ai, "ao": ao,
                "do": [c.name for c in _query(d, "do_lines", [])],
                "di": [c.name for c in _query(d, "di_lines", [])],
                "ai_ranges": _pairs(_query(d, "ai_voltage_rngs", [])) if ai else [],
                "ao_ranges": _pairs(_query(d, "ao_voltage_rngs", [])) if ao else [],
                "ai_samp_modes": ai_modes,
                "ao_samp_modes": ao_modes,
                "hwtsp_ai": "HW_TIMED_SINGLE_POINT" in ai_modes,
                "hwtsp_ao": "HW_TIMED_SINGLE_POINT" in ao_modes,
                "ai_meas_types": names(_query(d, "ai_meas_types", [])) if ai else [],
                "simulated": bool(_query(d, "is_simulated", False)),
            }
        return out
    except RigError:
        raise
    except Exception as exc:  # DaqNotFoundError, DaqError, OSError from the driver
        raise RigError(f"NI-DAQmx cannot list its devices: {type(exc).__name__}: "
                       f"{str(exc).splitlines()[0] if str(exc) else ''}") from None
