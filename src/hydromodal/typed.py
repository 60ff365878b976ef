"""Typed records: numpy structured dtypes passed to compiled code by reference.

Every component declares its parameters and state as a structured dtype next to its code
(``PID_PARAMS`` in :mod:`hydromodal.control.pid`, ``PLANT_PARAMS`` in
:mod:`hydromodal.plant.compiled`, ``TWIN_PARAMS`` in :mod:`hydromodal.rig.simulated`);
:func:`new_record` makes one record of such a dtype.

A :class:`Record` holds a one-element structured array: the slow side reads and writes
fields by name (``cp.pid.kp = 2.0``; scalars come back as Python ``float``/``int``/
``bool``, sub-arrays as array views), the compiled code receives it as a numba
``Record`` -- a pointer to that memory, so the compiled code's writes are the slow side's
reads, and a sub-record (``cs.pid``) passes the same way.  Not :class:`numpy.record`:
numba types and unboxes a numpy record argument through its PEP 3118 buffer, whose format
string it rebuilds on every call (~9 us per record argument for these dtypes, measured),
and a numpy record's attribute access costs ~4 us a level; a :class:`Record` costs
~0.2 us per argument and per field.
"""

from __future__ import annotations

import numpy as np
from numba.extending import typeof_impl
from numba.np import numpy_support


class Record:
    """One record of a structured dtype, its fields as attributes.

    ``array`` is the one-element array holding it; ``data`` (a byte view of it) and
    ``_numba_type_`` are what numba reads to pass it to compiled code by reference.
    Assigning a name that is not a field raises (no silent typo).
    """

    __slots__ = ("array", "data", "_numba_type_", "_fields")

    def __init__(self, array: np.ndarray):
        set_ = object.__setattr__
        set_(self, "array", array)
        set_(self, "data", array.view(np.uint8))
        set_(self, "_numba_type_", _numba_type(array.dtype))
        fields = {}
        for name in array.dtype.names:
            view = array[name]
            sub = array.dtype.fields[name][0]
            if sub.names:
                fields[name] = _record(view)
            elif sub.subdtype is not None:
                fields[name] = view[0]  # a sub-array: its view
            else:
                fields[name] = view
        set_(self, "_fields", fields)

    @property
    def dtype(self) -> np.dtype:
        return self.array.dtype

    def copy(self) -> Record:
        """An independent copy, byte for byte (same dtype, so the same compiled code)."""
        return _record(self._copy_array())

    def _copy_array(self) -> np.ndarray:
        a = np.zeros(1, self.array.dtype)
        a.view(np.uint8)[:] = self.data  # numpy's own copy skips the padding bytes
        return a

    def __reduce__(self):
        return _record, (self._copy_array(),)

    def __repr__(self) -> str:
        return f"Record({self.array[0]!r})"


_NUMBA_TYPES: dict[np.dtype, object] = {}
_CLASSES: dict[np.dtype, type] = {}


def _numba_type(dtype: np.dtype):
    t = _NUMBA_TYPES.get(dtype)
    if t is None:
        t = _NUMBA_TYPES[dtype] = numpy_support.from_dtype(dtype)
    return t


def _field(name: str, scalar: bool) -> property:
    if scalar:
        def get(self):
            return self._fields[name].item(0)

        def put(self, value):
            self._fields[name][0] = value

        return property(get, put, doc=f"field {name!r}")

    def get_view(self):
        return self._fields[name]

    return property(get_view, doc=f"field {name!r} (a sub-record or sub-array)")


def _record(array: np.ndarray) -> Record:
    cls = _CLASSES.get(array.dtype)
    if cls is None:
        ns: dict = {"__slots__": ()}
        for name in array.dtype.names:
            sub = array.dtype.fields[name][0]
            ns[name] = _field(name, not sub.names and sub.subdtype is None)
        cls = _CLASSES[array.dtype] = type("Record", (Record,), ns)
    return cls(array)


@typeof_impl.register(Record)
def _typeof_record(val, c):
    return val._numba_type_


def new_record(dtype: np.dtype) -> Record:
    """A zeroed record of ``dtype``."""
    return _record(np.zeros(1, dtype))


def record_rows(array: np.ndarray) -> list[Record]:
    """A :class:`Record` viewing each row of the ``(N,)`` structured ``array``: compiled
    code takes the whole array (``array[k]`` is a record by reference there), the slow
    side reads and writes each row by name, in the same memory (a lockstep group's
    controllers and exciters, issue 22)."""
    if array.ndim != 1 or not array.flags.c_contiguous:
        raise ValueError("record_rows needs a contiguous (N,) structured array")
    return [_record(array[k:k + 1]) for k in range(array.shape[0])]


def stack_records(records: list[Record]) -> tuple[np.ndarray, list[Record]]:
    """The ``records`` (one dtype) copied into one ``(N,)`` array, and a
    :func:`record_rows` view of each row."""
    if not records or len({r.dtype for r in records}) != 1:
        raise ValueError("stack_records needs records of one dtype")
    a = np.zeros(len(records), records[0].dtype)
    rows = a.view(np.uint8).reshape(len(records), -1)
    for k, r in enumerate(records):
        rows[k] = r.data
    return a, record_rows(a)
