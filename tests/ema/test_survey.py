"""Stepped-sine points, the refinement rules and the ema.h5 store."""

import math

import numpy as np
import pytest

from hydromodal.cli import main
from hydromodal.ema.run import plan_refinement, settle_rule
from hydromodal.ema.survey import Survey, coarse_grid, window_frf
from hydromodal.rig.base import N_RECORD


def test_window_frf_and_its_noise_from_the_residual():
    fs, f, n = 5000.0, 3.0, 5000 * 2
    t = np.arange(n) / fs
    rng = np.random.default_rng(1)
    data = np.zeros((N_RECORD + 3, n))
    data[N_RECORD] = 1000.0 * np.cos(2 * math.pi * f * t)
    h_true = np.array([0.002 * np.exp(-1j * 0.7), 0.001 * np.exp(1j * 2.0)])
    sigma = 1e-3  # per-sample noise of the accelerations [m/s^2]
    hs, zs = [], []
    for _ in range(200):
        for k in range(2):
            data[N_RECORD + 1 + k] = (np.abs(h_true[k]) * 1000.0 * np.cos(
                2 * math.pi * f * t + np.angle(h_true[k])) + sigma * rng.standard_normal(n))
        h, noise, force = window_frf(data, 2, fs, f)
        hs.append(h)
        zs.append(noise)
    hs = np.array(hs)
    assert force == pytest.approx(1000.0, rel=1e-9)
    np.testing.assert_allclose(hs.mean(axis=0), h_true, rtol=2e-3)
    # the predicted complex std of H (E|n|^2) is the observed scatter: 2 sigma/sqrt(N)/|F|
    expected = 2.0 * sigma / math.sqrt(n) / 1000.0
    assert np.mean(zs) == pytest.approx(expected, rel=0.02)
    observed = np.sqrt(np.var(hs.real, axis=0) + np.var(hs.imag, axis=0))
    assert observed.mean() == pytest.approx(expected, rel=0.15)


def test_survey_keeps_the_less_noisy_duplicate():
    s = Survey()
    s.add(2.0, np.array([1.0 + 0j]), np.array([0.1]), 10.0, 0.0, 0.0, "multisine")
    s.add(1.0, np.array([2.0 + 0j]), np.array([0.1]), 10.0, 0.0, 0.0, "multisine")
    s.add(2.0, np.array([3.0 + 0j]), np.array([0.01]), 10.0, 0.0, 0.0, "refine 1")
    f, h, noise = s.arrays()
    assert list(f) == [1.0, 2.0] and h[0, 1] == 3.0 and noise[0, 1] == 0.01
    assert [s.source[j] for j in s.kept()] == ["multisine", "refine 1"]


def test_coarse_grid_constant_relative_step():
    g = coarse_grid(1.0, 10.0, 0.01)
    r = g[1:] / g[:-1] - 1
    assert g[0] == 1.0 and g[-1] == 10.0 and np.all((r > 0.0095) & (r < 0.0105))


class _Mode:
    def __init__(self, f, z, fs=1e-6, zs=1e-6):
        self.frequency_hz, self.damping_ratio = f, z
        self.frequency_std_hz, self.damping_std = fs, zs


class _Fit:
    def __init__(self, modes, unexplained=()):
        self.modes, self.unexplained = modes, list(unexplained)


def test_settle_rule_follows_the_identified_decay():
    settle = settle_rule([_Mode(2.0, 0.005)])
    tau = 1 / (0.005 * 2 * math.pi * 2.0)
    assert settle(2.0) == pytest.approx(8 * tau)
    assert settle(2.0 * (1 + 2 * 0.005)) == pytest.approx(8 * tau / 5)
    assert settle(5.0) == 1.0


def test_refinement_only_where_the_fit_is_loose():
    freqs = np.arange(1.0, 10.0, 0.02)
    freqs = freqs[np.abs(freqs - 3.0) > 0.1]  # nothing measured near the mode yet
    assert plan_refinement(_Fit([_Mode(3.0, 0.01)]), freqs, 1.0, 10.0) == []
    loose = _Mode(3.0, 0.01, zs=0.001)  # 10 % 1-sigma on damping
    pts = plan_refinement(_Fit([loose]), freqs, 1.0, 10.0)
    assert len(pts) == 7 and min(pts) == pytest.approx(2.94) and max(pts) == \
        pytest.approx(3.06)
    # a point already measured is not measured again
    assert 3.0 not in plan_refinement(_Fit([loose]), np.append(freqs, 3.0), 1.0, 10.0)

    class U:
        f_lo_hz, f_hi_hz = 7.0, 7.1

    pts = plan_refinement(_Fit([_Mode(3.0, 0.01)], [U()]), freqs, 1.0, 10.0)
    # the spacing halved in the band and next to it
    assert len(pts) == 6 and all(6.98 < p < 7.12 for p in pts)


@pytest.mark.parametrize(("argv", "needle"), [
    (["ema", "identify", "NOPE"], "no such file"),
    (["ema", "run", "--range", "5:2"], "need 0 < START < STOP"),
    (["ema", "run", "--range", "x"], "use START:STOP"),
    (["ema", "run", "--range", "1.8:1.9"], "holds only 4 survey lines"),
    (["ema", "run", "--range", "2:3", "--survey", "stepped", "--step", "0.05"],
     "holds only 8 survey points"),
])
def test_ema_commands_refuse_bad_input(capsys, argv, needle):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err


def test_ema_identify_refuses_other_hdf5_files(tmp_path, capsys):
    import h5py

    p = tmp_path / "other.h5"
    with h5py.File(p, "w") as f:
        f["x"] = np.arange(3)
    assert main(["ema", "identify", str(p)]) == 2
    assert "not an `ema run` file" in capsys.readouterr().err
    p.write_bytes(b"not hdf5 at all")
    assert main(["ema", "identify", str(p)]) == 2
    assert "not a readable HDF5 file" in capsys.readouterr().err


def test_ema_run_out_must_be_a_writable_folder(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["ema", "run", "--out", str(f), "--quiet"]) == 2
    assert "is not a folder" in capsys.readouterr().err


def test_ema_run_over_a_range_without_modes_says_so(tmp_path, capsys):
    out = tmp_path / "e"
    assert main(["ema", "run", "--range", "1.2:1.6", "--out", str(out), "--quiet"]) == 0
    assert "no mode in 1.2-1.6 Hz" in capsys.readouterr().out
    assert (out / "report.md").exists() and (out / "ema.h5").exists()


def test_low_confidence_poles_are_candidates_not_modes():
    from hydromodal.ema.report import candidates_text
    from hydromodal.ema.run import split_confident

    class M:
        def __init__(self, f, c):
            self.frequency_hz, self.damping_ratio, self.confidence = f, 0.01, c

    modes, cand = split_confident([M(2.0, "high"), M(3.1, "low"), M(4.0, "medium")])
    assert [m.frequency_hz for m in modes] == [2.0, 4.0]
    assert [m.frequency_hz for m in cand] == [3.1]
    text = candidates_text(cand)
    assert len(text) == 1 and "3.100 Hz" in text[0] and "not reported as modes" in text[0]
    assert candidates_text([]) == []
