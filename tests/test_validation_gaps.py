"""Issue 11, validation gaps: values that guarantee a trip or switch one off are refused;
BOM files are read; other encodings give a one-line error, exit 2."""

import json
import subprocess
import sys

import pytest

from hydromodal.cli import main
from hydromodal.config import RigConfig, config_from_dict, load_config
from hydromodal.errors import ConfigError
from hydromodal.runtime.plan import load_plan


def cli(*argv):
    return subprocess.run([sys.executable, "-m", "hydromodal.cli", *argv], capture_output=True,
                          text=True, timeout=300)


def test_fade_cycles_zero_refused():
    with pytest.raises(ConfigError, match="fade_cycles.*velocity step"):
        config_from_dict({"generator": {"fade_cycles": 0}})


@pytest.mark.parametrize("name", ["following_error_abs_m", "following_error_rel",
                                  "following_error_time_s", "acceleration_trip_factor",
                                  "acceleration_time_s", "valve_saturation_time_s",
                                  "pressure_debounce_s", "overrun_limit_s",
                                  "heartbeat_timeout_s", "lvdt_stuck_time_s",
                                  "lvdt_stuck_current_a", "lvdt_rail_margin_v"])
def test_safety_threshold_that_switches_a_trip_off_refused(name):
    with pytest.raises(ConfigError, match=f"{name}.*switches the trip off"):
        config_from_dict({"safety": {name: 1e9}})
    config_from_dict({"safety": {name: getattr(RigConfig().safety, name)}})  # defaults pass


def test_bom_plan_and_config_are_read(tmp_path):
    plan = tmp_path / "plan.txt"
    plan.write_bytes("\ufeff# Excel\n3\t5\n".encode())
    assert len(load_plan(plan, RigConfig()).dwells) == 1
    cfg = tmp_path / "c.toml"
    cfg.write_bytes("\ufeff[load]\nmass_kg = 12.0\n".encode())
    assert load_config(cfg).load.mass_kg == 12.0


@pytest.mark.parametrize("encoding", ["utf-16", "latin-1"])
def test_config_in_another_encoding_one_line_error_exit_2(tmp_path, encoding):
    cfg = tmp_path / "c.toml"
    cfg.write_bytes("# Prüfstand\n[load]\nmass_kg = 12.0\n".encode(encoding))
    r = cli("plan", "check", "--config", str(cfg))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "UTF-8" in r.stderr


def test_utf16_plan_one_line_error(tmp_path):
    plan = tmp_path / "p.txt"
    plan.write_bytes("3 5\n".encode("utf-16"))
    r = cli("plan", "check", str(plan))
    assert r.returncode == 2 and "UTF-8" in r.stderr and "Traceback" not in r.stderr


def test_modal_fault_after_the_end_says_it_never_acted(capsys, tmp_path):
    plan = tmp_path / "p.txt"
    plan.write_text("8 1.5\n")
    code = main(["modal", "run", str(plan), "--fault", "estop@500", "--json", "--quiet"])
    out, err = capsys.readouterr()
    d = json.loads(out)
    assert code == 0 and d["faults_not_applied"] == [{"kind": "estop", "time_s": 500.0}]
    assert "never acted" in err
