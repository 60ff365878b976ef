"""The EMA desk (issue 23): the plan a rig-time budget allows, the live FRFs, uploads
refused with the file named, past runs opened and identified again without the rig."""

import math

import numpy as np
import pytest

from hydromodal.config import load_config
from hydromodal.ema.desk import EmaDesk, EmaJob, LiveFrf, parse_structure, plan_settings
from hydromodal.ema.multisine import design_multisine
from hydromodal.ema.run import NOMINAL_PERIODS
from hydromodal.ema.store import SurveyStore
from hydromodal.ema.survey import Survey
from hydromodal.errors import ConfigError, InputError
from hydromodal.plant.structure import default_structure_path, load_structure
from hydromodal.rig.base import RECORD_FIELDS, Block

CFG = load_config("450kg")
BRIDGE = load_structure(default_structure_path())


def test_the_budget_sets_the_survey_cap_and_bounds_the_test():
    st, plan = plan_settings(CFG, BRIDGE, 1.0, 10.0, 900.0)
    n = NOMINAL_PERIODS * 100.0  # 0.02 Hz lines: 100 s periods
    refine, share, rest = 0.5 * n, st.dwell_budget, st.rest_s
    # rest + S + R + d (rest + N + R) = the budget, exactly
    assert st.max_survey_s == pytest.approx(900 - rest - refine - share * (rest + n + refine))
    assert plan["most_s"] == pytest.approx(900.0)
    assert plan["least_s"] == pytest.approx(rest + n + refine + share * (rest + n + refine))
    assert plan["lines"] == 450 and plan["period_s"] == 100.0
    # the multisine's peaks within the envelope (the design's 70 % margin)
    pk = plan["peaks"]
    assert pk["acceleration_m_s2"] <= 0.7 * pk["max_acceleration_m_s2"] + 1e-9
    assert pk["velocity_mm_s"] <= 0.7 * pk["critical_speed_mm_s"] / math.sqrt(3) * 1.7


@pytest.mark.parametrize("kw, needle", [
    (dict(budget_s=500.0), "this test needs at least 868 s"),
    (dict(budget_s=500.0, dwell=False, rest_s=0.0), "needs at least 600 s"),
    (dict(f_hi=1.1), "holds only 5 survey lines"),
    (dict(f_hi=60.0), "above limits.max_frequency_hz"),
    (dict(survey="stepped"), "runs the multisine survey"),
])
def test_what_the_budget_cannot_buy_is_refused_with_the_figure(kw, needle):
    f_hi = kw.pop("f_hi", 10.0)
    args = {"budget_s": 900.0, **kw}
    with pytest.raises(InputError, match=needle):
        plan_settings(CFG, BRIDGE, 1.0, f_hi, **args)


def test_upload_refused_with_the_upload_named():
    text = default_structure_path().read_text().replace("coordinates = [20.0, 0.0, 0.0]\n", "")
    with pytest.raises(ConfigError) as exc:
        parse_structure("my bridge.toml", text)
    msg = str(exc.value)
    assert msg.startswith("mybridge.toml: geometry is all or nothing: sensor 'A2'")
    assert "/tmp" not in msg
    assert parse_structure("ok.toml", default_structure_path().read_text()).has_geometry


def test_live_frf_reads_the_ratio_at_every_line_once_a_period_is_in():
    """Force and accelerations made of the design's lines with known ratios: the live
    view gives |H| at every line from the first whole period on, the average and the
    coherence (1, noise-free) after two."""
    design = design_multisine(CFG, 1.0, 3.0, 0.1)  # 20 s periods, 20 lines
    fs = CFG.controller.rate_hz
    ratio = np.array([2.0, 0.5]) * 1e-4  # two sensors, |H| per sensor
    live = LiveFrf(CFG, 2, design)
    live.start_multisine()
    amp = 1.0 + np.arange(design.lines_hz.size)
    block_n = 500
    rows = len(RECORD_FIELDS)
    t_end = 5 * design.period_s
    snaps = []
    for k0 in range(0, int(t_end * fs), block_n):
        t = (k0 + np.arange(block_n)) / fs
        ph = 2 * np.pi * design.lines_hz[:, None] * t[None, :]
        force = (amp[:, None] * np.cos(ph)).sum(axis=0)
        acc = [(r * amp[:, None] * np.cos(ph + 0.3)).sum(axis=0) for r in ratio]
        data = np.zeros((rows + 3, block_n))
        data[rows] = force
        data[rows + 1:] = acc
        live.add(Block(data, (*RECORD_FIELDS, "force", "acc_a", "acc_b")))
        if k0 % int(design.period_s * fs) == 0:
            snaps.append(live.snapshot())
    first = snaps[0]
    assert "abs" not in first and first["filling"] < 0.01  # the first block only
    last = live.snapshot()
    assert last["periods"] == 4  # five periods, the first (the fade-in) left out
    h = np.array(last["abs"])
    assert h.shape == (2, 20)
    # the line in the middle of the band: away from the live low-pass and its edges
    np.testing.assert_allclose(h[:, 2:-2], ratio[:, None] * np.ones((2, 16)), rtol=2e-3)
    np.testing.assert_allclose(np.array(last["coherence"]), 1.0, atol=1e-6)
    live.end_multisine()
    for k0 in range(0, int(4 * fs), block_n):  # a stepped point: 4 s of one sine
        t = (k0 + np.arange(block_n)) / fs
        data = np.zeros((rows + 3, block_n))
        data[rows] = np.sin(2 * np.pi * 2.05 * t)
        data[rows + 1:] = ratio[:, None] * np.sin(2 * np.pi * 2.05 * t - 1.0)
        live.add(Block(data, (*RECORD_FIELDS, "force", "acc_a", "acc_b")))
    live.stepped_point(2.05, "refine 1")  # the phasors of its last whole cycles
    assert live.points[0]["abs"] == pytest.approx(list(ratio), rel=2e-3)
    assert live.snapshot()["periods"] == 4  # the sine is no multisine period


def _run_file(runs, name="ema-past"):
    """A run folder whose ema.h5 holds the footbridge's true FRFs (a test's record)."""
    d = runs / name
    d.mkdir(parents=True)
    f = np.linspace(1.0, 10.0, 451)
    h = BRIDGE.accelerance(f)
    s = Survey()
    for j, fj in enumerate(f):
        s.add(fj, h[:, j], 1e-6 * np.abs(h).max() * np.ones(6), 100.0, 0.0, 0.0, "multisine")
    store = SurveyStore(d / "ema.h5", CFG, BRIDGE, default_structure_path().read_text(),
                        f_range=(1.0, 10.0))
    store.write_frf(s, BRIDGE.sensor_names)
    store.close()
    return d


def test_a_past_run_is_identified_again_with_other_settings(tmp_path):
    _run_file(tmp_path / "runs")
    desk = EmaDesk(CFG, tmp_path / "runs")
    assert [r["name"] for r in desk.runs()] == ["ema-past"]
    v = desk.open_run("ema-past")
    np.testing.assert_allclose([m["frequency_hz"] for m in v["modes"]],
                               [1.85, 3.40, 6.90, 8.70], rtol=1e-4)
    assert v["geometry"]["has_geometry"] and len(v["geometry"]["lines"]) == 7
    assert np.allclose(np.diag(v["mac"]), 1.0)
    v2 = desk.open_run("ema-past", 1.5, 5.0)
    assert [round(m["frequency_hz"], 2) for m in v2["modes"]] == [1.85, 3.40]
    assert v2["recorded_range_hz"] == [1.0, 10.0]
    with pytest.raises(InputError, match="no run '../x'"):
        desk.open_run("../x")
    with pytest.raises(InputError, match="fewer than 8 survey points"):
        desk.open_run("ema-past", 1.0, 1.1)
    with pytest.raises(InputError, match="has no report.md"):
        desk.file("ema-past", "report")
    assert desk.file("ema-past", "ema.h5").name == "ema.h5"


# ---- the review's fixes (docs/model-notes.md §39.11): each fault injected ------------------
FOOT = {"f_lo_hz": 1.5, "f_hi_hz": 4.0, "budget_s": 200, "line_spacing_hz": 0.1,
        "rest_s": 0.0, "dwell": False, "survey": "auto"}


def _foot():
    from hydromodal.ema.desk import bundled_structures

    p = bundled_structures()["footbridge"]
    return load_structure(p), p.read_text()


def test_the_estop_counts_as_latched_while_the_test_cannot_move(tmp_path, monkeypatch):
    """Between multisine periods (the test's thread identifies) and once run_ema has
    returned (the files are written) no tick runs: the E-stop word pressed then is
    latched as far as the rig is concerned, and the job is no longer 'moving'."""
    import hydromodal.ema.run as run_mod
    import hydromodal.ema.uff as uff_mod

    desk = EmaDesk(CFG, tmp_path / "runs")
    st, text = _foot()
    seen = {}
    write_uff = uff_mod.write_uff

    def writing(*a, **k):  # the files are written: the controller is shut down
        job = desk.job
        seen["writing"] = (job.state, job.moving, job.estop_latched(), job.ctl.tripped)
        return write_uff(*a, **k)

    monkeypatch.setattr(uff_mod, "write_uff", writing)
    job = desk.start(st, text, FOOT, "op")
    job.thread.join(120)
    assert job.state == "finished", job.message
    # moving no more; nothing latched, yet nothing can move: the E-stop answers at once
    assert seen["writing"] == ("writing", False, True, None)
    # the E-stop pressed while the test's thread identifies between two periods
    identify = run_mod.identify

    def between(*a, **k):
        if "latched" not in seen and desk.job.stage == "multisine":
            desk.press_estop()
            seen["latched"] = (desk.job.moving, desk.estop_latched(), desk.job.ctl.tripped)
        return identify(*a, **k)

    monkeypatch.setattr(run_mod, "identify", between)
    job = desk.start(st, text, FOOT, "op")
    job.thread.join(120)
    assert seen["latched"] == (True, True, None)  # moving, latched, no tick yet
    assert job.state == "tripped" and job.ctl.tripped == "estop"  # its next tick latched it


def test_a_trip_in_the_dwells_keeps_the_identification(tmp_path, monkeypatch):
    """An E-stop during the tuned dwells ends them; the test keeps and reports what `ema
    run` would: the modes identified, the report, state 'tripped'."""
    desk = EmaDesk(CFG, tmp_path / "runs")
    st, text = _foot()
    progress = EmaJob._progress

    def tripping(self, stage, i, n, f):
        progress(self, stage, i, n, f)
        # once a dwell's signal runs (a trip latches in its next tick)
        if stage.startswith("dwell") and stage not in ("dwell fade-in", "dwell done") \
                and not self._estop:
            self.press_estop()

    monkeypatch.setattr(EmaJob, "_progress", tripping)
    job = desk.start(st, text, {**FOOT, "dwell": True, "budget_s": 600}, "op")
    job.thread.join(300)
    assert job._estop, "no dwell was reached"
    assert job.state == "tripped" and "during the dwells" in job.message, job.message
    v = job.result_view
    assert v is not None and len(v["modes"]) >= 1
    assert sorted(job.files) == ["ema.h5", "report", "uff"]
    assert (job.out / "report.md").is_file()
    assert [r["openable"] for r in desk.runs()] == [True]

    # the E-stop pressed as a dwell's signal is about to start: the start is refused by
    # the word before a tick latched it; the test was E-stopped, it did not fail

    def at_fade_in(self, stage, i, n, f):
        progress(self, stage, i, n, f)
        if stage == "dwell fade-in" and not self._estop:
            self.press_estop()

    monkeypatch.setattr(EmaJob, "_progress", at_fade_in)
    job = desk.start(st, text, {**FOOT, "dwell": True, "budget_s": 600}, "op")
    job.thread.join(300)
    assert job.state == "tripped" and job.message == "the E-stop was pressed", job.message
    assert job.files == {"ema.h5": job.out / "ema.h5"}


def test_a_run_without_frfs_is_listed_but_not_openable(tmp_path):
    d = tmp_path / "runs" / "ema-stopped"
    d.mkdir(parents=True)
    SurveyStore(d / "ema.h5", CFG, BRIDGE, default_structure_path().read_text(),
                f_range=(1.0, 10.0)).close()  # stopped before the survey was done
    _run_file(tmp_path / "runs")
    desk = EmaDesk(CFG, tmp_path / "runs")
    assert {r["name"]: r["openable"] for r in desk.runs()} == {"ema-stopped": False,
                                                                "ema-past": True}
    with pytest.raises(InputError, match="^run ema-stopped: its ema.h5 holds no FRFs"):
        desk.open_run("ema-stopped")


def test_an_upload_with_a_lone_surrogate_is_refused_in_one_line():
    text = default_structure_path().read_text().replace("footbridge", "foot\ud800bridge", 1)
    with pytest.raises(InputError, match=r"^up.toml: not UTF-8 text \(character \d+ is a "
                                         "lone surrogate\\)$"):
        parse_structure("up.toml", text)


def test_start_checks_again_under_the_lock_and_a_late_estop_refuses(tmp_path):
    """The panel's check runs once the job is the desk's: a refusal, or an E-stop pressed
    meanwhile, leaves nothing started; the panel's configuration is the test's."""
    import dataclasses

    desk = EmaDesk(CFG, tmp_path / "runs")
    st, text = _foot()

    def refuse():
        raise InputError("take control first")

    with pytest.raises(InputError, match="take control first"):
        desk.start(st, text, FOOT, "op", check=refuse)
    assert desk.job is None and not list((tmp_path / "runs").glob("ema-*"))
    with pytest.raises(InputError, match="E-stop was pressed"):
        desk.start(st, text, FOOT, "op", check=desk.press_estop)
    assert desk.job is None
    # the Configure tab's configuration, not the desk's startup one
    lim = dataclasses.replace(CFG.limits, max_acceleration_m_s2=3.0)
    cfg2 = dataclasses.replace(CFG, limits=lim)
    _, plan = desk.preflight(st, FOOT, cfg2)
    assert plan["peaks"]["max_acceleration_m_s2"] == 3.0
    assert plan["peaks"]["acceleration_m_s2"] <= 0.7 * 3.0 + 1e-9
