"""Issue 24, items 13-14: `hydromodal modal run --config noise.toml` on a noisy LVDT runs
the Table 2.3 plan — the pre-flight judges what the supervision acts on, the averaging
follows the operator's tolerance and the rig time stays near what the noise allows."""

import json
import subprocess
import sys

import pytest


def _modal_run(tmp_path, noise_v):
    cfg = tmp_path / f"noise-{noise_v:g}.toml"
    cfg.write_text(f"[simulated_rig]\nlvdt_noise_v = {noise_v!r}\n" if noise_v else "")
    r = subprocess.run([sys.executable, "-m", "hydromodal.cli", "modal", "run", "--config",
                        str(cfg), "--json", "--quiet"], capture_output=True, text=True,
                       timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout)


def test_five_mv_runs_the_table_2_3_plan_through_the_preflight_within_tolerance(tmp_path):
    d = _modal_run(tmp_path, 0.005)  # no --skip-preflight: it used to refuse mode 16
    assert not d["trips"] and d["n_modes"] == 17
    assert d["tolerance_pct"] == 0.05 and d["tolerance_sigmas"] == 3.0  # the defaults
    for m in d["modes"]:
        assert m["status"] == "ok", m
        assert abs(m["main_harmonic_error_pct"]) <= 0.05, m
        assert abs(m["true_main_harmonic_error_pct"]) <= 0.05, m
        assert 0 < m["sigma_pct"] <= 0.05 / 3 * 1.02, m
    print(f"\n5 mV: rig time {d['rig_time_s']:.0f} s, the noise's minimum "
          f"{d['minimum_rig_time_s']:.0f} s")
    assert d["rig_time_s"] <= 2.0 * d["minimum_rig_time_s"]


def test_one_mv_costs_at_most_three_times_the_noise_free_rig_time(tmp_path):
    quiet = _modal_run(tmp_path, 0.0)
    noisy = _modal_run(tmp_path, 0.001)
    assert not noisy["trips"] and all(m["status"] == "ok" for m in noisy["modes"])
    assert all(abs(m["main_harmonic_error_pct"]) <= 0.05 for m in noisy["modes"])
    print(f"\n1 mV: rig time {noisy['rig_time_s']:.0f} s against {quiet['rig_time_s']:.0f} s "
          "without noise")
    assert quiet["lvdt_noise_m_rms"] == 0.0
    assert noisy["rig_time_s"] <= 3.0 * quiet["rig_time_s"]
    assert noisy["rig_time_s"] == pytest.approx(sum(m["duration_s"] for m in noisy["modes"]))
