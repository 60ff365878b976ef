"""Issue 11: free signals and gains are checked like plans, before anything moves."""

import json
import math
import subprocess
import sys

import pytest

from hydromodal.config import RigConfig, load_config
from hydromodal.config.limits import GAIN_RANGES, sine_problems
from hydromodal.errors import InputError
from hydromodal.rig.simulate import with_gains
from hydromodal.runtime.plan import default_plan_path, load_plan
from hydromodal.runtime.preflight import gain_problem, loop_prediction, plan_problems
from hydromodal.ui.panel import Panel


def cli(*argv):
    return subprocess.run([sys.executable, "-m", "hydromodal.cli", *argv], capture_output=True,
                          text=True, timeout=300)


def test_one_envelope_for_plans_and_free_sines():
    cfg = RigConfig()
    assert any("acceleration" in p for p in sine_problems(cfg, 5.0, 0.010))
    # 2 Hz 90 mm with a raised acceleration limit still runs above the critical speed
    cfg50 = RigConfig()
    cfg50.limits.max_acceleration_m_s2 = 50.0
    bad = sine_problems(cfg50, 2.0, 0.090)
    assert len(bad) == 1 and "critical speed" in bad[0]
    assert sine_problems(cfg, 2.0, 0.03166) == []


@pytest.mark.parametrize("argv, words", [
    (("--frequency", "5", "--amplitude", "10"), "acceleration"),
    (("--frequency", "2", "--amplitude", "90", "--max-accel", "50"), "critical speed"),
])
def test_free_sine_beyond_the_envelope_refused_before_motion(tmp_path, argv, words):
    out = tmp_path / "r.h5"
    r = cli("free", "sine", *argv, "--out", str(out))
    assert r.returncode == 2 and words in r.stderr and "Traceback" not in r.stderr
    assert "nothing was run" in r.stderr and not out.exists()


def test_ultimate_gain_from_the_linear_model():
    cfg = RigConfig()
    p = loop_prediction(cfg, cfg.controller.kp, cfg.controller.ti_s, cfg.controller.td_s)
    # thesis units since issue 13 (K_u = 35.7 with A-I's physical loop gain, / 5.53)
    assert p.stable and 6 < p.ku < 7
    assert gain_problem(cfg, 3.6, math.inf, 0.002) is None
    msg = gain_problem(cfg, 1000.0, math.inf, 0.002)
    assert "ultimate gain" in msg and "K_u = 6.45" in msg
    a1 = load_config("thesis-a1")
    assert 30 < loop_prediction(a1, 20.0, math.inf, 0.002).ku < 40


def test_free_with_an_unstable_kp_refused_unless_forced():
    r = cli("free", "sine", "--frequency", "2", "--amplitude", "5", "--kp", "1000")
    assert r.returncode == 2 and "ultimate gain" in r.stderr and "--force-gains" in r.stderr
    r = cli("free", "sine", "--frequency", "2", "--amplitude", "5", "--kp", "1000",
            "--force-gains", "--duration", "1", "--json")
    assert r.returncode == 1 and json.loads(r.stdout)["trips"]  # the supervisor catches it


def test_kp_zero_refused_everywhere(tmp_path):
    assert GAIN_RANGES["kp"].problem(0.0)
    r = cli("free", "sine", "--frequency", "2", "--amplitude", "5", "--kp", "0")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    p = tmp_path / "c.toml"
    p.write_text("[controller]\nkp = 0.0\n")
    r = cli("modal", "run", "--config", str(p))
    assert r.returncode == 2 and "kp" in r.stderr and "nothing would move" in r.stderr


def test_panel_refuses_unstable_gains_and_free_sines_beyond_the_envelope(tmp_path):
    panel = Panel(RigConfig(), runs_dir=tmp_path, realtime=False)
    panel.command("me", {"cmd": "take_control"})
    with pytest.raises(InputError, match="ultimate gain"):
        panel.command("me", {"cmd": "gains", "kp": 1000, "ti_s": "inf", "td_s": 0.002})
    with pytest.raises(InputError, match="Kp"):
        panel.command("me", {"cmd": "gains", "kp": 0, "ti_s": "inf", "td_s": 0.002})
    panel.command("me", {"cmd": "gains", "kp": 5, "ti_s": "inf", "td_s": 0.002})
    with pytest.raises(InputError, match="acceleration"):
        panel.command("me", {"cmd": "signal", "kind": "sine", "amplitude_mm": 10,
                             "frequency_hz": 5})


def test_preflight_load_mass_with_fixed_0kg_gains_refused_with_shortfall_and_remedy(tmp_path):
    cfg = with_gains(RigConfig(), kp=2.9, td=0.002).with_load_mass(450)
    assert cfg.controller.gain_set == "fixed" and cfg.controller.kp == 2.9
    problems = plan_problems(cfg, load_plan(default_plan_path(), cfg))
    assert problems and all("short" in p or "ultimate" in p for p in problems)
    assert "450 kg gives Kp 1.2, Td 2 ms" in problems[0]
    fixed = tmp_path / "rig.toml"
    fixed.write_text("[controller]\nkp = 2.9\n")  # gains written: they stay fixed
    r = cli("modal", "run", "--config", str(fixed), "--load-mass", "450", "--quiet")
    assert r.returncode == 2 and "pre-flight" in r.stderr and "R_c" in r.stderr
    assert "Traceback" not in r.stderr


@pytest.mark.parametrize("mass", [0.0, 75.0, 250.0, 375.0, 450.0])
def test_preflight_passes_with_the_mass_choosing_the_gains(mass):
    """Issue 13: the load mass alone chooses gains that run the Table 2.3 plan, at the
    table's rows and between them (config/gains.py, interpolated)."""
    cfg = load_config(None).with_load_mass(mass)
    assert cfg.controller.gain_set == "load-mass"
    assert plan_problems(cfg, load_plan(default_plan_path(), cfg)) == []


def test_preflight_passes_the_450kg_preset():
    cfg = load_config("450kg")
    assert plan_problems(cfg, load_plan(default_plan_path(), cfg)) == []


def test_free_fault_after_the_end_of_the_run_refused():
    r = cli("free", "sine", "--frequency", "2", "--amplitude", "5", "--duration", "2",
            "--fault", "estop@30")
    assert r.returncode == 2 and "never act" in r.stderr
