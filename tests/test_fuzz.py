"""Property-based tests (issue 11): the plan and configuration parsers and the panel's
command API answer bad input with one-line errors — never a traceback, never motion."""

import math
import string

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hydromodal.config import RigConfig, config_from_dict
from hydromodal.errors import HydromodalError
from hydromodal.runtime.plan import PlanError, parse_plan
from hydromodal.ui.panel import Panel

CFG = RigConfig()
numbers = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**12, 10**12))
tokens = st.one_of(numbers.map(str), st.text(string.printable, max_size=8),
                   st.sampled_from(["nan", "inf", "-inf", "1e999", "0x10", "1,5", "", "#"]))


@settings(max_examples=300, deadline=None)
@given(st.lists(st.lists(tokens, max_size=4).map(lambda t: " ".join(t)), max_size=12),
       st.sampled_from(["\n", "\r\n", "\r"]), st.booleans())
def test_plan_parser_accepts_only_valid_modes_or_names_lines(lines, nl, bom):
    text = ("\ufeff" if bom else "") + nl.join(lines)
    try:
        plan = parse_plan(text, CFG, "fuzz.txt")
    except PlanError as exc:
        assert exc.problems and all(isinstance(p.line, int) for p in exc.problems)
        for p in exc.problems:
            assert "\n" not in p.message
        return
    for m in plan.dwells:  # everything accepted is inside the envelope
        assert 0 < m.frequency_hz <= CFG.limits.max_frequency_hz
        assert 0 < m.amplitude_m <= CFG.usable_half_stroke_m + 1e-12
        assert m.acceleration_m_s2 <= CFG.limits.max_acceleration_m_s2 * (
            1 + CFG.limits.acceleration_tolerance)
        assert m.spc_m_s < CFG.critical_speed_m_s


values = st.one_of(numbers, st.text(max_size=6), st.booleans(), st.none(),
                   st.lists(st.integers(), max_size=2), st.dictionaries(st.text(max_size=3),
                                                                          st.integers(),
                                                                          max_size=2))
sections = {f.name: list(getattr(CFG, f.name).__dataclass_fields__)
            for f in CFG.__dataclass_fields__.values()}
section_names = st.sampled_from([*sections, "bogus"])


@st.composite
def config_dicts(draw):
    out = {}
    for _ in range(draw(st.integers(0, 4))):
        sec = draw(section_names)
        keys = sections.get(sec, ["x"]) + ["unknown_key"]
        out.setdefault(sec, {})[draw(st.sampled_from(keys))] = draw(values)
    return out


@settings(max_examples=400, deadline=None)
@given(config_dicts())
def test_config_parser_one_line_errors_or_a_valid_config(data):
    try:
        cfg = config_from_dict(data, "fuzz.toml")
    except HydromodalError as exc:
        assert "\n" not in str(exc) and str(exc).startswith("fuzz.toml")
        return
    cfg.validate("again")  # what is accepted re-validates
    assert cfg.controller.kp > 0 and cfg.generator.fade_cycles >= 1


commands = st.sampled_from(["mode", "reset", "valve", "manifold", "compensator", "analysis",
                            "signal", "start", "stop", "gains", "stream_rate", "config",
                            "plan", "modal_start", "modal_abort", "record_stop", "nope",
                            None, 3])
fields = st.sampled_from(["value", "on", "kind", "amplitude_mm", "offset_mm",
                          "frequency_hz", "kp", "ti_s", "td_s", "hz", "values", "name",
                          "text", "confirm"])


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.builds(lambda c, kv: {"cmd": c, **kv}, commands,
                          st.dictionaries(fields, values, max_size=4)), min_size=1,
                max_size=6))
def test_panel_command_api_never_a_traceback_never_motion(tmp_path_factory, msgs):
    panel = Panel(CFG, runs_dir=tmp_path_factory.mktemp("runs"), realtime=False)
    panel.command("me", {"cmd": "take_control"})
    for msg in msgs:
        try:
            panel.command("me", msg)
        except HydromodalError as exc:
            assert "\n" not in str(exc) or msg.get("cmd") == "plan"
        panel.ctl.advance(0.02)
    # random input may switch things, but never starts a signal by itself: without an
    # accepted "start" the generator never runs
    started = any(e.message == "signal started" for e in panel.ctl.events)
    if not started:
        assert not panel.ctl.running
        assert np.isfinite(panel.ctl.status()["reference_m"])
        assert math.isclose(panel.ctl.status()["reference_m"],
                            panel.ctl.status()["feedback_m"], abs_tol=1e-3)
