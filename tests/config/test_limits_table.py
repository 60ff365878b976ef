"""The limits table drives the configuration's validation (issue 21, model-notes §38.2).

Every row of :data:`FIELD_LIMITS` is exercised through the command line as the bad-file
corpus does: a configuration file with the field just outside each bound is refused with
exit status 2 and one line that names the file, ``[section] field`` and the limit; the
same field just inside the bound is not refused for that field.
"""

from __future__ import annotations

import math

import pytest
import tomli_w

from hydromodal.cli import main
from hydromodal.config import RigConfig
from hydromodal.config.limits import FIELD_LIMITS, FieldLimit
from hydromodal.errors import ConfigError

CFG = RigConfig()


def _default(row: FieldLimit):
    return getattr(getattr(CFG, row.section), row.name)


def _cases():
    """(row index, side, value just outside, value just inside) for every bound."""
    out = []
    for i, row in enumerate(FIELD_LIMITS):
        v0 = _default(row)
        is_int = isinstance(v0, int) and not isinstance(v0, bool)
        if row.choices:
            bad = "no-such-choice" if isinstance(v0, str) else max(row.choices) + 1
            out.append((i, "choice", bad, row.choices[0]))
            continue
        for side in ("lo", "hi"):
            b = row.bounds(CFG)[0 if side == "lo" else 1]
            if b is None or (side == "hi" and b == math.inf):
                continue
            is_open = row.lo_open if side == "lo" else row.hi_open
            away = -math.inf if side == "lo" else math.inf
            if is_int:
                step = -1 if side == "lo" else 1
                bad, good = (b, b - step) if is_open else (b + step, b)
            else:
                bad, good = (b, math.nextafter(b, -away)) if is_open else \
                    (math.nextafter(b, away), b)
            if row.magnitude and v0 < 0:
                bad, good = -bad, -good
            out.append((i, side, bad, good))
    return out


CASES = _cases()


def _run(tmp_path, capsys, row: FieldLimit, value):
    p = tmp_path / "rig.toml"
    p.write_text(tomli_w.dumps({row.section: {row.name: value}}))
    code = main(["config", "--config", str(p)])
    return code, capsys.readouterr().err.strip(), p


@pytest.mark.parametrize(("i", "side", "bad", "good"), CASES,
                         ids=[f"{FIELD_LIMITS[c[0]].field}-{c[1]}" for c in CASES])
def test_a_value_just_outside_is_refused_naming_field_and_limit(tmp_path, capsys, i, side,
                                                                bad, good):
    row = FIELD_LIMITS[i]
    code, err, p = _run(tmp_path, capsys, row, bad)
    assert code == 2, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert str(p) in err and f"[{row.section}] {row.name} = {bad!r}" in err, err
    assert err.endswith(f"breaks the limit {row.text(CFG)}"), err
    if side != "choice":  # the bound itself is in the message, as this file gives it
        b = row.bounds(CFG)[0 if side == "lo" else 1]
        assert f"{b:g}" in err
    code, err, _ = _run(tmp_path, capsys, row, good)
    assert f"[{row.section}] {row.name} =" not in err, err


def test_every_bound_has_a_case():
    sides = {(FIELD_LIMITS[i].field, s) for i, s, _, _ in CASES}
    assert ("controller.rate_hz", "lo") in sides and ("controller.rate_hz", "hi") in sides
    assert ("controller.ti_s", "hi") not in sides  # +inf: no integral action
    assert len({c[0] for c in CASES}) == len(FIELD_LIMITS)


def test_every_row_names_a_field_of_the_configuration():
    for row in FIELD_LIMITS:
        assert hasattr(getattr(CFG, row.section), row.name), row.field


def test_relative_limits_follow_the_other_field():
    """The Nyquist limit of the LVDT filter moves with the controller's rate."""
    cfg = RigConfig()
    cfg.controller.rate_hz = 1000.0
    cfg.transducer.filter_cutoff_hz = 500.0
    with pytest.raises(ConfigError, match=r"filter_cutoff_hz = 500.0 breaks the limit "
                                          r"\(0, 450\) Hz"):
        cfg.validate("r.toml")
    cfg.transducer.filter_cutoff_hz = 449.0
    cfg.limits.max_frequency_hz = 300.0  # above a quarter of 1 kHz
    with pytest.raises(ConfigError, match=r"max_frequency_hz = 300.0 .* \(0, 250\] Hz"):
        cfg.validate("r.toml")


def test_the_defaults_and_inf_ti_pass():
    RigConfig().validate()
    cfg = RigConfig()
    cfg.controller.ti_s = math.inf
    cfg.validate()
    cfg.controller.ti_s = -math.inf
    with pytest.raises(ConfigError, match=r"\[controller\] ti_s is infinite"):
        cfg.validate()
