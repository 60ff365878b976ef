"""nidaqmx's own classes over a stub interpreter: the driver path's Python cost.

nidaqmx's unit tests replace the library interpreter (``nidaqmx.utils._select_interpreter``)
with a stand-in, so that ``Task``, the channel collections and the stream readers and
writers run their real Python code without NI-DAQmx.  :class:`StubInterpreter` does the
same with plain methods (a ``Mock`` would cost more than what is measured): it keeps the
channels each task was given and answers the attribute queries ``Task.read``/``write``
make (channel names, channel type, measurement type), the reads with zeros and the
writes with the sample count.  :attr:`StubInterpreter.calls` counts every call by name.

Used by ``benchmarks/bench_daqmx_twin.py`` (microseconds per sample of ``Task.read`` /
``Task.write`` against the stream reader/writer) and by the test that the backends'
per-sample calls query no attribute.  Needs the ``nidaqmx`` package (pure Python).
"""

from __future__ import annotations

from collections import Counter
from contextlib import contextmanager

#: ChannelType values (nidaqmx.constants.ChannelType)
_AI, _AO, _DI, _DO = 10100, 10102, 10151, 10153
_VOLTAGE = 10322  # UsageTypeAI.VOLTAGE


class StubInterpreter:
    """Just enough of ``nidaqmx._base_interpreter.BaseInterpreter`` for tasks with AI, AO,
    DI and DO channels, read and written one sample at a time or in blocks."""

    def __init__(self) -> None:
        self.tasks: dict[int, dict] = {}
        self.calls: Counter = Counter()

    def __getattr__(self, name):
        if name.startswith("create_") and name.endswith("_chan"):
            kind = {"ai": _AI, "ao": _AO, "di": _DI, "do": _DO}[name.split("_")[1]]

            def create(handle, *args, **kw):
                self.calls[name] += 1
                phys = args[0] if args else kw.get("physical_channel", kw.get("lines"))
                given = args[1] if len(args) > 1 else kw.get("name_to_assign_to_channel",
                                                              kw.get("name_to_assign_to_lines"))
                self.tasks[handle]["chans"].append((given or phys, kind))
                self._last = given or phys
            return create
        raise AttributeError(f"StubInterpreter has no {name!r} (add it)")

    # ---- tasks ---------------------------------------------------------------------------
    def create_task(self, name):
        self.calls["create_task"] += 1
        h = len(self.tasks) + 1
        self.tasks[h] = {"name": name, "chans": []}
        return h, True

    def clear_task(self, handle):
        self.calls["clear_task"] += 1

    def start_task(self, handle):
        self.calls["start_task"] += 1

    def stop_task(self, handle):
        self.calls["stop_task"] += 1

    def internal_get_last_created_chan(self):
        self.calls["internal_get_last_created_chan"] += 1
        return self._last

    def _names(self, handle) -> str:
        return ",".join(n for n, _ in self.tasks[handle]["chans"])

    # ---- attributes ----------------------------------------------------------------------
    def get_task_attribute_string(self, handle, attr, *size):
        self.calls["get_task_attribute_string"] += 1
        return self.tasks[handle]["name"] if attr == 0x1276 else self._names(handle)

    def get_task_attribute_uint32(self, handle, attr):
        self.calls["get_task_attribute_uint32"] += 1
        return len(self.tasks[handle]["chans"])

    def get_read_attribute_string(self, handle, attr, *size):
        self.calls["get_read_attribute_string"] += 1
        return self._names(handle)

    def get_read_attribute_uint32(self, handle, attr):
        self.calls["get_read_attribute_uint32"] += 1
        return len(self.tasks[handle]["chans"]) if attr == 0x217B else 1  # num_chans

    def get_write_attribute_uint32(self, handle, attr):
        self.calls["get_write_attribute_uint32"] += 1
        return 1

    def get_chan_attribute_int32(self, handle, chan, attr):
        self.calls["get_chan_attribute_int32"] += 1
        if attr == 0x187F:  # channel type (of the first named channel)
            first = chan.split(",")[0]
            return next(k for n, k in self.tasks[handle]["chans"] if n == first)
        return _VOLTAGE  # 0x695: AI measurement type

    # ---- reads and writes ----------------------------------------------------------------
    def read_analog_f64(self, handle, n, timeout, fill, data):
        self.calls["read_analog_f64"] += 1
        data[...] = 0.0
        return data, n

    def read_digital_lines(self, handle, n, timeout, fill, data):
        self.calls["read_digital_lines"] += 1
        data[...] = True
        return data, n, 1

    def write_analog_f64(self, handle, n, auto_start, timeout, fill, data):
        self.calls["write_analog_f64"] += 1
        return n

    def write_analog_scalar_f64(self, handle, auto_start, timeout, value):
        self.calls["write_analog_scalar_f64"] += 1

    def write_digital_lines(self, handle, n, auto_start, timeout, fill, data):
        self.calls["write_digital_lines"] += 1
        return n


@contextmanager
def stub_nidaqmx():
    """``nidaqmx.Task`` built on a :class:`StubInterpreter` inside the block (yields it)."""
    import nidaqmx.utils

    stub = StubInterpreter()
    old = nidaqmx.utils._select_interpreter
    nidaqmx.utils._select_interpreter = lambda *a, **kw: stub
    try:
        yield stub
    finally:
        nidaqmx.utils._select_interpreter = old
