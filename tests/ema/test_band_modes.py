"""Issue 24 (Low): "300 modes did not finish in 10 min".  One identification reports at
most MAX_BAND_MODES modes in its range (the highest LSCF order's poles plus the poles
explain adds); ``ema run`` on a structure with more modes in ``--range`` is refused up
front with one line naming the limit and a first sub-range, exit 2, before any rig."""

from __future__ import annotations

import pytest

from hydromodal.analysis.modal.identify import DEFAULT_ORDERS, EXPLAIN_TRIES, MAX_BAND_MODES
from hydromodal.cli import main
from hydromodal.cli.ema import check_band_modes
from hydromodal.errors import InputError
from hydromodal.plant.structure import load_structure


def _deck(tmp_path, n_modes, f_lo=1.0, f_hi=10.0):
    lines = ['name = "deck"', 'exciter_point = "X"']
    for r in range(n_modes):
        f = f_lo + (f_hi - f_lo) * (r + 0.5) / n_modes
        lines += ["[[mode]]", f'name = "m{r + 1}"', f"frequency_hz = {f:.6g}",
                  "damping_ratio = 0.01", "modal_mass_kg = 3e4",
                  f"shape = {{ X = 1.0, A = {0.3 + 0.7 * ((r * 7) % 10) / 10:.2f} }}"]
    lines += ["[[sensor]]", 'name = "A"', "noise_density_m_s2_rthz = 1e-5",
              "range_m_s2 = 50.0"]
    p = tmp_path / f"deck{n_modes}.toml"
    p.write_text("\n".join(lines) + "\n")
    return p


def test_the_limit_is_the_identifications_capacity():
    assert MAX_BAND_MODES == DEFAULT_ORDERS[-1] // 2 + EXPLAIN_TRIES == 36


def test_300_modes_in_the_range_are_refused_up_front(tmp_path, capsys):
    p = _deck(tmp_path, 300)
    out = tmp_path / "out"
    assert main(["ema", "run", "--structure", str(p), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert f"--structure {p}: 300 modes in 1-10 Hz, more than the 36 one identification" \
        in err
    assert "--range 1:2.08 first" in err  # 36 of the 300 modes lie below 2.08 Hz
    assert not out.exists()


def test_the_modes_inside_the_range_count(tmp_path):
    p = _deck(tmp_path, 300, 1.0, 40.0)  # 300 modes over 1-40 Hz, 69 inside 1-10 Hz
    st = load_structure(p)
    with pytest.raises(InputError, match="69 modes in 1-10 Hz"):
        check_band_modes(st, p, 1.0, 10.0)
    check_band_modes(st, p, 1.0, 5.6)  # 35 modes: accepted
    check_band_modes(load_structure(_deck(tmp_path, MAX_BAND_MODES)), p, 1.0, 10.0)
