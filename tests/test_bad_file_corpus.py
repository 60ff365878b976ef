"""A corpus of bad files through every command that reads one (issue 11): a one-line
error (a plan: one line per problem, each naming the file and line), exit status 2, no
traceback, and every file in the folder left as it was."""

import hashlib

import h5py
import numpy as np
import pytest

from hydromodal.cli import main

CORPUS = {
    "empty": b"",
    "binary": bytes(range(256)) * 4,
    "utf16": "frequency = 1\n".encode("utf-16"),
    "latin1": "name = \"Br\xfccke\"\n".encode("latin-1"),
    "toml-garbage": b"[[[ this is = not toml\n",
    "plan-like": b"2 10\n3 abc\n",
}


def _corpus(tmp_path):
    files = {}
    for name, data in CORPUS.items():
        for ext in (".txt", ".toml", ".h5"):
            p = tmp_path / f"{name}{ext}"
            p.write_bytes(data)
            files[f"{name}{ext}"] = p
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as f:
        f["x"] = np.arange(10)
    files["foreign.h5"] = foreign
    (tmp_path / "folder.h5").mkdir()
    files["folder.h5"] = tmp_path / "folder.h5"
    return files


COMMANDS = [
    ("plan", "check", "{txt}"),
    ("modal", "run", "{txt}", "--quiet"),
    ("config", "--config", "{toml}"),
    ("model", "--config", "{toml}"),
    ("modal", "run", "--schedule", "{toml}", "--quiet"),
    ("export", "{h5}", "--csv"),
    ("frf", "--from", "{h5}"),
    ("recover", "{h5}"),
    ("ema", "identify", "{h5}"),
    ("ema", "run", "--structure", "{toml}", "--quiet"),
]


def _digest(folder):
    return {p.name: hashlib.sha1(p.read_bytes()).hexdigest()
            for p in sorted(folder.iterdir()) if p.is_file()}


@pytest.mark.parametrize("command", COMMANDS, ids=lambda c: " ".join(c[:2]))
def test_every_command_refuses_every_bad_file(tmp_path, capsys, command, monkeypatch):
    files = _corpus(tmp_path)
    monkeypatch.chdir(tmp_path)
    before = _digest(tmp_path)
    kinds = {"{txt}": ".txt", "{toml}": ".toml", "{h5}": ".h5"}
    slot = next(a for a in command if a in kinds)
    names = [n for n in files if n.endswith(kinds[slot])]
    if "--config" in command:
        names.remove("empty.toml")  # an empty configuration is the defaults: valid
    for name in names:
        argv = [str(files[name]) if a == slot else a for a in command]
        code = main(argv)
        out = capsys.readouterr()
        err = out.err.strip()
        assert code == 2, (argv, code, out.out[-300:], err[-300:])
        # one line, or (plans) one line per problem, each naming the file
        assert "Traceback" not in err and err.startswith("hydromodal: error:"), (argv, err)
        lines = err.splitlines()
        assert len(lines) == 1 or all(name in ln for ln in lines), (argv, err)
    assert _digest(tmp_path) == before  # nothing written over, nothing half-written
    assert not [p for p in tmp_path.iterdir() if p.suffix == ".csv"]
