"""The one JSON helper: numpy values to Python, non-finite floats to null (or text)."""

from __future__ import annotations

import math
import sys
from typing import Any


def json_safe(obj: Any, inf_as_text: bool = False) -> Any:
    """JSON-safe copy of ``obj``: dicts, lists, tuples, numpy arrays and scalars.

    NaN becomes ``None``; +-inf becomes ``None`` or, with ``inf_as_text`` (the panel,
    where an integral time of inf means "no integral action"), ``"inf"``/``"-inf"``.
    numpy is never imported here: no numpy object exists unless it was.
    """
    if isinstance(obj, dict):
        return {k: json_safe(v, inf_as_text) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v, inf_as_text) for v in obj]
    np = sys.modules.get("numpy")
    if np is not None and isinstance(obj, np.ndarray):
        return json_safe(obj.tolist(), inf_as_text)
    if np is not None and isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        if math.isnan(obj) or not inf_as_text:
            return None
        return "inf" if obj > 0 else "-inf"
    return obj
