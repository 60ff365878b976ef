import numpy as np
import pytest

from hydromodal.config import RigConfig
from hydromodal.plant.compiled import (
    NO_COUPLING,
    NO_FORCES,
    NO_MODE_STATE,
    NO_MODES,
    clamp_current,
    field_terms,
    plant_params,
    plant_state,
    plant_step,
    plant_work,
    rhs,
    substeps,
)


def _rates(p, z, current):
    dz = plant_state()
    rhs(z, NO_MODE_STATE, current, p, NO_MODES, NO_COUPLING, field_terms(), NO_FORCES, 0, dz,
        NO_MODE_STATE)
    return dz


def _dpl(model, pl, q, v=0.0):
    p = plant_params(RigConfig(), model)
    z = plant_state()
    z.v, z.pl, z.q = v, pl, q
    return _rates(p, z, 0.0).pl, p


def test_flow_laws_agree_at_zero_load_pressure():
    a, _ = _dpl("linear", 0.0, 1e-4)
    b, _ = _dpl("nonlinear", 0.0, 1e-4)
    assert a == pytest.approx(b, rel=1e-12)


def test_nonlinear_flow_law_per_direction_eq_1_20():
    ps = plant_params(RigConfig()).ps
    pl = 0.5 * ps
    k = plant_params(RigConfig())
    b2v0, c1 = k.b2v0, k.c1
    # flow into the loaded chamber: reduced by sqrt((Ps - Pl)/Ps)
    d_pos, _ = _dpl("nonlinear", pl, 1e-4)
    assert d_pos / b2v0 + c1 * pl == pytest.approx(1e-4 * np.sqrt(0.5), rel=1e-12)
    # reversed flow against the same pressure: enlarged by sqrt((Ps + Pl)/Ps)
    d_neg, _ = _dpl("nonlinear", pl, -1e-4)
    assert d_neg / b2v0 + c1 * pl == pytest.approx(-1e-4 * np.sqrt(1.5), rel=1e-12)


def test_linear_flow_law_uses_c_h_slope_eq_1_24():
    cfg = RigConfig()
    k = plant_params(cfg, "linear")
    pl = 1e6
    d, _ = _dpl("linear", pl, 0.0)
    assert d == pytest.approx(-k.b2v0 * k.ch * pl)


def test_manifold_closed_stops_valve_flow():
    p = plant_params(RigConfig())
    p.oil = False
    z = plant_state()
    z.q = 1e-4
    assert _rates(p, z, 0.05).pl == 0.0


def test_current_saturation_eq_2_15():
    p = plant_params(RigConfig())
    assert clamp_current(1.0, p) == p.isat
    assert clamp_current(-1.0, p) == -p.isat
    assert clamp_current(0.01, p) == 0.01


@pytest.mark.parametrize("model", ["linear", "nonlinear"])
def test_end_stops_eq_2_13_and_pressure_bound_eq_2_14(model):
    p = plant_params(RigConfig(), model)
    z = plant_state()
    xs = []
    for _ in range(5000):  # 1 s at full current, open loop: runs into the stop
        plant_step(z, NO_MODE_STATE, p, NO_MODES, NO_COUPLING, field_terms(), NO_FORCES, 0,
                   1.0, 2e-4, 1, plant_work(0))
        xs.append(z.x)
        assert abs(z.pl) <= p.ps
    assert max(xs) <= p.xmax
    assert z.x == p.xmax
    assert z.v == 0.0


def test_automatic_substeps_keep_rk4_stable():
    cfg = RigConfig()
    n = substeps(cfg)
    from hydromodal.plant.linear import pole_summary

    rho = np.max(np.abs(pole_summary(cfg).poles))
    assert rho / cfg.controller.rate_hz / n <= 1.5
    assert n >= 1
