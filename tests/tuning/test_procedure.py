import json
import math

import pytest

from hydromodal.cli import main
from hydromodal.config import RigConfig
from hydromodal.tuning.procedure import tune_condition
from hydromodal.tuning.schedule import Schedule, load_schedule

CFG0 = RigConfig()
CFG450 = RigConfig().with_load_mass(450.0)


@pytest.fixture(scope="module")
def row_0kg_2hz():
    return tune_condition(CFG0, "nonlinear", 2.0, 0.03166)


@pytest.fixture(scope="module")
def row_450kg_6hz():
    return tune_condition(CFG450, "nonlinear", 6.0, 0.00352)


def test_k_spc_gives_critical_speed_within_2_pct(row_0kg_2hz):
    r = row_0kg_2hz
    assert r.steps["k_spc"].sr_m_s == pytest.approx(r.spc_m_s, rel=0.02)
    assert r.k_sp < r.k_spc
    assert r.steps["k_sp"].sr_m_s == pytest.approx(r.sp_m_s, rel=0.02)


def test_ultimate_gain_agrees_with_linear_gain_margin(row_0kg_2hz):
    r = row_0kg_2hz
    assert r.k_u == pytest.approx(r.k_u_linear, rel=0.15)
    assert 0.01 < r.t_u_s < 0.1
    zn = r.ziegler_nichols.to_json()
    assert zn["p"]["kp"] == pytest.approx(0.5 * r.k_u)
    assert zn["pid"]["td_s"] == pytest.approx(0.125 * r.t_u_s)


def test_k_os_above_k_spc_is_reported_not_used(row_0kg_2hz):
    r = row_0kg_2hz
    assert r.k_os is None and r.k_os_unrestricted > r.k_spc and r.k_os_above_k_spc
    assert any("above K_spc" in n for n in r.notes)


def test_k_sine_no_worse_than_reference_gain_and_compensated(row_0kg_2hz, row_450kg_6hz):
    for r in (row_0kg_2hz, row_450kg_6hz):
        assert abs(r.main_harmonic_error_pct) <= abs(
            r.reference.main_harmonic_error_pct) + 1e-9
        assert abs(r.compensated.main_harmonic_error_pct) <= 0.05


def test_missing_gain_is_reported_with_reason(row_450kg_6hz):
    r = row_450kg_6hz
    assert r.k_spc is None and r.steps["k_spc"].sr_m_s is None
    note = next(n for n in r.notes if n.startswith("K_spc"))
    assert "never reaches" in note and "largest Sr found" in note


def test_k_cd_is_the_largest_gain_without_overshoot(row_450kg_6hz):
    r = row_450kg_6hz
    assert r.steps["k_cd"].overshoot_pct <= 0.1 + 1e-9
    assert r.k_cd < r.k_os
    assert r.steps["k_os"].overshoot_pct == pytest.approx(10.0, abs=0.05)


def test_pd_cases_follow_table_2_5(row_450kg_6hz):
    from hydromodal.plant.linear import pole_summary

    ps = pole_summary(CFG450)
    cases = {p.case: p for p in row_450kg_6hz.pd}
    c1 = next(v for k, v in cases.items() if k.startswith("case 1"))
    assert c1.td_s > ps.td_limit_h1
    c2 = next(v for k, v in cases.items() if k.startswith("case 2"))
    assert ps.td_limit_sv < c2.td_s < ps.td_limit_h1


def test_schedule_round_trip_and_interpolation(tmp_path):
    s = Schedule([{"frequency_hz": 2.0, "kp": 4.0, "ti_s": math.inf, "td_s": 0.0},
                  {"frequency_hz": 4.0, "kp": 8.0, "ti_s": 1.0, "td_s": 0.01}])
    p = tmp_path / "s.toml"
    s.save(p)
    back = load_schedule(p, CFG0)
    assert back(3.0) == pytest.approx((6.0, 2.0, 0.005))
    assert back(1.0)[0] == 4.0 and back(9.0)[0] == 8.0
    p.write_text("[[point]]\nfrequency_hz = 2\nkp = -1\n")
    from hydromodal.errors import ConfigError

    with pytest.raises(ConfigError, match="point 1: kp"):
        load_schedule(p, CFG0)


def test_tune_cli_writes_tables_figures_schedule_and_modal_run_uses_it(capsys, tmp_path):
    out = tmp_path / "tune"
    code = main(["tune", "--load-mass", "450", "--freqs", "6,9", "--out", str(out), "--json",
                 "--quiet", "--workers", "1"])
    d = json.loads(capsys.readouterr().out)
    assert code == 0 and d["wall_s"] > 0 and len(d["conditions"]) == 2
    keys = {"frequency_hz", "amplitude_mm", "sp_mm_s", "k_u", "t_u_s", "k_spc", "k_sp", "k_os",
            "k_cd", "k_sine", "sr_at_k_spc_mm_s", "main_harmonic_error_pct",
            "static_error_pct", "main_harmonic_error_compensated_pct", "notes"}
    assert keys <= set(d["conditions"][0])
    for name in ("450kg-nonlinear-gains.md", "450kg-nonlinear-errors_k_sine.csv",
                 "speed-profiles-450kg.png", "errors-vs-frequency.png"):
        assert (out / name).stat().st_size > 100
    sched = out / "schedule-450kg-nonlinear.toml"
    assert sched.exists()
    plan = tmp_path / "plan.txt"
    plan.write_text("6 3.52\n9 1.56\n")
    code = main(["modal", "run", str(plan), "--config", "450kg", "--schedule", str(sched),
                 "--json", "--quiet"])
    res = json.loads(capsys.readouterr().out)
    assert code == 0
    assert all(m["status"] == "ok" and abs(m["main_harmonic_error_pct"]) <= 0.05
               for m in res["modes"])
    gains = [e["message"] for e in res["events"] if e["kind"] == "gains"]
    assert len(gains) == 2  # one scheduled gain set per mode


def test_k_sine_searched_below_k_os_with_sensitivity_and_what_is_left(row_450kg_6hz):
    """§2.3.3 (issue 13): at 450 kg K_sine lies at or below K_OS (non-oscillatory steps),
    its error for the compensator and its sensitivity (point per % of gain) reported."""
    r = row_450kg_6hz
    assert r.k_sine_upper_gain == "K_OS" and r.k_sine <= r.k_os * (1 + 1e-9)
    assert r.k_sine == pytest.approx(0.986, rel=0.10)  # Table 2.8, 6 Hz
    left = r.compensator_need
    assert left.within_authority and left.error_pct == r.main_harmonic_error_pct
    s = r.sensitivity
    # a larger gain lifts the response (error falls): negative, below 1 point per %
    assert -1.0 < s["k_sine"] < 0 and s["k_os"] is not None


def test_the_json_row_is_the_result_in_thesis_units(row_0kg_2hz, row_450kg_6hz):
    """``to_json`` writes the documented keys (tuning/condition.py) in mm, mm/s and %,
    with no NaN or inf left (strict JSON)."""
    for r in (row_0kg_2hz, row_450kg_6hz):
        j = r.to_json()
        json.dumps(j, allow_nan=False)
        assert j["amplitude_mm"] == pytest.approx(r.amplitude_m * 1e3)
        assert j["spc_mm_s"] == pytest.approx(r.spc_m_s * 1e3)
        for g in ("k_spc", "k_sp", "k_os", "k_cd", "k_u"):
            sr = r.steps[g].sr_m_s
            assert j[f"sr_at_{g}_mm_s"] == (None if sr is None else pytest.approx(sr * 1e3))
        assert j["k_os"] == r.k_os and j["k_os_unrestricted"] == r.k_os_unrestricted
        assert j["main_harmonic_error_compensated_pct"] == pytest.approx(
            r.compensated.main_harmonic_error_pct)
        assert j["reference_gain"]["gain"] == r.reference.gain
        h = r.harmonics[0]
        assert j["harmonics"][0]["amplitude_mm"] == pytest.approx(h.amplitude_m * 1e3)
        assert j["notes"] == list(r.notes) and len(j) == 40
