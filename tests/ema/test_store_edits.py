"""Issue 24 (Low): ``ema identify`` on a hand-edited ``ema.h5``.  Arrays with inf/NaN,
trimmed (mismatched) arrays, a reversed or reordered frequency axis and a zeroed FRF were a
traceback, "0 modes" or numpy warnings; now each is one line naming the file, the dataset
and the problem, exit 2 (docs/model-notes.md §35)."""

from __future__ import annotations

import shutil

import h5py
import numpy as np
import pytest

from hydromodal.cli import main
from hydromodal.config import load_config
from hydromodal.ema.store import SurveyStore
from hydromodal.ema.survey import Survey
from hydromodal.plant.structure import default_structure_path, load_structure, read_text_file


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    """An ema.h5 as ``ema run`` writes it: the footbridge's accelerance on 1-10 Hz (451
    points, the last one a rounding above 10 Hz), 0.1 % noise."""
    st = load_structure()
    rng = np.random.default_rng(24)
    f = np.arange(1.0, 10.0001, 0.02)
    h = st.accelerance(f)
    s = Survey()
    for j, fj in enumerate(f):
        n = np.full(h.shape[0], 1e-3 * np.abs(h[:, j]).max())
        e = rng.standard_normal(h.shape[0]) + 1j * rng.standard_normal(h.shape[0])
        s.add(fj, h[:, j] + n * e / np.sqrt(2), n, 100.0, 1.0, 0.0, "multisine")
    path = tmp_path_factory.mktemp("ema") / "ema.h5"
    store = SurveyStore(path, load_config("450kg"), st,
                        read_text_file(default_structure_path(), "structure"),
                        f_range=(1.0, 10.0))
    store.write_frf(s, st.sensor_names)
    store.close()
    return path


def _replace(g, key, value):
    del g[key]
    g[key] = value


def _set(key, index, value):
    def edit(g):
        g[key][index] = value
    return edit


EDITS = {
    "inf in h_re": (_set("h_re", (0, 10), np.inf),
                    "/frf/h_re holds 1 non-finite value(s) (inf or NaN; the first at sensor "
                    "'A1', point 10)"),
    "NaN in noise": (_set("noise", (1, 3), np.nan), "/frf/noise holds 1 non-finite"),
    "NaN frequency": (_set("frequency_hz", 5, np.nan),
                      "/frf/frequency_hz holds 1 non-finite value(s) (inf or NaN; the first "
                      "at point 5)"),
    "h_im trimmed": (lambda g: _replace(g, "h_im", g["h_im"][:, :-7]),
                     "/frf/h_im has shape (6, 444), but /frf/frequency_hz has 451 points"),
    "axis trimmed": (lambda g: _replace(g, "frequency_hz", g["frequency_hz"][:-7]),
                     "/frf/h_re has shape (6, 451), but /frf/frequency_hz has 444 points"),
    "a noise row cut": (lambda g: _replace(g, "noise", g["noise"][:-1]),
                        "/frf/noise has shape (5, 451)"),
    "axis reversed": (lambda g: _replace(g, "frequency_hz", g["frequency_hz"][()][::-1]),
                      "/frf/frequency_hz runs downwards (10 Hz at point 0"),
    "all reversed": (lambda g: [_replace(g, k, g[k][()][..., ::-1])
                                for k in ("frequency_hz", "h_re", "h_im", "noise", "source")],
                     "/frf/frequency_hz runs downwards"),
    "two swapped": (_set("frequency_hz", slice(3, 5), [1.08, 1.06]),
                    "/frf/frequency_hz is not in increasing order (1.08 Hz at point 3"),
    "repeated": (_set("frequency_hz", 6, 1.1), "/frf/frequency_hz repeats 1.1 Hz (points 5 "
                                               "and 6)"),
    "FRF zeroed": (lambda g: [_replace(g, k, np.zeros(g[k].shape)) for k in ("h_re", "h_im")],
                   "/frf/h_re and /frf/h_im are zero for every sensor at every point"),
    "negative noise": (lambda g: _replace(g, "noise", -g["noise"][()]),
                       "/frf/noise holds negative values"),
    "text in h_re": (lambda g: _replace(g, "h_re", np.array([b"abc"] * 3)),
                     "/frf/h_re is not an array of numbers"),
    "names cut": (lambda g: g.attrs.__setitem__("sensor_names", '["A1", "A2"]'),
                  "and sensor_names 2 sensors: (2, 451) expected"),
    "names not JSON": (lambda g: g.attrs.__setitem__("sensor_names", "[A1"),
                       "/frf attribute sensor_names is not JSON"),
    "zero frequency": (_set("frequency_hz", 0, 0.0), "starts at 0 Hz"),
    "range text": (lambda g: g.file.attrs.__setitem__("range_hz", "abc"),
                   "attribute range_hz must be two frequencies"),
}


@pytest.mark.filterwarnings("error")  # a numpy warning fails the test
@pytest.mark.parametrize("case", list(EDITS))
def test_an_edited_file_is_one_line_naming_the_dataset(case, good, tmp_path, capsys):
    edit, needle = EDITS[case]
    path = tmp_path / "ema.h5"
    shutil.copy(good, path)
    with h5py.File(path, "a") as f:
        edit(f["frf"])
    assert main(["ema", "identify", str(path)]) == 2
    out, err = capsys.readouterr()
    assert err.count("\n") == 1 and "Traceback" not in err and not out, err
    assert err.startswith(f"hydromodal: error: {path}: ") and needle in err, err


@pytest.mark.filterwarnings("error")
def test_the_unedited_file_and_a_zero_sensor_row(good, tmp_path, capsys):
    """The file as written: the four modes (its last point is past the range's 10 Hz: the
    noise was not cut with the band before, a traceback); one sensor's FRF zeroed (a dead
    channel recorded flat) still identifies and says so."""
    assert main(["ema", "identify", str(good)]) == 0
    out = capsys.readouterr().out
    assert "4 modes in 1-10 Hz from 450 recorded FRF points" in out
    path = tmp_path / "ema.h5"
    shutil.copy(good, path)
    with h5py.File(path, "a") as f:
        for k in ("h_re", "h_im"):
            f["frf"][k][2] = 0.0
    assert main(["ema", "identify", str(path)]) == 0
    out = capsys.readouterr().out
    assert "4 modes" in out and "note: sensor 'A3': FRF zero at every point" in out


def test_zero_inside_the_range_only(good, tmp_path, capsys):
    path = tmp_path / "ema.h5"
    shutil.copy(good, path)
    with h5py.File(path, "a") as f:
        fr = f["frf"]["frequency_hz"][()]
        sel = (fr >= 2.0) & (fr <= 3.0)
        for k in ("h_re", "h_im"):
            a = f["frf"][k][()]
            a[:, sel] = 0.0
            f["frf"][k][...] = a
    assert main(["ema", "identify", str(path), "--range", "2:3"]) == 2
    assert "the FRFs are zero at every point in 2-3 Hz" in capsys.readouterr().err


def test_load_frf_gives_a_typed_record_that_still_answers_to_its_keys(good):
    """FrfData: attributes in SI, and the old dict keys for callers not yet moved."""
    from hydromodal.ema.frf_data import FrfData
    from hydromodal.ema.store import load_frf

    d = load_frf(good)
    assert isinstance(d, FrfData)
    assert d.h.shape == (len(d.sensor_names), d.frequency_hz.size) and d.noise is not None
    assert d["sensor_names"] is d.sensor_names and "noise" in d and "nope" not in d
    assert d.range_hz == (1.0, 10.0) and d.get("kinds") == [] and d.get("nope", 3) == 3
    assert d.structure_name == "footbridge" and "[[mode]]" in d.structure
    with pytest.raises(KeyError):
        d["nope"]
