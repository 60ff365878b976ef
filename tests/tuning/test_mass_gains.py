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


@pytest.mark.slow  # ~5 s
def test_tune_mass_gains_cli_on_a_faster_twin(tmp_path, capsys):
    """``tune --mass-gains`` runs the rule on the --config twin: a twin with 30 % more loop
    gain needs a lower Kp at 450 kg than the shipped 1.2."""
    import json

    from hydromodal.cli.main import main

    p = tmp_path / "rig.toml"
    p.write_text("[servovalve]\nflow_gain_scale = 7.19\n")
    assert main(["tune", "--mass-gains", "--load-mass", "450", "--config", str(p),
                 "--json"]) == 0
    (row,) = json.loads(capsys.readouterr().out)["mass_gains"]
    assert row["shipped_kp"] == pytest.approx(1.2) and row["kp"] < 1.2
