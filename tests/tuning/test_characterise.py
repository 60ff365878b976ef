import json
import math

import numpy as np
import pytest

from hydromodal.analysis.frf import broadband_frf, fourier_coefficient, sine_frf
from hydromodal.cli import main


def test_fourier_coefficient_and_sine_frf_exact():
    fs, f = 5000.0, 3.5
    t = np.arange(int(fs * 4)) / fs
    x = 2.0 * np.cos(2 * math.pi * f * t + 0.2)
    y = 0.5 * np.cos(2 * math.pi * f * t + 0.2 - 0.7)
    c = fourier_coefficient(x, fs, f)
    assert abs(c) == pytest.approx(2.0, rel=1e-9) and np.angle(c) == pytest.approx(0.2)
    p = sine_frf([(x, y), (x, y)], fs, f)
    assert abs(p.h) == pytest.approx(0.25, rel=1e-9)
    assert p.phase_deg == pytest.approx(math.degrees(-0.7), abs=1e-6)
    assert p.coherence == pytest.approx(1.0)


def test_coherence_drops_with_noise():
    rng = np.random.default_rng(3)
    fs, f = 1000.0, 5.0
    t = np.arange(2000) / fs
    recs = []
    for _ in range(6):
        x = np.sin(2 * math.pi * f * t)
        recs.append((x, 0.01 * x + 0.5 * rng.standard_normal(t.size)))
    assert sine_frf(recs, fs, f).coherence < 0.9


def test_broadband_h1_of_a_known_filter():
    from scipy import signal

    rng = np.random.default_rng(1)
    fs = 1000.0
    x = rng.standard_normal(200_000)
    b, a = signal.butter(2, 50, fs=fs)
    y = signal.lfilter(b, a, x)
    est = broadband_frf(x, y, fs, nperseg=2048)
    _, h = signal.freqz(b, a, worN=est.frequency_hz, fs=fs)
    band = est.frequency_hz < 100
    np.testing.assert_allclose(np.abs(est.h1[band]), np.abs(h[band]), rtol=0.03, atol=0.01)
    assert np.min(est.coherence[band]) > 0.99


def test_frf_cli_controlled_system_matches_linear_model_up_to_15_hz(capsys, tmp_path):
    png = tmp_path / "frf.png"
    code = main(["frf", "--freqs", "1,5,10,15", "--records", "3", "--record-s", "4", "--json",
                 "--plot", str(png)])
    d = json.loads(capsys.readouterr().out)
    assert code == 0 and png.stat().st_size > 10000
    for r in d["controlled"]:
        assert r["coherence"] > 0.99
        assert abs(r["delta_db"]) <= 1.0 and abs(r["delta_deg"]) <= 5.0
    sh = d["servo_hydraulic"]
    # the servo-hydraulic FRF is an integrator at low frequency: -20 dB/decade, ~-90 deg
    assert sh[0]["magnitude_db"] - sh[2]["magnitude_db"] == pytest.approx(20.0, abs=1.0)
    assert sh[0]["phase_deg"] == pytest.approx(-90.0, abs=5.0)


def test_frf_from_recorded_runs(capsys, tmp_path):
    runs = []
    for k in range(3):
        out = tmp_path / f"r{k}.h5"
        code = main(["free", "sine", "--frequency", "5", "--amplitude", "3", "--duration", "3",
                     "--out", str(out), "--json"])
        assert code == 0
        runs.append(str(out))
    capsys.readouterr()
    code = main(["frf", "--from", *runs, "--frequency", "5", "--json"])
    d = json.loads(capsys.readouterr().out)
    assert code == 0 and d["controlled"][0]["records"] == 3
    assert abs(d["controlled"][0]["delta_db"]) < 1.0
    assert d["controlled"][0]["coherence"] > 0.99
