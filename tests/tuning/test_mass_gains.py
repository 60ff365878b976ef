"""The shipped load-mass gain table is what its rule derives on the default twin."""

from __future__ import annotations

import pytest

from hydromodal.config import RigConfig
from hydromodal.config.gains import LOAD_MASS_GAINS
from hydromodal.runtime.plan import default_plan_path, load_plan
from hydromodal.tuning.mass_gains import derive_mass_gain


@pytest.mark.slow  # ~5 s a row
@pytest.mark.parametrize("row", [0, 2, 3, 6, 7])
def test_shipped_row_is_derived_again(row):
    mass, kp, _, td = LOAD_MASS_GAINS[row]
    cfg = RigConfig().with_load_mass(mass)
    assert derive_mass_gain(cfg, load_plan(default_plan_path(), cfg), td) == pytest.approx(kp)
