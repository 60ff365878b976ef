"""Issue 24, items 9-10 and the plan's Low items: one frequency floor for plans, free sines
and the panel (the line named); numbers as written; gains changed inside a mode void it."""

import pytest

from hydromodal.config import RigConfig
from hydromodal.runtime.controller import Controller
from hydromodal.runtime.plan import PlanError, parse_plan
from hydromodal.runtime.sequencer import Sequencer
from hydromodal.ui.panel import Panel


@pytest.mark.parametrize("row, needle", [
    ("0.001 1", "below the configured minimum 0.1 Hz"),
    ("0.05 1", "below the configured minimum 0.1 Hz"),
    ("1e-300 1", "below the configured minimum 0.1 Hz"),
    ("2 1e-300", "below 0.01 mm"),
    ("2 5e-324", "below 0.01 mm"),
    ("1_0 1", "not two numbers"),
])
def test_plan_rows_below_the_floor_are_refused_by_line(row, needle):
    with pytest.raises(PlanError) as e:
        parse_plan(f"2 10\n{row}\n", RigConfig(), "p.txt")
    (p,) = e.value.problems
    assert p.line == 2 and needle in p.message, p


def test_the_panel_refuses_the_same_frequencies(tmp_path):
    panel = Panel(RigConfig(), runs_dir=tmp_path)  # not started: commands run inline
    panel.take_control("me")
    for f in (1e-300, 0.001, 0.05):
        with pytest.raises(Exception, match="below the configured minimum 0.1 Hz"):
            panel.command("me", {"cmd": "signal", "kind": "sine", "amplitude_mm": 1,
                                 "frequency_hz": f})
    panel.command("me", {"cmd": "signal", "kind": "sine", "amplitude_mm": 1,
                         "frequency_hz": 0.1})  # the floor itself is accepted


def test_gains_changed_during_a_mode_void_it():
    cfg = RigConfig()
    ctl = Controller.on_twin(cfg)
    ctl.advance(0.1)
    ctl.start_motion()
    ctl.advance(0.3)
    kp, ti, td = ctl.gains

    def progress(i, n, phase, info):
        if i == 1 and phase == "dwell":
            ctl.set_gains(2 * kp, ti, td)  # the operator's Kp 2.9 -> 6 of the issue

    res = Sequencer(ctl, progress=progress).run(parse_plan("8 1.5\n8.5 1.5\n", cfg))
    assert res[0].status == "invalid" and "gains changed" in res[0].note
    assert res[1].status == "ok"  # the next mode runs with the new gains throughout
    assert any("mode 1 invalid" in e.message for e in ctl.events)
