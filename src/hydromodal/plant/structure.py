"""A structure under test given as modes (TOML): frequencies, damping, modal masses and
real mode shapes at the exciter mount and at named accelerometer points.

The default (``data/structure-footbridge.toml``) is a 40 m footbridge with four modes in
1-10 Hz.  Invalid files are refused with the file, mode/sensor and field named.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hydromodal.errors import ConfigError


@dataclass(frozen=True)
class StructureMode:
    name: str
    frequency_hz: float
    damping_ratio: float
    modal_mass_kg: float
    shape: dict[str, float]


@dataclass(frozen=True)
class Sensor:
    name: str
    noise_density: float  #: (m/s^2)/sqrt(Hz)
    range_m_s2: float


@dataclass(frozen=True)
class Structure:
    name: str
    exciter_point: str
    modes: tuple[StructureMode, ...]
    sensors: tuple[Sensor, ...]

    @property
    def sensor_names(self) -> list[str]:
        return [s.name for s in self.sensors]

    def modal_array(self) -> np.ndarray:
        """``(R, 4)`` rows ``[omega, zeta, modal mass, shape at the mount]`` (compiled)."""
        return np.array([[2 * math.pi * m.frequency_hz, m.damping_ratio, m.modal_mass_kg,
                          m.shape[self.exciter_point]] for m in self.modes])

    def shape_matrix(self) -> np.ndarray:
        """``(S, R)`` mode shapes at the sensors."""
        return np.array([[m.shape[s.name] for m in self.modes] for s in self.sensors])

    def accelerance(self, f_hz: np.ndarray) -> np.ndarray:
        """True FRF sensor acceleration / force at the mount, ``(S, F)`` complex."""
        w = 2 * math.pi * np.asarray(f_hz)
        h = np.zeros((len(self.sensors), w.size), complex)
        for m in self.modes:
            wr = 2 * math.pi * m.frequency_hz
            rec = 1.0 / (m.modal_mass_kg * (wr**2 - w**2 + 2j * m.damping_ratio * wr * w))
            for k, s in enumerate(self.sensors):
                h[k] += -(w**2) * m.shape[s.name] * m.shape[self.exciter_point] * rec
        return h


def default_structure_path() -> Path:
    from importlib.resources import files

    return Path(str(files("hydromodal") / "data" / "structure-footbridge.toml"))


def load_structure(path: str | Path | None = None) -> Structure:
    """Read and validate a structure file (default: the footbridge)."""
    p = Path(path) if path is not None else default_structure_path()
    try:
        data = tomllib.loads(p.read_text())
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read structure ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from None
    point = data.get("exciter_point")
    if not isinstance(point, str):
        raise ConfigError(f"{p}: exciter_point (the mount point's name) is required")
    sensors = []
    for i, s in enumerate(data.get("sensor") or [], 1):
        where = f"{p}: sensor {i}"
        try:
            sensors.append(Sensor(str(s["name"]), float(s.get("noise_density_m_s2_rthz", 0.0)),
                                  float(s.get("range_m_s2", 100.0))))
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(f"{where}: needs name and numeric fields ({exc})") from None
        if sensors[-1].noise_density < 0 or not sensors[-1].range_m_s2 > 0:
            raise ConfigError(f"{where}: noise_density_m_s2_rthz >= 0 and range_m_s2 > 0")
    if not sensors:
        raise ConfigError(f"{p}: at least one [[sensor]] is required")
    names = [s.name for s in sensors]
    if len(set(names)) != len(names) or point in names:
        raise ConfigError(f"{p}: sensor names must be unique and differ from the exciter point")
    modes = []
    for i, m in enumerate(data.get("mode") or [], 1):
        where = f"{p}: mode {i}"
        try:
            shape = {str(k): float(v) for k, v in dict(m["shape"]).items()}
            mode = StructureMode(str(m.get("name", f"mode {i}")), float(m["frequency_hz"]),
                                 float(m["damping_ratio"]), float(m["modal_mass_kg"]), shape)
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(f"{where}: needs frequency_hz, damping_ratio, modal_mass_kg and "
                              f"a shape table ({exc})") from None
        if not (0 < mode.frequency_hz <= 100):
            raise ConfigError(f"{where}: frequency_hz {mode.frequency_hz:g} outside (0, 100]")
        if not (0 < mode.damping_ratio < 0.5):
            raise ConfigError(f"{where}: damping_ratio {mode.damping_ratio:g} outside (0, 0.5)")
        if not mode.modal_mass_kg > 0:
            raise ConfigError(f"{where}: modal_mass_kg must be > 0")
        missing = [n for n in [point, *names] if n not in shape]
        if missing:
            raise ConfigError(f"{where}: shape lacks {', '.join(missing)}")
        if not all(math.isfinite(v) for v in shape.values()):
            raise ConfigError(f"{where}: shape values must be finite")
        modes.append(mode)
    if not modes:
        raise ConfigError(f"{p}: at least one [[mode]] is required")
    return Structure(str(data.get("name", p.stem)), point, tuple(modes), tuple(sensors))
