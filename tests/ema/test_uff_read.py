"""`ema identify` of UFF 58 FRF files: our own export and other systems' (issue 19)."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from hydromodal.cli.main import main
from hydromodal.ema.uff import read_uff_frf
from hydromodal.errors import InputError
from hydromodal.plant.structure import Sensor, Structure, StructureMode

DATA = Path(__file__).resolve().parents[1] / "data" / "uff"
#: free-free Euler-Bernoulli beam: (beta_n L)^2 of the first six bending modes
FREE_FREE = np.array([4.730041, 7.853205, 10.995608, 14.137165, 17.278760, 20.420352]) ** 2


def _structure() -> Structure:
    return Structure("two", "X", (
        StructureMode("m1", 2.0, 0.02, 3.0e4, {"X": 1.0, "A": 0.5, "B": -0.8}),
        StructureMode("m2", 5.0, 0.015, 2.0e4, {"X": 0.6, "A": -1.0, "B": 0.3})),
        (Sensor("A", 0.0, 50.0, 12, 3), Sensor("B", 0.0, 50.0, 13, -3)))


def _write(path: Path, f: np.ndarray, h: np.ndarray, num: int = 12, even: bool = True,
           ref=(10, 3), func_type: int = 4) -> Path:
    import pyuff

    uf = pyuff.UFF(str(path))
    for k in range(h.shape[0]):
        uf.write_sets(pyuff.prepare_58(
            func_type=func_type, rsp_node=k + 1, rsp_dir=3, ref_node=ref[0], ref_dir=ref[1],
            ord_data_type=6, num_pts=f.size, abscissa_spacing=1 if even else 0,
            abscissa_min=float(f[0]), abscissa_inc=float(f[1] - f[0]) if even else 0.0,
            abscissa_spec_data_type=18, ordinate_spec_data_type=num,
            orddenom_spec_data_type=13, data=np.asarray(h[k], complex), x=f, id1=f"ch {k}",
            rsp_ent_name="NONE", ref_ent_name="NONE"), mode="add")
    return path


@pytest.mark.parametrize("kind,num,even", [("accelerance", 12, True),
                                            ("mobility", 11, False),
                                            ("receptance", 8, True)])
def test_uff_58_of_any_response_type_and_spacing_identified(tmp_path, capsys, kind, num,
                                                            even):
    st = _structure()
    f = np.linspace(1.0, 8.0, 351) if even else np.unique(np.concatenate([
        np.geomspace(1.0, 8.0, 300), 2.0 + 0.004 * np.arange(-10, 11)]))
    rng = np.random.default_rng(num)
    h = st.accelerance(f)
    h = h + 1e-4 * np.abs(h).max() * (rng.standard_normal(h.shape)
                                      + 1j * rng.standard_normal(h.shape))
    jw = 2j * np.pi * f
    stored = {12: h, 11: h / jw, 8: h / jw**2}[num]
    p = _write(tmp_path / f"{kind}.uff", f, stored, num, even)
    d = read_uff_frf(p)
    # back to accelerance (an uneven axis is stored with 6 significant digits: the
    # conversion by j omega at the stored frequency then differs by up to 5e-6)
    np.testing.assert_allclose(d["h"], h, rtol=1e-9 if even or num == 12 else 1e-5)
    assert d["sensor_names"] == ["1+Z", "2+Z"] and d["reference"] == "10+Z"
    assert main(["ema", "identify", str(p), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["source"] == "uff"
    got = [(m["frequency_hz"], m["damping_ratio"]) for m in out["modes"]]
    assert len(got) == 2
    for (fg, zg), t in zip(got, st.modes, strict=True):
        assert fg == pytest.approx(t.frequency_hz, rel=1e-4)
        assert zg == pytest.approx(t.damping_ratio, rel=0.01)


def test_published_uff_from_another_system_free_free_beam(capsys):
    """pyuff's measured roving-hammer accelerances (tests/data/uff/README.md): the modes
    sit on the FRF peaks and stand in a free-free beam's frequency ratios."""
    p = DATA / "pyuff-measurement.uff"
    d = read_uff_frf(p)
    assert d["h"].shape == (3, 1000) and any("roving-hammer" in n for n in d["notes"])
    assert main(["ema", "identify", str(p), "--range", "20:1000", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    fm = np.array([m["frequency_hz"] for m in out["modes"]])
    # the peaks of the summed |H|^2, found here from the data alone
    s = np.sum(np.abs(d["h"]) ** 2, axis=0)
    f = d["frequency_hz"]
    peaks = []
    for c in (50, 140, 280, 460, 690, 960):
        sel = (f > 0.8 * c) & (f < 1.2 * c)
        peaks.append(f[sel][np.argmax(s[sel])])
    near = [fm[np.argmin(np.abs(fm - pk))] for pk in peaks]
    assert np.all(np.abs(np.array(near) - peaks) <= 1.0)  # within the 1 Hz grid
    ratios = np.array(near) / near[0]
    np.testing.assert_allclose(ratios, FREE_FREE / FREE_FREE[0], rtol=0.02)
    for m in out["modes"]:
        if min(abs(m["frequency_hz"] - n) for n in near) < 1e-9:
            assert 0 < m["damping_ratio"] < 0.01  # a lightly damped steel beam
            assert 0.0 <= m["mpd_deg"] <= 90.0


def test_malformed_uff_names_the_file_and_the_record(tmp_path, capsys):
    st = _structure()
    f = np.linspace(1.0, 8.0, 50)
    p = _write(tmp_path / "bad.uff", f, st.accelerance(f))
    lines = p.read_text().splitlines()
    starts = [i for i, t in enumerate(lines) if t.strip() == "58"]
    lines[starts[1] + 13] = "  not-a-number  garbage"  # a data line of the 2nd record
    p.write_text("\n".join(lines) + "\n")
    assert main(["ema", "identify", str(p)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(p) in err and "record 2" in err
    assert "Traceback" not in err


@pytest.mark.parametrize("what,needle", [
    ("text", "no type-58 record"),
    ("time", "is an FRF"),
    ("mimo", "references"),
])
def test_uff_that_is_not_one_reference_frfs_refused(tmp_path, capsys, what, needle):
    st = _structure()
    f = np.linspace(1.0, 8.0, 50)
    p = tmp_path / f"{what}.uff"
    if what == "text":
        p.write_text("-1\nhello\n")
    elif what == "time":
        _write(p, f, st.accelerance(f), func_type=1)
    else:
        _write(p, f, st.accelerance(f), ref=(10, 3))
        _write(p, f, st.accelerance(f), ref=(11, 3))
    with pytest.raises(InputError, match=needle):
        read_uff_frf(p)
    assert main(["ema", "identify", str(p)]) == 2
    err = capsys.readouterr().err
    assert str(p) in err and len(err.strip().splitlines()) == 1


def test_own_export_range_round_trip(tmp_path):
    from hydromodal.ema.uff import write_uff

    st = _structure()
    f = np.linspace(1.2, 7.9, 100)
    p = write_uff(tmp_path / "ema.uff", st, f, st.accelerance(f), [], f_range=(1.0, 8.0))
    d = read_uff_frf(p)
    assert d["range_hz"] == (1.0, 8.0) and d["structure_name"] == "two"
    assert d["sensor_names"] == ["A", "B"]
    assert math.isclose(d["frequency_hz"][0], 1.2)
