"""Field conditions of the structure twin (issue 19): the TOML keys, each refused with
the file and the field named; the ambient force's spectrum and level; the sensor chain."""

import math

import numpy as np
import pytest

from hydromodal.errors import ConfigError
from hydromodal.plant.field import (
    AmbientSource,
    AmbientStream,
    SensorChain,
    SensorFault,
    ambient_psd,
)
from hydromodal.plant.structure import load_structure

BASE = """name = "t"
exciter_point = "X"
{top}
[[mode]]
name = "m1"
frequency_hz = 2.0
damping_ratio = 0.02
modal_mass_kg = 2e4
shape = {{ X = 1.0, S1 = 1.0, S2 = -0.5{extra} }}
{mode}
[[mode]]
name = "m2"
frequency_hz = 5.0
damping_ratio = 0.03
modal_mass_kg = 3e4
shape = {{ X = 0.5, S1 = 0.3, S2 = 1.0{extra} }}

[[sensor]]
name = "S1"
{sensor}
[[sensor]]
name = "S2"
{tail}
"""


def _load(tmp_path, top="", mode="", sensor="", tail="", extra=""):
    p = tmp_path / "s.toml"
    p.write_text(BASE.format(top=top, mode=mode, sensor=sensor, tail=tail, extra=extra))
    return load_structure(p)


def test_no_field_keys_no_field(tmp_path):
    st = _load(tmp_path)
    assert st.field is None and not st.has_field
    assert all(s.fault is None for s in st.sensors)
    assert load_structure(None).has_field is False  # the default twin stays ideal


def test_every_field_key_reads(tmp_path):
    st = _load(tmp_path, extra=", W = 0.4",
               top='unmeasured_points = ["W"]\nfixture_mass_kg = 150.0',
               mode="cubic_stiffness_per_m2 = -2e4\ndamping_per_m_s = 30.0",
               sensor='flipped = true\ngain_factor = 1.2\ndead = "noise"\nclip_m_s2 = 0.5\n'
                      'hum_m_s2 = 0.01\nhum_hz = 60\nhum_harmonics = [1.0, 0.0, 0.3]\n'
                      'rattle_threshold_m_s2 = 0.2\nrattle_spike_m_s2 = 1.0',
               tail='[[ambient]]\npoint = "W"\nspectrum = "crowd"\nrms_n = 40.0\n'
                    'pacing_hz = 2.1\n[[ambient]]\npoint = "S2"\nspectrum = "traffic"\n'
                    'rms_n = 10\nband_hz = [2, 15]\n'
                    '[[damping_coupling]]\nmodes = ["m1", "m2"]\ndamping_ratio = 0.01\n'
                    '[drift]\nfrequency_percent_per_hour = -0.5\n'
                    'damping_walk_percent_rthour = 3.0\n')
    assert st.has_field and st.unmeasured_points == ("W",)
    assert st.modes[0].cubic_stiffness_per_m2 == -2e4 and st.modes[0].damping_per_m_s == 30
    f = st.sensors[0].fault
    assert f.kinds == ["gain", "flipped", "dead", "clipped", "hum", "rattle"]
    assert f.hum_hz == 60 and f.hum_harmonics == (1.0, 0.0, 0.3)
    fc = st.field
    assert fc.fixture_mass_kg == 150 and fc.ambient[0].pacing_hz == 2.1
    assert fc.ambient[1].band_hz == (2.0, 15.0) and fc.coupling[0].modes == ("m1", "m2")
    assert fc.drift.frequency_percent_per_hour == -0.5
    assert st.sensors[1].fault is None


@pytest.mark.parametrize(("kw", "needle"), [
    ({"sensor": "gain_factor = 0"}, r"sensor 1 \(S1\): gain_factor = 0 outside \(0, 1000\]"),
    ({"sensor": "flipped = 1"}, r"sensor 1 \(S1\): flipped = 1 must be true or false"),
    ({"sensor": 'dead = "yes"'}, r"sensor 1 \(S1\): dead = 'yes' must be \"noise\""),
    ({"sensor": "clip_m_s2 = -1"}, r"sensor 1 \(S1\): clip_m_s2 = -1 outside"),
    ({"sensor": "hum_m_s2 = 0.1\nhum_hz = 55"}, r"hum_hz = 55 must be 50 or 60"),
    ({"sensor": "hum_harmonics = []"}, r"hum_harmonics = \[\] must be a list"),
    ({"sensor": "rattle_threshold_m_s2 = 0"}, r"rattle_threshold_m_s2 = 0 outside"),
    ({"mode": "damping_per_m_s = -1"}, r"mode 1 \(m1\): damping_per_m_s = -1 must be >= 0"),
    ({"mode": "cubic_stiffness_per_m2 = 'soft'"}, r"mode 1 \(m1\): cubic_stiffness_per_m2"),
    ({"top": "fixture_mass_kg = -2"}, r"s.toml: fixture_mass_kg = -2 must be >= 0"),
    ({"top": "unmeasured_points = [1]"}, r"unmeasured_points must be a list of point names"),
    ({"top": 'unmeasured_points = ["S1"]'}, r"point name 'S1' is used twice"),
    ({"top": 'unmeasured_points = ["W"]'}, r"mode 1 \(m1\): shape lacks W"),
    ({"tail": '[[ambient]]\npoint = "Q"\nspectrum = "pink"\nrms_n = 1'},
     r"ambient 1: point = 'Q' must be the exciter point, a sensor or an unmeasured point"),
    ({"tail": '[[ambient]]\npoint = "X"\nspectrum = "wind"\nrms_n = 1'},
     r"ambient 1: spectrum = 'wind' must be one of white, pink, traffic, crowd"),
    ({"tail": '[[ambient]]\npoint = "X"\nspectrum = "pink"'}, r"ambient 1: rms_n .* required"),
    ({"tail": '[[ambient]]\npoint = "X"\nspectrum = "pink"\nrms_n = 1\nband_hz = [5, 2]'},
     r"ambient 1: band_hz = \[5.0, 2.0\] must be 0 < low < high"),
    ({"tail": '[[ambient]]\npoint = "X"\nspectrum = "crowd"\nrms_n = 1\npacing_hz = 4'},
     r"ambient 1: pacing_hz = 4 outside \[1, 3\]"),
    ({"tail": '[[ambient]]\npoint = "X"\nspectrum = "pink"\nrms_n = 1\ncolour = 2'},
     r"ambient 1: unknown key 'colour'"),
    ({"tail": '[[damping_coupling]]\nmodes = ["m1", "m1"]\ndamping_ratio = 0.01'},
     r"damping_coupling 1: modes = \['m1', 'm1'\] must name two different modes"),
    ({"tail": '[[damping_coupling]]\nmodes = ["m1", "m2"]\ndamping_ratio = 0.04'},
     r"damping_coupling: the modal damping matrix is not positive definite"),
    ({"tail": "[drift]\nfrequency_percent_per_hour = 80"},
     r"drift: frequency_percent_per_hour = 80 outside \[-50, 50\]"),
    ({"tail": "[drift]\nspeed = 1"}, r"drift: unknown key 'speed'"),
])
def test_bad_field_keys_are_refused_with_the_field_named(tmp_path, kw, needle):
    with pytest.raises(ConfigError, match=needle):
        _load(tmp_path, **kw)


def test_the_command_line_refuses_a_bad_field_key_with_status_2(tmp_path):
    import subprocess
    import sys

    p = tmp_path / "bad.toml"
    p.write_text(BASE.format(top="", mode="", sensor="hum_m_s2 = 0.1\nhum_hz = 55", tail="",
                             extra=""))
    r = subprocess.run([sys.executable, "-m", "hydromodal.cli", "ema", "run", "--structure",
                        str(p), "--out", str(tmp_path / "run")], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 2 and "hum_hz = 55 must be 50 or 60" in r.stderr
    assert "Traceback" not in r.stderr


@pytest.mark.parametrize("spectrum", ["white", "pink", "traffic", "crowd"])
def test_ambient_psd_integrates_to_the_stated_rms(spectrum):
    """The rms_n of the TOML is the force's rms: the PSD integrates to rms_n^2 (1 %)."""
    src = AmbientSource("X", spectrum, 30.0)
    fs = 1000.0
    f = np.concatenate([np.geomspace(1e-3, 0.5 * fs, 400_000)])
    var = np.trapezoid(ambient_psd(src, f, fs), f)
    assert math.sqrt(var) == pytest.approx(30.0, rel=0.01)


def test_ambient_spectral_shapes():
    fs = 1000.0
    pink = AmbientSource("X", "pink", 1.0, band_hz=(0.5, 50.0))
    s = ambient_psd(pink, np.array([2.0, 20.0]), fs)
    assert 10 * math.log10(s[0] / s[1]) == pytest.approx(10.0, abs=1.0)  # 1/f: 10 dB/decade
    crowd = AmbientSource("X", "crowd", 1.0, pacing_hz=1.8, spread_hz=0.15,
                          harmonics=(1.0, 0.25, 0.1))
    f = np.array([1.8, 3.6, 5.4, 2.7])
    s = ambient_psd(crowd, f, fs)
    # lines k f_p of weight w_k^2 and -3 dB width k * spread: sum of resonances
    # w_k^2 / (pi B_k / 2) / (1 + Q^2 (f / f_k - f_k / f)^2), Q = f_p / spread
    q = 1.8 / 0.15
    want = sum(w**2 / (math.pi * k * 0.15 / 2) / (1 + q**2 * (f / (k * 1.8) - k * 1.8 / f) ** 2)
               for k, w in enumerate(np.array([1.0, 0.25, 0.1]) / math.sqrt(1.0725), 1))
    # (digital resonators at the generation rate, >= 10x the top line: within 2 %)
    assert s == pytest.approx(want, rel=0.02)
    assert s[3] < 0.02 * s[0]  # little between the lines
    traffic = AmbientSource("X", "traffic", 1.0, band_hz=(1.0, 20.0))
    s = ambient_psd(traffic, np.array([0.2, 5.0, 80.0]), fs)
    assert s[0] < 1e-3 * s[1] and s[2] < 1e-3 * s[1]


def test_ambient_stream_level_and_chunking():
    """The generated force has the PSD's rms (3 %) and does not depend on how it is
    taken (block vs one sample at a time)."""
    fs = 500.0
    src = (AmbientSource("X", "traffic", 25.0), AmbientSource("X", "crowd", 10.0))
    phi = np.array([[1.0, 0.5]])
    a = AmbientStream(src, phi, fs, seed=3)
    x = a.take(200_000)[0]
    assert np.std(x) == pytest.approx(math.hypot(25.0, 5.0), rel=0.03)
    b = AmbientStream(src, phi, fs, seed=3)
    y = np.concatenate([b.take(1)[0], b.take(7)[0], b.take(9000)[0], b.take(1000)[0]])
    assert np.array_equal(x[:y.size], y)
    assert b.peek()[0] == x[y.size]
    c = AmbientStream(src, phi, fs, seed=4)
    assert not np.allclose(c.take(100)[0], x[:100])


def test_hum_after_the_anti_alias_filter():
    """60 Hz hum with harmonics at a 500 Hz rate: 60, 180 Hz recorded; 300 Hz lies above
    0.45 fs = 225 Hz and is removed by the DAQ's filter (not aliased to 200 Hz)."""
    fs = 500.0
    f = SensorFault(hum_m_s2=0.02, hum_hz=60.0, hum_harmonics=(1.0, 0.0, 0.5, 0.0, 0.3))
    ch = SensorChain([f], fs, seed=1)
    n = 5000
    x = ch.apply(np.zeros((1, n)), 0.0, None)[0]
    spec = np.abs(np.fft.rfft(x)) * 2 / n
    freq = np.fft.rfftfreq(n, 1 / fs)
    amp = {h: spec[np.argmin(np.abs(freq - h))] for h in (60, 180, 200, 300)}
    assert amp[60] == pytest.approx(0.02, rel=1e-6)
    assert amp[180] == pytest.approx(0.01, rel=1e-6)
    assert amp[200] < 1e-12  # no alias of 300 Hz
    assert np.sqrt(np.mean(x**2)) == pytest.approx(math.sqrt(0.02**2 + 0.01**2) / math.sqrt(2),
                                                   rel=1e-6)


def test_gain_flip_clip_dead_on_the_chain():
    fs = 1000.0
    t = np.arange(2000) / fs
    a = 0.3 * np.sin(2 * math.pi * 3.0 * t)
    noise = 0.001 * np.random.default_rng(0).standard_normal((5, t.size))
    faults = [None, SensorFault(gain_factor=2.0, flipped=True),
              SensorFault(clip_m_s2=0.2), SensorFault(dead="noise"), SensorFault(dead="zero")]
    out = SensorChain(faults, fs, 1).apply(np.tile(a, (5, 1)), 0.0, noise)
    assert np.allclose(out[0], a + noise[0], rtol=0, atol=1e-15)
    assert np.allclose(out[1], -2.0 * (a + noise[1]), rtol=0, atol=1e-15)
    assert np.max(np.abs(out[2])) == 0.2
    assert np.allclose(out[3], noise[3], rtol=0, atol=0)
    assert not np.any(out[4])


def test_loose_mount_rattles_only_above_its_threshold():
    """Below the threshold the loose sensor reads the structure; above it, it reads
    +-threshold while lifted and rings (peak = rattle_spike) at each landing."""
    fs = 5000.0
    t = np.arange(int(2 * fs)) / fs
    f = SensorFault(rattle_threshold_m_s2=0.5, rattle_spike_m_s2=3.0, rattle_hz=600.0)
    quiet = SensorChain([f], fs, 1).apply((0.4 * np.sin(2 * math.pi * 4 * t))[None], 0.0,
                                          None)[0]
    assert np.allclose(quiet, 0.4 * np.sin(2 * math.pi * 4 * t), rtol=0, atol=1e-15)
    a = 0.8 * np.sin(2 * math.pi * 4 * t)
    loud = SensorChain([f], fs, 1).apply(a[None].copy(), 0.0, None)[0]
    ring = loud - np.clip(a, -0.5, 0.5)
    assert np.max(np.abs(ring)) == pytest.approx(3.0, rel=0.05)
    landings = np.flatnonzero((np.abs(a[:-1]) > 0.5) & (np.abs(a[1:]) <= 0.5)) + 1
    assert landings.size == 16  # two per cycle, 8 cycles
    assert np.all(np.abs(ring[landings]) > 1.0)
    # chunk invariance: the ringing carries over block boundaries
    ch = SensorChain([f], fs, 1)
    parts = [ch.apply(a[None, i:i + 777].copy(), i / fs, None)[0] for i in range(0, a.size, 777)]
    assert np.allclose(np.concatenate(parts), loud, rtol=0, atol=1e-12)
