"""A structure under test given as modes (TOML): frequencies, damping, modal masses and
real mode shapes at the exciter mount and at named accelerometer points.

The default (``data/structure-footbridge.toml``) is a 40 m footbridge with four modes in
1-10 Hz.  Invalid files are refused with the file, mode/sensor and field named.

Optional *field conditions* (issue 19; :mod:`hydromodal.plant.field`, docs/model-notes.md
§34), all off by default: unmeasured points (``unmeasured_points``) that mode shapes may
name, unmeasured random forces (``[[ambient]]``), amplitude-dependent modes
(``cubic_stiffness_per_m2``, ``damping_per_m_s`` of a mode), non-proportional damping
(``[[damping_coupling]]``), slow drift (``[drift]``), the exciter's fixture mass
(``fixture_mass_kg``) and sensor faults (keys of a ``[[sensor]]``, see
:class:`~hydromodal.plant.field.SensorFault`).

Optional *geometry* (issue 23, docs/model-notes.md §39): ``coordinates = [x, y, z]`` [m]
of every sensor and ``exciter_coordinates`` of the mount (all or none), the measurement
direction (``direction`` / ``exciter_direction``, UFF codes), points that do not move
(``fixed_points = { name = [x, y, z] }``: supports, drawn and exported, never measured)
and ``lines`` between named points (``[["A1", "A2", "A3"], ...]``, each a polyline).  The
UFF export writes them as records 15 and 82; the panel's EMA page draws the wireframe.

Optional *further exciter points* (issue 22, docs/model-notes.md §41): ``[[exciter]]``
tables (``name``, and optionally ``coordinates``, ``node``, ``direction``) instead of or
besides ``exciter_point``.  The first exciter point is ``exciter_point`` (given at the
top, or the first ``[[exciter]]`` when the top names none); every mode's shape must name
every exciter point and be non-zero at one of them at least.
:attr:`Structure.exciter_points` lists them, :meth:`Structure.accelerance` gives one
column of the FRF matrix and :meth:`Structure.accelerance_matrix` all of them.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hydromodal.errors import ConfigError
from hydromodal.plant.field import (
    FAULT_KEYS,
    FieldConditions,
    SensorFault,
    parse_ambient,
    parse_coupling,
    parse_drift,
    parse_sensor_fault,
)


@dataclass(frozen=True)
class StructureMode:
    name: str
    frequency_hz: float
    damping_ratio: float
    modal_mass_kg: float
    shape: dict[str, float]
    #: softening (< 0) cubic stiffness ``gamma`` [1/m^2]: restoring force
    #: ``m w^2 q max(1 + gamma q^2, 0.25)`` (q the modal coordinate, see plant.field)
    cubic_stiffness_per_m2: float = 0.0
    #: damping rising with modal velocity ``beta`` [s/m]: ``2 m zeta w q' (1 + beta |q'|)``
    damping_per_m_s: float = 0.0


@dataclass(frozen=True)
class Sensor:
    name: str
    noise_density: float  #: (m/s^2)/sqrt(Hz)
    range_m_s2: float
    node: int | None = None  #: node number in exchange files (UFF); default its index + 1
    direction: int = 3  #: UFF direction code (1..3 = +X, +Y, +Z; negative for -)
    fault: SensorFault | None = None  #: what is wrong with the channel (field condition)
    coordinates: tuple[float, float, float] | None = None  #: position [m] (geometry)


@dataclass(frozen=True)
class ExciterPoint:
    """A point an exciter drives (issue 22): the mount's name, node, direction and
    position."""

    name: str
    node: int | None = None  #: node in exchange files; default :func:`point_nodes`'
    direction: int = 3  #: UFF direction code of the force
    coordinates: tuple[float, float, float] | None = None  #: position [m] (geometry)


@dataclass(frozen=True)
class Structure:
    name: str
    exciter_point: str
    modes: tuple[StructureMode, ...]
    sensors: tuple[Sensor, ...]
    #: the sensor at the exciter mount (same point and direction), if any: it makes the
    #: driving-point FRF, so modal masses and mass-normalised shapes can be identified
    driving_point_sensor: str | None = None
    exciter_node: int | None = None  #: node of the exciter point in exchange files
    exciter_direction: int = 3
    #: points a mode shape may name besides the mount and the sensors (ambient forces)
    unmeasured_points: tuple[str, ...] = ()
    #: structure-level field conditions (ambient, coupling, drift, fixture); None: none
    field: FieldConditions | None = None
    #: position of the exciter mount [m] (None: no geometry given)
    exciter_coordinates: tuple[float, float, float] | None = None
    #: points drawn and exported that never move (supports): name -> (x, y, z) [m]
    fixed_points: tuple[tuple[str, tuple[float, float, float]], ...] = ()
    #: polylines between named points (exciter point, sensors, fixed points)
    lines: tuple[tuple[str, ...], ...] = ()
    #: the exciter points after the first (``[[exciter]]`` tables; issue 22): one exciter
    #: each, driven in lockstep with the first (docs/model-notes.md §41)
    extra_exciters: tuple[ExciterPoint, ...] = ()

    @property
    def exciters(self) -> tuple[ExciterPoint, ...]:
        """Every exciter point, the first (``exciter_point``) first."""
        first = ExciterPoint(self.exciter_point, self.exciter_node, self.exciter_direction,
                             self.exciter_coordinates)
        return (first, *self.extra_exciters)

    @property
    def exciter_points(self) -> tuple[str, ...]:
        """The names of the exciter points, ``exciter_point`` first."""
        return (self.exciter_point, *[e.name for e in self.extra_exciters])

    def exciter_index(self, exciter: str | int = 0) -> int:
        """The index of an exciter point given by name or index (0: the first)."""
        names = self.exciter_points
        if isinstance(exciter, str):
            if exciter not in names:
                raise KeyError(f"{exciter!r} is not an exciter point of {self.name!r} "
                               f"({', '.join(names)})")
            return names.index(exciter)
        k = int(exciter)
        if not 0 <= k < len(names):
            raise IndexError(f"exciter {k} of {self.name!r}: it has {len(names)}")
        return k

    def mount_shapes(self) -> np.ndarray:
        """``(R, N)`` mode shapes at the exciter points (column ``k``: exciter ``k``)."""
        return np.array([[m.shape[e] for e in self.exciter_points] for m in self.modes],
                        float).reshape(len(self.modes), len(self.exciter_points))

    @property
    def has_geometry(self) -> bool:
        """True when the file gives the points' coordinates."""
        return self.exciter_coordinates is not None

    def geometry_json(self) -> dict:
        """The wireframe as the panel draws it (SI, coordinates in m; ``None`` without
        geometry): points with their kind, UFF node and direction, and the lines."""

        nodes = point_nodes(self)
        pts = [{"name": e.name, "kind": "exciter", "node": nodes[e.name],
                "direction": e.direction, "xyz": e.coordinates} for e in self.exciters]
        pts += [{"name": s.name, "kind": "sensor", "node": nodes[s.name],
                 "direction": s.direction, "xyz": s.coordinates} for s in self.sensors]
        pts += [{"name": n, "kind": "fixed", "node": nodes[n], "direction": 0, "xyz": xyz}
                for n, xyz in self.fixed_points]
        return {"name": self.name, "has_geometry": self.has_geometry,
                "driving_point_sensor": self.driving_point_sensor,
                "exciter_points": list(self.exciter_points),
                "points": [{**q, "xyz": list(q["xyz"]) if q["xyz"] else None} for q in pts],
                "lines": [list(ln) for ln in self.lines]}

    @property
    def has_field(self) -> bool:
        """True when any field condition is on (the twin then takes its field path)."""
        return (self.field is not None or any(s.fault is not None for s in self.sensors)
                or any(m.cubic_stiffness_per_m2 or m.damping_per_m_s for m in self.modes))

    @property
    def sensor_names(self) -> list[str]:
        return [s.name for s in self.sensors]

    def modal_array(self, exciter: str | int = 0) -> np.ndarray:
        """The modes as the compiled plant reads them: ``(R,)`` rows of
        :data:`hydromodal.plant.compiled.MODE` (frequency, damping, modal mass, shape at
        the mount of ``exciter`` — the first by default — and the field terms)."""
        from hydromodal.plant.compiled import MODE

        point = self.exciter_points[self.exciter_index(exciter)]
        return np.array([(2 * math.pi * m.frequency_hz, m.damping_ratio, m.modal_mass_kg,
                          m.shape[point], m.cubic_stiffness_per_m2,
                          m.damping_per_m_s) for m in self.modes], MODE)

    def shape_matrix(self) -> np.ndarray:
        """``(S, R)`` mode shapes at the sensors."""
        return np.array([[m.shape[s.name] for m in self.modes] for s in self.sensors])

    def accelerance(self, f_hz: np.ndarray, exciter: str | int = 0) -> np.ndarray:
        """True FRF sensor acceleration / force at the mount of ``exciter`` (name or
        index; the first by default), ``(S, F)`` complex: one column of
        :meth:`accelerance_matrix`."""
        point = self.exciter_points[self.exciter_index(exciter)]
        w = 2 * math.pi * np.asarray(f_hz)
        h = np.zeros((len(self.sensors), w.size), complex)
        for m in self.modes:
            wr = 2 * math.pi * m.frequency_hz
            rec = 1.0 / (m.modal_mass_kg * (wr**2 - w**2 + 2j * m.damping_ratio * wr * w))
            for k, s in enumerate(self.sensors):
                h[k] += -(w**2) * m.shape[s.name] * m.shape[point] * rec
        return h

    def accelerance_matrix(self, f_hz: np.ndarray) -> np.ndarray:
        """The true FRF matrix, ``(S, N, F)`` complex: ``[s, k, i]`` is sensor ``s``'s
        acceleration per newton at exciter point ``k`` (:attr:`exciter_points` order) at
        ``f_hz[i]``, ``sum_r -w^2 phi_s,r phi_k,r / (m_r (w_r^2 - w^2 + 2j zeta_r w_r w))``
        — symmetric in the points (reciprocity) by construction."""
        w = 2 * math.pi * np.atleast_1d(np.asarray(f_hz, float))
        phs = self.shape_matrix()  # (S, R)
        phx = self.mount_shapes()  # (R, N)
        wr = np.array([2 * math.pi * m.frequency_hz for m in self.modes])
        zr = np.array([m.damping_ratio for m in self.modes])
        mr = np.array([m.modal_mass_kg for m in self.modes])
        rec = -(w**2)[None, :] / (mr[:, None] * (wr[:, None]**2 - w[None, :]**2
                                                 + 2j * (zr * wr)[:, None] * w[None, :]))
        return np.einsum("sr,rk,rf->skf", phs, phx, rec)


EXCITER_NODE = 1000  #: the exciter point's node in exchange files unless ``exciter_node``
FIXED_NODE0 = 2000  #: fixed points are nodes 2001, 2002, ... in the file's order


def point_nodes(structure: Structure) -> dict[str, int]:
    """Node number of every named point in exchange files (UFF): sensors their ``node``
    or index + 1, the exciter ``exciter_node`` or :data:`EXCITER_NODE` (a further exciter
    point ``k`` its ``node`` or :data:`EXCITER_NODE` + ``k``), fixed points
    :data:`FIXED_NODE0` + their index + 1."""
    out = {structure.exciter_point: structure.exciter_node or EXCITER_NODE}
    for k, e in enumerate(structure.extra_exciters, 1):
        out[e.name] = e.node or EXCITER_NODE + k
    for k, s in enumerate(structure.sensors):
        out[s.name] = s.node if s.node is not None else k + 1
    for i, (n, _) in enumerate(structure.fixed_points):
        out[n] = FIXED_NODE0 + i + 1
    return out


def default_structure_path() -> Path:
    from importlib.resources import files

    return Path(str(files("hydromodal") / "data" / "structure-footbridge.toml"))


TOP_KEYS = {"name", "exciter_point", "driving_point_sensor", "exciter_node",
            "exciter_direction", "mode", "sensor", "unmeasured_points", "ambient",
            "damping_coupling", "drift", "fixture_mass_kg", "exciter_coordinates",
            "fixed_points", "lines", "exciter"}
EXCITER_KEYS = {"name", "coordinates", "node", "direction"}
MODE_KEYS = {"name", "frequency_hz", "damping_ratio", "modal_mass_kg", "shape",
             "cubic_stiffness_per_m2", "damping_per_m_s"}
SENSOR_KEYS = {"name", "noise_density_m_s2_rthz", "range_m_s2", "node", "direction",
               "coordinates", *FAULT_KEYS}
#: coordinates beyond this [m] are refused (a typo in mm, or a unit mix-up)
MAX_COORDINATE_M = 1.0e5


def read_text_file(p: Path, what: str) -> str:
    """Text of a UTF-8 file (a byte-order mark, as Excel and Notepad write, is accepted)."""
    from hydromodal.config import decode_text

    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read {what} ({exc.strerror})") from None
    return decode_text(raw, p, what)


def _tables(p: Path, data: dict, key: str):
    """``(index, table)`` of the ``[[key]]`` array of tables, refused if malformed."""
    raw = data.get(key) or []
    if not isinstance(raw, list):
        raise ConfigError(f"{p}: {key} must be an array of tables ([[{key}]])")
    for i, t in enumerate(raw, 1):
        if not isinstance(t, dict):
            raise ConfigError(f"{p}: {key} {i}: must be a table")
        yield i, t


def _unique(p: Path, what: str, names: list[str]) -> None:
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigError(f"{p}: {what} name {dup[0]!r} is used twice")


def _unknown(where: str, table: dict, allowed: set[str]) -> None:
    extra = sorted(set(table) - allowed)
    if extra:
        raise ConfigError(f"{where}: unknown key {extra[0]!r} (allowed: "
                          f"{', '.join(sorted(allowed))})")


def _number(where: str, table: dict, key: str, default: float | None = None) -> float:
    if key not in table:
        if default is None:
            raise ConfigError(f"{where}: {key} is required")
        return default
    v = table[key]
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise ConfigError(f"{where}: {key} = {v!r} must be a number")
    if not math.isfinite(v):
        raise ConfigError(f"{where}: {key} = {v!r} must be finite")
    return float(v)


def _node(where: str, table: dict, nkey: str, dkey: str) -> tuple[int | None, int]:
    node = table.get(nkey)
    if node is not None and (isinstance(node, bool) or not isinstance(node, int)
                             or not 0 < node < 10**8):
        raise ConfigError(f"{where}: {nkey} = {node!r} must be an integer in [1, 99999999]")
    d = table.get(dkey, 3)
    if isinstance(d, bool) or d not in (1, 2, 3, -1, -2, -3):
        raise ConfigError(f"{where}: {dkey} = {d!r} must be 1, 2, 3 (+X, +Y, +Z) or "
                          "-1, -2, -3")
    return node, d


def load_structure(path: str | Path | None = None) -> Structure:
    """Read and validate a structure file (default: the footbridge).

    Refused, with the file, the mode or sensor and the field named: unknown keys,
    missing or non-finite numbers, frequency outside (0, 100] Hz, damping ratio outside
    (0, 0.5), modal mass not in (0, inf), duplicate mode or sensor names, a shape that
    lacks a point, names an unknown point, is zero at every sensor or at the exciter
    mount (a mode nothing could excite or see), and a ``driving_point_sensor`` that is
    not one of the sensors.
    """
    p = Path(path) if path is not None else default_structure_path()
    text = read_text_file(p, "structure file")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from None
    _unknown(str(p), data, TOP_KEYS)
    exciters = _exciters(p, data)
    point = exciters[0].name
    xpoints = [e.name for e in exciters]
    sensors = [_sensor(f"{p}: sensor {i}", s) for i, s in _tables(p, data, "sensor")]
    if not sensors:
        raise ConfigError(f"{p}: at least one [[sensor]] is required")
    names = [s.name for s in sensors]
    _unique(p, "sensor", names)
    for x in xpoints:
        if x in names:
            raise ConfigError(f"{p}: sensor name {x!r} is the exciter point's name; name "
                              "the sensor at the mount differently and give it as "
                              "driving_point_sensor")
    driving = data.get("driving_point_sensor")
    if driving is not None and driving not in names:
        raise ConfigError(f"{p}: driving_point_sensor {driving!r} is not one of the sensors "
                          f"({', '.join(names)})")
    extra_pts = data.get("unmeasured_points", [])
    if not (isinstance(extra_pts, list) and all(isinstance(x, str) and x and x.isprintable()
                                                for x in extra_pts)):
        raise ConfigError(f"{p}: unmeasured_points must be a list of point names")
    _unique(p, "point", [*xpoints, *names, *extra_pts])
    modes = [_mode(p, i, m, tuple(xpoints), names, extra_pts)
             for i, m in _tables(p, data, "mode")]
    if not modes:
        raise ConfigError(f"{p}: at least one [[mode]] is required")
    mode_names = [m.name for m in modes]
    _unique(p, "mode", mode_names)
    fc = _field(p, data, [*xpoints, *names, *extra_pts], modes)
    xnode, xdir = exciters[0].node, exciters[0].direction
    nodes = [s.node for s in sensors if s.node is not None] + [
        e.node for e in exciters if e.node]
    if len(set(nodes)) != len(nodes):
        raise ConfigError(f"{p}: node numbers must be unique (sensors and exciter_node"
                          f"{'' if len(exciters) == 1 else ', the [[exciter]] nodes'})")
    xyz, fixed, lines = _geometry(p, data, exciters, sensors, extra_pts, nodes)
    st = Structure(str(data.get("name", p.stem)), point, tuple(modes), tuple(sensors),
                   driving, xnode, xdir, tuple(extra_pts), fc, xyz, fixed, lines,
                   tuple(exciters[1:]))
    if len(exciters) > 1:
        by = point_nodes(st)
        used = [by[n] for n in [*xpoints, *names]]
        dup = sorted({n for n in used if used.count(n) > 1})
        if dup:
            who = [n for n in [*xpoints, *names] if by[n] == dup[0]]
            raise ConfigError(f"{p}: node {dup[0]} is both {who[0]!r} and {who[1]!r}: every "
                              "exciter point needs a node of its own (give node = ... in its "
                              "[[exciter]] table or the sensor's)")
    return st


def _exciter_name(where: str, name) -> str:
    if not isinstance(name, str) or not name:
        raise ConfigError(f"{where}: name (the mount point's name) is required")
    if not name.isprintable() or "/" in name:
        raise ConfigError(f"{where}: name = {name!r} must be printable text on one line, "
                          "without '/'")
    return name


def _exciters(p: Path, data: dict) -> list[ExciterPoint]:
    """The exciter points of a file: ``exciter_point`` (with ``exciter_node``,
    ``exciter_direction``, ``exciter_coordinates``) first when given, then every
    ``[[exciter]]`` table (``name``, ``node``, ``direction``, ``coordinates``)."""
    out = []
    point = data.get("exciter_point")
    tables = list(_tables(p, data, "exciter"))
    if point is None and not tables:
        raise ConfigError(f"{p}: exciter_point (the mount point's name) is required (or "
                          "[[exciter]] tables, one per exciter point)")
    if point is not None:
        if not isinstance(point, str) or not point:
            raise ConfigError(f"{p}: exciter_point (the mount point's name) is required")
        xnode, xdir = _node(str(p), data, "exciter_node", "exciter_direction")
        xyz = _xyz(str(p), "exciter_coordinates", data["exciter_coordinates"]) \
            if "exciter_coordinates" in data else None
        out.append(ExciterPoint(point, xnode, xdir, xyz))
    else:
        top = sorted({"exciter_node", "exciter_direction", "exciter_coordinates"} & set(data))
        if top:
            raise ConfigError(f"{p}: {top[0]} without exciter_point: give the first exciter "
                              "point's node, direction and coordinates in its [[exciter]] "
                              "table")
    for i, t in tables:
        name = _exciter_name(f"{p}: exciter {i}", t.get("name"))
        where = f"{p}: exciter {i} ({name})"
        _unknown(where, t, EXCITER_KEYS)
        node, d = _node(where, t, "node", "direction")
        xyz = _xyz(where, "coordinates", t["coordinates"]) if "coordinates" in t else None
        out.append(ExciterPoint(name, node, d, xyz))
    _unique(p, "exciter point", [e.name for e in out])
    return out


def _xyz(where: str, key: str, v) -> tuple[float, float, float]:
    """``[x, y, z]`` in metres, three finite numbers within :data:`MAX_COORDINATE_M`."""
    if not (isinstance(v, list) and len(v) == 3 and all(
            isinstance(c, int | float) and not isinstance(c, bool) for c in v)):
        raise ConfigError(f"{where}: {key} = {v!r} must be three numbers [x, y, z] in m")
    if not all(math.isfinite(c) and abs(c) <= MAX_COORDINATE_M for c in v):
        raise ConfigError(f"{where}: {key} = {v!r}: each coordinate finite and within "
                          f"±{MAX_COORDINATE_M:g} m")
    return (float(v[0]), float(v[1]), float(v[2]))


def _geometry(p: Path, data: dict, exciters: list[ExciterPoint], sensors: list[Sensor],
              extra_pts: list[str], nodes: list[int]):
    """``(first exciter's coordinates, fixed points, lines)`` of a file, validated:
    coordinates for every exciter mount and every sensor or for none, fixed points with
    unique names, lines naming known points of at least two each (and only with
    coordinates)."""
    xyz = exciters[0].coordinates
    first = "exciter_coordinates" if "exciter_point" in data else \
        f"exciter {exciters[0].name!r} coordinates"
    with_c = [s.name for s in sensors if s.coordinates is not None]
    with_x = [e.name for e in exciters if e.coordinates is not None]
    if (with_x or with_c) and (len(with_x) != len(exciters) or len(with_c) != len(sensors)):
        lacking = ([] if xyz is not None else [first]) + [
            f"exciter {e.name!r} coordinates" for e in exciters[1:] if e.coordinates is None
        ] + [f"sensor {s.name!r} coordinates" for s in sensors if s.coordinates is None]
        raise ConfigError(f"{p}: geometry is all or nothing: {lacking[0]} missing (give the "
                          "coordinates of the exciter mount and of every sensor)")
    raw_fixed = data.get("fixed_points", {})
    if not isinstance(raw_fixed, dict):
        raise ConfigError(f"{p}: fixed_points must be a table of name = [x, y, z]")
    fixed = []
    for n, v in raw_fixed.items():
        if not (n and n.isprintable() and "/" not in n):
            raise ConfigError(f"{p}: fixed_points: name {n!r} must be printable, without '/'")
        fixed.append((n, _xyz(f"{p}: fixed_points", n, v)))
    if fixed and xyz is None:
        raise ConfigError(f"{p}: fixed_points need the geometry (exciter_coordinates and "
                          "every sensor's coordinates)")
    known = [*[e.name for e in exciters], *[s.name for s in sensors],
             *[n for n, _ in fixed]]
    _unique(p, "point", [*known, *extra_pts])
    n_fixed = [FIXED_NODE0 + i + 1 for i in range(len(fixed))]
    if set(n_fixed) & set(nodes):
        raise ConfigError(f"{p}: node numbers {FIXED_NODE0 + 1}-{FIXED_NODE0 + len(fixed)} "
                          "are the fixed points': give the sensors other node numbers")
    raw_lines = data.get("lines", [])
    if not isinstance(raw_lines, list):
        raise ConfigError(f"{p}: lines must be a list of point-name lists")
    lines = []
    for i, ln in enumerate(raw_lines, 1):
        if not (isinstance(ln, list) and len(ln) >= 2 and all(isinstance(n, str) for n in ln)):
            raise ConfigError(f"{p}: lines {i}: {ln!r} must be a list of at least two point "
                              "names")
        bad = [n for n in ln if n not in known]
        if bad:
            raise ConfigError(f"{p}: lines {i}: {bad[0]!r} is not a point with coordinates "
                              f"(an exciter point, a sensor or a fixed point)")
        lines.append(tuple(ln))
    if lines and xyz is None:
        raise ConfigError(f"{p}: lines need the geometry (exciter_coordinates and every "
                          "sensor's coordinates)")
    return xyz, tuple(fixed), tuple(lines)


def _field(p: Path, data: dict, points: list[str], modes: list[StructureMode]
           ) -> FieldConditions | None:
    """The structure-level field conditions of a file (None when it has none)."""
    if not {"ambient", "damping_coupling", "drift", "fixture_mass_kg"} & set(data):
        return None
    names = [m.name for m in modes]
    amb = tuple(parse_ambient(f"{p}: ambient {i}", t, points)
                for i, t in _tables(p, data, "ambient"))
    cpl = tuple(parse_coupling(f"{p}: damping_coupling {i}", t, names)
                for i, t in _tables(p, data, "damping_coupling"))
    drift = parse_drift(f"{p}: drift", data["drift"]) if "drift" in data else None
    mf = _number(str(p), data, "fixture_mass_kg", 0.0)
    if mf < 0:
        raise ConfigError(f"{p}: fixture_mass_kg = {mf:g} must be >= 0")
    fc = FieldConditions(amb, cpl, drift, mf)
    if cpl:
        from hydromodal.plant.field import coupling_matrix

        st = Structure("", points[0], tuple(modes), (), field=fc)
        c = np.diag([2 * m.damping_ratio * 2 * math.pi * m.frequency_hz * m.modal_mass_kg
                     for m in modes]) + coupling_matrix(st)
        if np.min(np.linalg.eigvalsh(c)) <= 0:
            raise ConfigError(f"{p}: damping_coupling: the modal damping matrix is not "
                              "positive definite (|damping_ratio| of a pair must stay below "
                              "sqrt(zeta_r zeta_s))")
    return fc


def _sensor(where: str, s: dict) -> Sensor:
    if not isinstance(s.get("name"), str) or not s["name"]:
        raise ConfigError(f"{where}: name is required")
    if not s["name"].isprintable():  # it names channels, datasets and UFF records
        raise ConfigError(f"{where}: name = {s['name']!r} must be printable text on one line")
    if "/" in s["name"]:  # an HDF5 path separator: "a/b" became a group inside "a"
        raise ConfigError(f"{where}: name = {s['name']!r} must not contain '/'")
    where = f"{where} ({s['name']})"
    _unknown(where, s, SENSOR_KEYS)
    nd = _number(where, s, "noise_density_m_s2_rthz", 0.0)
    rng = _number(where, s, "range_m_s2", 100.0)
    if nd < 0:
        raise ConfigError(f"{where}: noise_density_m_s2_rthz = {nd:g} must be >= 0")
    if not rng > 0:
        raise ConfigError(f"{where}: range_m_s2 = {rng:g} must be > 0")
    node, direction = _node(where, s, "node", "direction")
    xyz = _xyz(where, "coordinates", s["coordinates"]) if "coordinates" in s else None
    return Sensor(s["name"], nd, rng, node, direction, parse_sensor_fault(where, s), xyz)


def _mode(p: Path, i: int, m: dict, point: str | tuple[str, ...], names: list[str],
          extra_pts: list[str] = ()) -> StructureMode:
    name = m.get("name", f"mode {i}")
    if not isinstance(name, str) or not name:
        raise ConfigError(f"{p}: mode {i}: name must be a text")
    if not name.isprintable():
        raise ConfigError(f"{p}: mode {i}: name = {name!r} must be printable text on one line")
    where = f"{p}: mode {i} ({name})"
    _unknown(where, m, MODE_KEYS)
    f = _number(where, m, "frequency_hz")
    zeta = _number(where, m, "damping_ratio")
    mass = _number(where, m, "modal_mass_kg")
    if not (0 < f <= 100):
        raise ConfigError(f"{where}: frequency_hz = {f:g} outside (0, 100] Hz")
    if not (0 < zeta < 0.5):
        raise ConfigError(f"{where}: damping_ratio = {zeta:g} outside (0, 0.5)")
    if not mass > 0:
        raise ConfigError(f"{where}: modal_mass_kg = {mass:g} must be > 0")
    raw_shape = m.get("shape")
    if not isinstance(raw_shape, dict):
        raise ConfigError(f"{where}: shape (a table of point = value) is required")
    shape = {str(k): _number(f"{where}: shape", raw_shape, k) for k in raw_shape}
    xs = (point,) if isinstance(point, str) else tuple(point)
    missing = [n for n in [*xs, *names, *extra_pts] if n not in shape]
    if missing:
        raise ConfigError(f"{where}: shape lacks {', '.join(missing)}")
    unknown = [k for k in shape if k not in xs and k not in names and k not in extra_pts]
    if unknown:
        raise ConfigError(f"{where}: shape names {unknown[0]!r}, which is neither "
                          f"{'the exciter point' if len(xs) == 1 else 'an exciter point'}, "
                          "a sensor nor an unmeasured point")
    if len(xs) == 1 and shape[xs[0]] == 0.0:
        raise ConfigError(f"{where}: shape is 0 at the exciter point {xs[0]!r}: the "
                          "exciter cannot excite this mode")
    if all(shape[x] == 0.0 for x in xs):
        raise ConfigError(f"{where}: shape is 0 at every exciter point "
                          f"({', '.join(xs)}): no exciter can excite this mode")
    if all(shape[n] == 0.0 for n in names):
        raise ConfigError(f"{where}: shape is 0 at every sensor: no sensor can see it")
    gamma = _number(where, m, "cubic_stiffness_per_m2", 0.0)
    beta = _number(where, m, "damping_per_m_s", 0.0)
    if beta < 0:
        raise ConfigError(f"{where}: damping_per_m_s = {beta:g} must be >= 0")
    return StructureMode(name, f, zeta, mass, shape, gamma, beta)
