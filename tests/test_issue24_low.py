"""Issue 24, Low items outside the panel: sensor names that would nest HDF5 groups."""

import re
from importlib.resources import files

import pytest

from hydromodal.errors import HydromodalError
from hydromodal.plant.structure import load_structure


def test_a_sensor_name_with_a_slash_is_refused_by_name(tmp_path):
    text = (files("hydromodal") / "data" / "structure-footbridge.toml").read_text()
    first = re.search(r'\[\[sensor\]\]\s*\nname\s*=\s*"([^"]+)"', text)
    assert first, "the footbridge names its sensors"
    bad = tmp_path / "slash.toml"
    bad.write_text(text.replace(f'name = "{first.group(1)}"', 'name = "a/b"', 1))
    with pytest.raises(HydromodalError, match=r"'a/b' must not contain '/'"):
        load_structure(bad)


def test_out_empty_is_refused(capsys, tmp_path):
    from hydromodal.cli import main

    plan = tmp_path / "p.txt"
    plan.write_text("8 1.5\n")
    assert main(["modal", "run", str(plan), "--out", "", "--quiet"]) == 2
    assert "--out '': give a file name" in capsys.readouterr().err


def test_a_full_disk_on_the_cli_exits_1_with_one_line(capsys, tmp_path, monkeypatch):
    import errno

    from hydromodal.cli import main
    from hydromodal.runtime.recorder import Recorder

    def full(self, block):
        raise OSError(errno.ENOSPC, "No space left on device\nHDF5-DIAG: second line")

    monkeypatch.setattr(Recorder, "append", full)
    plan = tmp_path / "p.txt"
    plan.write_text("8 1.5\n")
    code = main(["modal", "run", str(plan), "--out", str(tmp_path / "r.h5"), "--quiet",
                 "--skip-preflight"])
    err = capsys.readouterr().err
    assert code == 1, err
    assert err.count("\n") == 1 and "No space left on device" in err and "Traceback" not in err


def _small_run(path):
    import numpy as np

    from hydromodal.config import RigConfig
    from hydromodal.rig.base import N_RECORD
    from hydromodal.runtime.recorder import Recorder

    rec = Recorder(path, RigConfig())
    block = np.zeros((N_RECORD, 500))
    block[0] = np.arange(500) / 5000.0
    rec.append(block)
    rec.close()
    return path


def test_export_refuses_unequal_channels_instead_of_cutting_them(tmp_path):
    import h5py

    from hydromodal.runtime.csv_export import export_csv

    p = _small_run(tmp_path / "r.h5")
    with h5py.File(p, "a") as f:
        f["feedback"].resize((300,))
    with pytest.raises(HydromodalError, match=r"unequal length \(.*feedback 300"):
        export_csv(p)


def test_export_out_replaces_an_existing_csv_only_with_overwrite(tmp_path):
    from hydromodal.runtime.csv_export import export_csv

    p = _small_run(tmp_path / "r.h5")
    mine = tmp_path / "mine.csv"
    mine.write_text("my own data\n")
    with pytest.raises(HydromodalError, match="--overwrite"):
        export_csv(p, mine)
    assert mine.read_text() == "my own data\n"
    export_csv(p, mine, overwrite=True)
    assert mine.read_text().startswith("time_s")
    export_csv(p)  # the derived files next to the run are replaced as before
    export_csv(p)
