import pytest

from hydromodal.config import RigConfig
from hydromodal.runtime.plan import PlanError, default_plan_path, load_plan, parse_plan
from tests.thesis_data import TABLE_2_3

CFG = RigConfig()


def _problems(text):
    with pytest.raises(PlanError) as exc:
        parse_plan(text, CFG, "p.txt")
    return exc.value.problems


def test_default_plan_is_table_2_3():
    plan = load_plan(default_plan_path(), CFG)
    assert [(m.frequency_hz, round(m.amplitude_m * 1e3, 2)) for m in plan.dwells] == [
        (f, a) for f, a, _ in TABLE_2_3]


def test_comments_blank_lines_and_separators():
    plan = parse_plan("# title\n\n2.0 10  # a comment\n3,5\n4;2\n5\t1\n", CFG)
    assert [m.frequency_hz for m in plan.dwells] == [2.0, 3.0, 4.0, 5.0]
    assert [m.line for m in plan.dwells] == [3, 4, 5, 6]
    assert plan.dwells[0].amplitude_m == pytest.approx(0.010)


@pytest.mark.parametrize(
    ("text", "line", "needle"),
    [
        ("2 10\n3\n", 2, "expected two numbers"),
        ("2 10 5\n", 1, "expected two numbers"),
        ("2 abc\n", 1, "not two numbers"),
        ("nan 10\n", 1, "NaN or infinite"),
        ("2 inf\n", 1, "NaN or infinite"),
        ("0 10\n", 1, "frequency 0 Hz must be > 0"),
        ("-2 10\n", 1, "must be > 0"),
        ("2 0\n", 1, "amplitude 0 mm must be > 0"),
        ("25 0.1\n", 1, "above the configured maximum 20 Hz"),
        ("0.5 100\n", 1, "above the usable half stroke 96 mm"),
        ("2 40\n", 1, "above the maximum 5 m/s^2"),
    ],
)
def test_each_rule_names_line_and_limit(text, line, needle):
    probs = _problems(text)
    assert probs[0].line == line
    assert needle in probs[0].message


def test_critical_speed_rule():
    cfg = RigConfig()
    cfg.limits.max_acceleration_m_s2 = 100.0
    # 2 Hz, 80 mm: Spc = sqrt(3) * 2 pi 2 * 80 mm = 1741 mm/s > Qr / (A sqrt 3) = 880.7 mm/s
    with pytest.raises(PlanError) as exc:
        parse_plan("2 80\n", cfg)
    assert "critical speed" in exc.value.problems[0].message
    assert "880.7 mm/s" in exc.value.problems[0].message


def test_empty_and_comment_only_plans():
    assert "no mode" in _problems("")[0].message
    assert "no mode" in _problems("# nothing\n\n")[0].message


def test_every_problem_is_reported_at_once():
    probs = _problems("2 10\nx y\n0 1\n2 40\n")
    assert [p.line for p in probs] == [2, 3, 4]


def test_oversized_and_binary_files(tmp_path):
    big = tmp_path / "big.txt"
    big.write_text("2 1\n" * 300_000)
    with pytest.raises(PlanError, match="larger than"):
        load_plan(big, CFG)
    binf = tmp_path / "bin.txt"
    binf.write_bytes(b"\xff\xfe\x00\x01")
    with pytest.raises(PlanError, match="UTF-8"):
        load_plan(binf, CFG)
    many = tmp_path / "many.txt"
    many.write_text("2 1\n" * 1001)
    with pytest.raises(PlanError, match="at most 1000"):
        load_plan(many, CFG)


def test_a_plan_row_is_a_dwell_under_its_old_names_too():
    """One name per idea (issue 21): a plan row is a ``Dwell``; ``Mode``, ``ModeResult``
    and ``Plan.modes`` stay for the callers not moved yet, the JSON keeps "mode"."""
    from hydromodal.runtime.plan import Dwell, Mode
    from hydromodal.runtime.sequencer import DwellResult, ModeResult

    plan = parse_plan("3 5\n4 2\n", RigConfig())
    assert Mode is Dwell and ModeResult is DwellResult
    assert plan.modes is plan.dwells and all(isinstance(d, Dwell) for d in plan.dwells)
    assert plan.dwells[1].to_json()["mode"] == 2
