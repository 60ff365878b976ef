"""``DAQmxWaitForNextSampleClock`` through ctypes (the Python API does not wrap it).

Hardware-timed single-point loops wait for the next sample clock, then read and write
one sample.  NI-DAQmx reports a missed clock as the error -209802 (or -209803: three or
more clocks missed), and Read as -201027 (three or more missed) or -200843 (read not
complete before three clock edges), unless late errors are converted to warnings
(``DAQmxSetRealTimeConvLateErrorsToWarnings``, not exposed by the Python API either:
:func:`convert_late_errors_to_warnings` sets it through ctypes); every one of them, as
error or warning, and the ``isLate`` flag count as *late* here.

Not run on a real driver: this machine has none (docs/hardware.md says what was tested).
"""

from __future__ import annotations

import ctypes

#: error/warning codes that mean "the loop missed a sample clock"
_LATE = (209800, 209801, 209802, 209803, 209805, 201027, 200843)
LATE_CODES = frozenset([-c for c in _LATE] + list(_LATE))

_bound = None


def _function():
    global _bound
    if _bound is None:
        from nidaqmx._lib import lib_importer  # the library nidaqmx itself loaded

        fn = lib_importer.windll.DAQmxWaitForNextSampleClock
        with fn.arg_lock:
            fn.argtypes = [lib_importer.task_handle, ctypes.c_double,
                           ctypes.POINTER(ctypes.c_uint32)]
        _bound = fn
    return _bound


def convert_late_errors_to_warnings(task) -> None:
    """``DAQmxSetRealTimeConvLateErrorsToWarnings(task, True)``: Wait and Read then
    return the late codes as warnings (positive), so one late sample is counted instead
    of ending the loop with an exception."""
    from nidaqmx._lib import lib_importer

    fn = lib_importer.windll.DAQmxSetRealTimeConvLateErrorsToWarnings
    with fn.arg_lock:
        fn.argtypes = [lib_importer.task_handle, ctypes.c_uint32]
    code = fn(task._handle, ctypes.c_uint32(1))
    if code != 0:
        task._interpreter.check_for_error(code)


def wait_for_next_sample_clock(task, timeout_s: float) -> bool:
    """Block until the task's next sample clock; True if the loop was late.

    Parameters
    ----------
    task
        A running ``nidaqmx.Task`` timed with ``HW_TIMED_SINGLE_POINT``.
    timeout_s
        Seconds to wait before NI-DAQmx reports a timeout error.
    """
    is_late = ctypes.c_uint32(0)
    code = _function()(task._handle, ctypes.c_double(timeout_s), ctypes.byref(is_late))
    if code in LATE_CODES:
        return True
    if code != 0:
        task._interpreter.check_for_error(code)
    return bool(is_late.value)
