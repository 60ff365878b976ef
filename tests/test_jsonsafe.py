import math

import numpy as np

from hydromodal.jsonsafe import json_safe


def test_numpy_and_non_finite_values():
    obj = {"a": np.float64(1.5), "b": [np.int32(2), math.nan], "c": np.array([1.0, math.inf]),
           "d": (-math.inf, "x")}
    assert json_safe(obj) == {"a": 1.5, "b": [2, None], "c": [1.0, None], "d": [None, "x"]}
    assert json_safe(obj, inf_as_text=True)["c"] == [1.0, "inf"]
    assert json_safe(-math.inf, inf_as_text=True) == "-inf"
    assert json_safe(math.nan, inf_as_text=True) is None
