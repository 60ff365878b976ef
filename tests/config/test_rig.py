import math

import pytest

from hydromodal.config import RigConfig, config_from_dict, load_config
from hydromodal.errors import ConfigError


def test_defaults_are_appendix_a1():
    cfg = load_config(None)
    assert cfg.actuator.area_1_m2 == 5.9e-4
    assert cfg.hydraulics.bulk_modulus_pa == 1.8e9
    assert cfg.hydraulics.supply_pressure_pa == 20.7e6
    assert cfg.servovalve.rated_flow_m3_s == 9e-4
    assert cfg.controller.rate_hz == 5000
    assert math.isinf(cfg.controller.ti_s)


def test_derived_gains_eq_2_10_2_11_1_18():
    cfg = RigConfig()
    assert cfg.kw_v_m == pytest.approx(10.0 / 0.206)  # ±5 V over 206 mm
    assert cfg.ksa_a_v == pytest.approx(0.1 / 20.0)  # ±50 mA over ±10 V
    assert cfg.ksv_m3_s_a == pytest.approx(9e-4 / 0.05)
    assert cfg.stroke_max_m == pytest.approx(0.103)
    assert cfg.stroke_min_m == pytest.approx(-0.103)


def test_toml_round_trip(tmp_path):
    cfg = RigConfig().with_load_mass(450.0)
    p = tmp_path / "rig.toml"
    cfg.save(p)
    back = load_config(p)
    assert back == cfg
    assert math.isinf(back.controller.ti_s)


@pytest.mark.parametrize(
    ("data", "needle"),
    [
        ({"actuator": {"area_1_m2": -1.0}}, "[actuator] area_1_m2"),
        ({"hydraulics": {"supply_pressure_pa": 35e6}}, "supply_pressure_pa"),
        ({"hydraulics": {"supply_pressure_pa": 10e6}}, "20-31 MPa"),
        ({"load": {"mass_kg": float("nan")}}, "NaN"),
        ({"actuator": {"flux": 1.0}}, "unknown key [actuator] flux"),
        ({"pump": {"x": 1.0}}, "unknown section [pump]"),
        ({"controller": {"kp": "fast"}}, "must be a number"),
        ({"controller": {"derivative_on": "both"}}, "derivative_on"),
        ({"transducer": {"filter_order": 3}}, "filter_order"),
        ({"controller": {"td_s": -0.1}}, "[controller] td_s"),
        ({"servovalve": {"damping_ratio": 0.0}}, "damping_ratio"),
        ({"actuator": {"double_rod": 1}}, "true or false"),
        ({"load": {"stiffness_n_m": float("inf")}}, "infinite"),
    ],
)
def test_invalid_values_are_refused_with_field_named(data, needle):
    with pytest.raises(ConfigError) as exc:
        config_from_dict(data, "rig.toml")
    assert needle in str(exc.value)
    assert "rig.toml" in str(exc.value)


def test_bad_toml_names_file(tmp_path):
    p = tmp_path / "broken.toml"
    p.write_text("[actuator\narea_1_m2 = 1")
    with pytest.raises(ConfigError, match="broken.toml: not valid TOML"):
        load_config(p)


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "nope.toml")


def test_ti_inf_string_accepted():
    cfg = config_from_dict({"controller": {"ti_s": "inf", "kp": 2}})
    assert math.isinf(cfg.controller.ti_s)
    assert cfg.controller.kp == 2.0


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), 2.5, "3"])
def test_integer_fields_refuse_non_integers(bad):
    """Found by the fuzz suite: NaN or inf in an integer field raised ValueError."""
    from hydromodal.config import config_from_dict
    from hydromodal.errors import ConfigError

    with pytest.raises(ConfigError, match=r"\[compensator\] cycles_per_update .* integer"):
        config_from_dict({"compensator": {"cycles_per_update": bad}}, "x.toml")


def test_presets_of_issue_13_load_and_differ_where_documented():
    """Default twin = measured loop gain and leakage (model-notes §2a); thesis-a1 = A-I."""
    from hydromodal.config import load_config

    d, a1, sim = load_config("default"), load_config("thesis-a1"), load_config("thesis-sim")
    assert d.servovalve.flow_gain_scale == pytest.approx(5.53)
    assert d.hydraulics.internal_leakage_m5_n_s == pytest.approx(3.0e-12)
    assert a1.servovalve.flow_gain_scale == 1.0 and a1.controller.kp == 20.0
    assert sim.transducer.filter_cutoff_hz == 500.0
    assert load_config("450kg").controller.kp == pytest.approx(1.2)


def test_flow_gain_scale_and_piston_fields_are_validated():
    from hydromodal.config import config_from_dict
    from hydromodal.errors import ConfigError

    with pytest.raises(ConfigError, match=r"\[servovalve\] flow_gain_scale = 0.0 breaks"):
        config_from_dict({"servovalve": {"flow_gain_scale": 0.0}}, "r.toml")
    with pytest.raises(ConfigError, match=r"\[actuator\] piston_stiffness_n_m"):
        config_from_dict({"actuator": {"piston_stiffness_n_m": -1.0}}, "r.toml")
