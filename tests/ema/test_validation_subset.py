"""A fixed subset of the validation suite, through the simulated rig (the whole suite is
``benchmarks/bench_ema_suite.py``): random structures nobody tuned for."""

import pytest

from hydromodal.config import load_config
from hydromodal.ema import generator as gen
from hydromodal.ema.run import EmaSettings, run_ema
from hydromodal.ema.validation import score


# seed 0: 7 modes, 9 sensors, a close pair one half-power bandwidth apart, 0.30 % damping,
#         mount participation 0.23, modes at 1.046 and 9.79 Hz (near both range ends)
# seed 3: 7 modes seen by only 3 sensors, a pair 0.99 bandwidths apart
@pytest.mark.parametrize("seed", [0, 3])
def test_random_structure_every_detectable_mode_found(seed):
    st = gen.random_structure(seed)
    r = run_ema(load_config("450kg"), st, 1.0, 10.0, EmaSettings(dwell=False))
    sc = score(st, r.modes)
    assert r.trips == []
    assert sc.found == sc.detectable and sc.missed == []
    assert sc.spurious == 0
    assert sc.bad == []  # frequency within 0.2 %, damping within 5 %, MAC >= 0.98
    assert sum(s["rig_time_s"] for s in r.stages) <= 1800
    assert all(m.confidence in ("high", "medium") for m in r.modes)
