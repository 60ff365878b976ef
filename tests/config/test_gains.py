"""The load mass chooses the gains unless a configuration gives them (issue 13)."""

from __future__ import annotations

import math

import pytest

from hydromodal.config import RigConfig, load_config
from hydromodal.config.gains import LOAD_MASS_GAINS, gains_for_load_mass
from hydromodal.errors import ConfigError
from hydromodal.rig.simulate import with_gains


def test_table_rows_and_linear_interpolation_between_them():
    for m, kp, ti, td in LOAD_MASS_GAINS:
        assert gains_for_load_mass(m) == (kp, ti, td)
    kp, ti, td = gains_for_load_mass(375.0)  # half-way between 300 (1.4) and 450 (1.2)
    assert kp == pytest.approx(1.3) and math.isinf(ti) and td == pytest.approx(0.002)
    assert gains_for_load_mass(2000.0) == LOAD_MASS_GAINS[-1][1:]  # held beyond the last
    assert [r[1] for r in LOAD_MASS_GAINS] == sorted((r[1] for r in LOAD_MASS_GAINS),
                                                     reverse=True)


def test_default_configuration_is_the_0kg_row():
    c = RigConfig().controller
    assert (c.kp, c.ti_s, c.td_s) == gains_for_load_mass(0.0)
    assert c.gain_set == "load-mass"


def test_mass_alone_chooses_the_gains(tmp_path):
    assert RigConfig().with_load_mass(450).controller.kp == pytest.approx(1.2)
    p = tmp_path / "rig.toml"
    p.write_text("[load]\nmass_kg = 100\n")
    c = load_config(p).controller
    assert (c.gain_set, c.kp) == ("load-mass", 2.0)
    assert load_config("450kg").controller.kp == pytest.approx(1.2)


def test_gains_written_in_the_file_are_kept_and_fixed(tmp_path):
    p = tmp_path / "rig.toml"
    p.write_text("[load]\nmass_kg = 450\n[controller]\nkp = 2.5\n")
    cfg = load_config(p)
    assert (cfg.controller.gain_set, cfg.controller.kp) == ("fixed", 2.5)
    assert cfg.with_load_mass(0).controller.kp == 2.5  # fixed gains do not follow the mass
    f = with_gains(RigConfig(), kp=3.0).with_load_mass(450)
    assert (f.controller.gain_set, f.controller.kp) == ("fixed", 3.0)


def test_round_trip_keeps_the_resolved_gains(tmp_path):
    cfg = RigConfig().with_load_mass(250.0)
    p = tmp_path / "rig.toml"
    cfg.save(p)
    assert load_config(p) == cfg


def test_unknown_gain_set_is_refused(tmp_path):
    p = tmp_path / "rig.toml"
    p.write_text('[controller]\ngain_set = "auto"\n')
    with pytest.raises(ConfigError, match=r"\[controller\] gain_set"):
        load_config(p)


def test_partial_gains_take_the_rest_from_the_row_of_the_mass(tmp_path):
    p = tmp_path / "rig.toml"
    p.write_text("[load]\nmass_kg = 450\n[controller]\ntd_s = 0.001\n")
    c = load_config(p).controller
    assert (c.gain_set, c.kp, c.td_s) == ("fixed", 1.2, 0.001)


def test_a_saved_load_mass_file_follows_an_edited_mass(tmp_path):
    p = tmp_path / "rig.toml"
    RigConfig().with_load_mass(250.0).save(p)
    p.write_text(p.read_text().replace("mass_kg = 250.0", "mass_kg = 450.0"))
    assert load_config(p).controller.kp == pytest.approx(1.2)
