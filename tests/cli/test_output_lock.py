"""Issue 24 (Low): two concurrent ``--overwrite`` runs writing the same output both said they
recorded (the second truncated the first's file under it).  Now the second is refused with
one line while the first holds the output, in two real processes."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from hydromodal.errors import InputError
from hydromodal.paths import OutputLock, is_hdf5
from hydromodal.runtime.run_reader import read_run
from tests.conftest import default_sigint


def _cli(*argv, **kw):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    return subprocess.Popen([sys.executable, "-m", "hydromodal.cli", *argv], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def _wait_for(path, proc, limit_s=120.0):
    """Until ``path`` is an HDF5 file (the first run has created it, after its lock)."""
    t_end = time.monotonic() + limit_s
    while not is_hdf5(path):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < t_end, "the first run never created its file"
        time.sleep(0.05)


@pytest.mark.slow  # three whole processes, ~30 s
def test_a_second_overwrite_run_into_the_same_file_is_refused(tmp_path):
    out = tmp_path / "run.h5"
    out.write_bytes(b"an earlier run")  # both runs are allowed to replace it
    first = _cli("free", "sine", "--frequency", "2", "--amplitude", "1", "--duration", "120",
                 "--realtime", "--out", str(out), "--overwrite", preexec_fn=default_sigint)
    try:
        _wait_for(out, first)
        second = _cli("free", "sine", "--frequency", "2", "--amplitude", "1", "--duration",
                      "2", "--out", str(out), "--overwrite")
        _, err = second.communicate(timeout=120)
        assert second.returncode == 2, err
        lines = err.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in err, err
        assert f"--out {out}: hydromodal process {first.pid} is writing it now" in lines[0]
        assert first.poll() is None  # the first run goes on, its file untouched
    finally:
        first.send_signal(signal.SIGINT)
        first.communicate(timeout=120)
    run = read_run(out)
    assert run["attrs"]["complete"] == 1 and run["data"]["time"].size > 0
    assert not out.with_name(".run.h5.lock").exists()
    # the lock went with the first run: a third is accepted
    third = _cli("free", "sine", "--frequency", "2", "--amplitude", "1", "--duration", "2",
                 "--out", str(out), "--overwrite")
    _, err = third.communicate(timeout=120)
    assert third.returncode == 0, err


def test_a_killed_holder_leaves_no_lock_behind(tmp_path):
    """SIGKILL: the operating system releases the lock; the stale sidecar is taken over."""
    target = tmp_path / "run.h5"
    code = ("import sys, time; from hydromodal.paths import OutputLock; "
            f"lock = OutputLock({str(target)!r}); print('held', flush=True); time.sleep(600)")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    holder = subprocess.Popen([sys.executable, "-c", code], env=env, stdout=subprocess.PIPE,
                              text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(InputError, match=rf"hydromodal process {holder.pid} is writing"):
            OutputLock(target)
    finally:
        holder.kill()
        holder.wait()
    assert target.with_name(".run.h5.lock").exists()  # left by the kill
    with OutputLock(target) as lock:
        assert lock.path.read_text() == f"hydromodal process {os.getpid()}"
    assert not lock.path.exists()


def test_an_ema_run_folder_is_held_by_one_run(tmp_path):
    from hydromodal.cli.ema import _ema_run

    out = tmp_path / "ema"
    out.mkdir()

    class Args:
        pass

    args = Args()
    args.out, args.overwrite = str(out), True
    with OutputLock(out, lock_name=".ema-run.lock"), \
            pytest.raises(InputError, match=r"--out .*ema: hydromodal process \d+ is writing"):
        _ema_run(args, None, None, None, 1.0, 2.0, None, None)
