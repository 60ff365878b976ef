"""Universal File Format exports of an EMA run (pyuff): what modal software reads.

* **UFF 15** — nodes: the exciter point and every sensor, numbered by the structure
  file's ``node`` fields (sensors ``1..S`` and the exciter ``1000`` by default), and the
  structure's fixed points (``2001, 2002, ...``), at their coordinates in m (0 when the
  structure file gives no geometry);
* **UFF 82** — one trace line per polyline of the structure file's ``lines`` (the
  wireframe ME'scope, Simcenter and pyuff draw), by node number;
* **UFF 58** — one FRF record per sensor: accelerance (m/s²)/N against the load-cell
  force at the exciter point, frequency axis in Hz (uneven spacing when the survey
  zoomed), complex double; ``id5`` holds the test's range;
* **UFF 55** — the identified modes: natural frequency, viscous damping ratio, real
  shapes at the sensor nodes.  When the structure names a ``driving_point_sensor`` (a
  sensor at the exciter's point and direction), the shapes are mass-normalised and the
  modal mass of each unit-norm shape is given; otherwise the shapes are unit-norm and
  the modal mass is written as 0 (unknown).

Everything stays SI (UFF unit code 1).

:func:`read_uff_frf` reads the type-58 FRFs of any UFF file back (ours, or another
acquisition system's) for ``ema identify``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from hydromodal.ema.frf_data import FrfData
from hydromodal.plant.structure import EXCITER_NODE, Structure, point_nodes


def nodes(structure: Structure) -> tuple[list[int], list[int], int, int]:
    """Sensor nodes and directions, and the exciter's node and direction."""
    sn = [s.node if s.node is not None else k + 1 for k, s in enumerate(structure.sensors)]
    sd = [s.direction for s in structure.sensors]
    return sn, sd, structure.exciter_node or EXCITER_NODE, structure.exciter_direction


def mass_normalised(modes, structure: Structure) -> tuple[np.ndarray, np.ndarray] | None:
    """``(shapes (R, S), modal masses of the unit-norm shapes (R,))`` from the driving
    point, or ``None`` without one.  A_dd = phi_d^2 / m_r gives phi_d, then
    phi_k = A_kd / phi_d."""
    d = structure.driving_point_sensor
    if d is None:
        return None
    k = structure.sensor_names.index(d)
    shapes, masses = [], []
    for m in modes:
        a = np.asarray(m.modal_constants, float)
        if not a[k] > 0:
            shapes.append(np.full(a.size, math.nan))
            masses.append(math.nan)
            continue
        phi = a / math.sqrt(a[k])
        shapes.append(phi)
        masses.append(float(np.dot(m.shape, m.shape) * (m.shape[k] / phi[k]) ** 2))
    return np.array(shapes), np.array(masses)


def write_uff(path: str | Path, structure: Structure, freqs: np.ndarray, h: np.ndarray,
              modes, title: str = "hydromodal EMA",
              f_range: tuple[float, float] | None = None) -> Path:
    """Write UFF 15, 58 (one per sensor) and 55 (one per mode) into one file.

    ``f_range`` (the test's range) goes into each FRF record's ``id5`` as
    ``"range LO:HI Hz"``, so ``ema identify`` of the file fits the same band."""
    import pyuff

    path = Path(path)
    if path.exists():
        path.unlink()
    uf = pyuff.UFF(str(path))
    sn, sd, xn, xd = nodes(structure)
    all_nodes = [*sn, xn]
    xyz = [(0.0, 0.0, 0.0)] * len(all_nodes)
    if structure.has_geometry:
        xyz = [s.coordinates for s in structure.sensors] + [structure.exciter_coordinates]
        by_name = point_nodes(structure)
        all_nodes += [by_name[n] for n, _ in structure.fixed_points]
        xyz += [c for _, c in structure.fixed_points]
    x, y, z = (list(map(float, v)) for v in zip(*xyz, strict=True))
    uf.write_sets(pyuff.prepare_15(node_nums=all_nodes, def_cs=[0] * len(all_nodes),
                                   disp_cs=[0] * len(all_nodes), color=[1] * len(all_nodes),
                                   x=x, y=y, z=z), mode="add")
    by_name = point_nodes(structure)
    for i, line in enumerate(structure.lines, 1):
        trace = [by_name[n] for n in line]
        uf.write_sets(pyuff.prepare_82(trace_num=i, n_nodes=len(trace), color=1,
                                       id=f"{structure.name} line {i}",
                                       nodes=np.array(trace, int)),
                      mode="add")
    freqs = np.asarray(freqs, float)
    uniform = freqs.size > 2 and np.allclose(np.diff(freqs), freqs[1] - freqs[0],
                                             rtol=1e-6, atol=1e-9)
    for k, name in enumerate(structure.sensor_names):
        uf.write_sets(pyuff.prepare_58(
            id1=f"{title}: {name} / force", id2=structure.name, id3="accelerance",
            id4="hydromodal",
            id5=f"range {f_range[0]:.9g}:{f_range[1]:.9g} Hz" if f_range else "NONE",
            func_type=4, ver_num=0, load_case_id=0,
            rsp_ent_name=name, rsp_node=sn[k], rsp_dir=sd[k], ref_ent_name="exciter",
            ref_node=xn, ref_dir=xd, ord_data_type=6, num_pts=freqs.size,
            abscissa_spacing=1 if uniform else 0, abscissa_min=float(freqs[0]),
            abscissa_inc=float(freqs[1] - freqs[0]) if uniform else 0.0,
            abscissa_spec_data_type=18, abscissa_axis_units_lab="Hz",
            ordinate_spec_data_type=12, ordinate_axis_units_lab="m/s^2",
            orddenom_spec_data_type=13, orddenom_axis_units_lab="N",
            z_axis_spec_data_type=0, data=np.asarray(h[k], complex), x=freqs), mode="add")
    norm = mass_normalised(modes, structure)
    for r, m in enumerate(modes):
        shape = norm[0][r] if norm is not None else np.asarray(m.shape, float)
        mass = norm[1][r] if norm is not None else 0.0
        r_dir = [np.zeros(len(sn)) for _ in range(3)]
        for k in range(len(sn)):
            r_dir[min(max(abs(sd[k]), 1), 3) - 1][k] = shape[k] * (1 if sd[k] >= 0 else -1)
        uf.write_sets(pyuff.prepare_55(
            id1=f"{title}: mode {r + 1}", id2=structure.name, id3="identified",
            id4=f"f {m.frequency_hz:.6f} Hz, zeta {m.damping_ratio:.6f}", id5="hydromodal",
            model_type=1, analysis_type=2, data_ch=2, spec_data_type=12, data_type=2,
            n_data_per_node=3, r1=r_dir[0], r2=r_dir[1], r3=r_dir[2], load_case=1,
            mode_n=r + 1, freq=float(m.frequency_hz),
            modal_m=float(mass) if math.isfinite(mass) else 0.0,
            modal_damp_vis=float(m.damping_ratio), modal_damp_his=0.0,
            node_nums=np.array(sn)), mode="add")
    return path


# ---- reading FRFs measured elsewhere ------------------------------------------------------

#: UFF 58 record 9 "specific data type" of the ordinate numerator: what the FRF's response
#: is, and the factor that turns that FRF into accelerance, as a function of j*omega
RESPONSE_TYPES = {8: ("receptance", lambda jw: jw**2), 11: ("mobility", lambda jw: jw),
                  12: ("accelerance", lambda jw: np.ones_like(jw))}
FRF_FUNCTION = 4  #: UFF 58 record 6 field 1: frequency response function
FREQUENCY_AXIS = 18  #: record 8 field 1: frequency
FORCE = 13  #: record 10 field 1: excitation force


def _dir_name(d: int) -> str:
    return {1: "+X", 2: "+Y", 3: "+Z", -1: "-X", -2: "-Y", -3: "-Z", 0: ""}.get(int(d), f"{d:+d}")


def read_uff_frf(path: str | Path) -> FrfData:
    """The FRFs of a UFF file (type-58 records of function type 4) as accelerance.

    Any sensible set of FRF records is read: accelerance, mobility or receptance
    (record 9's data type 12, 11 or 8 over force, 13; an unspecified numerator or
    denominator, 0, is taken to be acceleration / force, and said so), even or uneven
    abscissa spacing (record 8 type 18, frequency, or 0 unspecified), complex ordinates,
    one reference (SIMO).  A roving-hammer set -- one response, several references --
    is read as its reciprocal (Maxwell-Betti: ``H_ij = H_ji``), the response point then
    being the reference.  Mobility and receptance become accelerance by ``j omega`` and
    ``(j omega)^2``; frequencies and damping do not depend on the FRF's unit scale, so
    the file's units are reported as found, not converted.  Points at 0 Hz and points
    where any channel is not finite are left out.  Records of other dataset types and
    type-58 records of other function types (time histories, spectra) are skipped.

    Returns the :class:`~hydromodal.ema.frf_data.FrfData` that
    :func:`hydromodal.ema.store.load_frf` returns (``noise`` None: the
    identification estimates it), plus ``notes`` and ``reference``.

    Raises
    ------
    InputError
        A file that is not UFF, holds no FRF record, or whose FRF records cannot be read
        or combined: the message names the file and the record (1-based, in file order).
    """
    p = Path(path)
    recs = _frf_records(p)
    notes: list[str] = []
    x0 = None
    channels, kinds, units, rsp, refs = [], [], [], [], []
    for i, d in recs:
        x, y, kind, factor = _frf_record(p, i, d, x0, notes)
        x0 = x if x0 is None else x0
        with np.errstate(all="ignore"):
            channels.append(np.asarray(y, complex) * factor(2j * np.pi * x))
        kinds.append(kind)
        units.append(f"{d.get('ordinate_axis_units_lab', 'NONE').strip()}/"
                     f"{d.get('orddenom_axis_units_lab', 'NONE').strip()}")
        rsp.append((int(d.get("rsp_node", 0)), int(d.get("rsp_dir", 0)),
                    str(d.get("rsp_ent_name", "")).strip()))
        refs.append((int(d.get("ref_node", 0)), int(d.get("ref_dir", 0)),
                     str(d.get("ref_ent_name", "")).strip()))
    points, ref = _one_reference(p, rsp, refs, notes)
    f, h = _usable_points(p, x0, np.array(channels), notes)
    if len(set(kinds)) > 1 or kinds[0] != "accelerance":
        notes.append("converted to accelerance from " + ", ".join(sorted(set(kinds))))
    rng = (float(f[0]), float(f[-1]))
    own = [d for _, d in recs if str(d.get("id4", "")).strip() == "hydromodal"]
    if own:
        r = _range_of(str(own[0].get("id5", "")))
        rng = r or rng
    return FrfData(f, h, None, _channel_names(points), rng, structure="",
                   structure_name=(str(own[0].get("id2", "")).strip() if own else "")
                   or p.stem, stages=[], notes=notes, units=sorted(set(units)),
                   reference=f"{ref[0]}{_dir_name(ref[1])}", kinds=sorted(set(kinds)))


def _frf_records(p: Path) -> list[tuple[int, dict]]:
    """The FRF records (type 58, function type 4) of a UFF file, with their 0-based index."""
    import pyuff

    from hydromodal.errors import InputError

    if not p.is_file():
        raise InputError(f"{p}: no such file")
    try:
        uf = pyuff.UFF(str(p))
        types = np.asarray(uf.get_set_types(), int)
    except Exception as exc:  # noqa: BLE001 - pyuff raises bare Exceptions
        raise InputError(f"{p}: not a readable UFF file ({_one_line(exc)})") from None
    idx = [int(i) for i in np.nonzero(types == 58)[0]]
    if not idx:
        raise InputError(f"{p}: no type-58 record (function data) in {types.size} "
                         "UFF dataset(s)")
    recs = []
    for i in idx:
        try:
            d = uf.read_sets(i)
        except Exception as exc:  # noqa: BLE001
            raise InputError(f"{p}: record {i + 1} (dataset 58): cannot be read "
                             f"({_one_line(exc)})") from None
        if int(d.get("func_type", -1)) != FRF_FUNCTION:
            continue
        recs.append((i, d))
    if not recs:
        raise InputError(f"{p}: none of its {len(idx)} type-58 record(s) is an FRF "
                         f"(function type {FRF_FUNCTION})")
    return recs


def _frf_record(p: Path, i: int, d: dict, x0: np.ndarray | None, notes: list[str]):
    """One FRF record checked: its abscissa, ordinates, response kind and the factor to
    accelerance (a note added when its response type is unspecified)."""
    from hydromodal.errors import InputError

    where = f"{p}: record {i + 1} (dataset 58, {d.get('id1', '').strip() or 'FRF'})"
    x = np.asarray(d.get("x", ()), float)
    y = np.asarray(d.get("data", ()))
    if x.size < 2 or y.size != x.size:
        raise InputError(f"{where}: {y.size} values for {x.size} abscissa points")
    if not np.iscomplexobj(y) or int(d.get("ord_data_type", 6)) not in (5, 6):
        raise InputError(f"{where}: real ordinates (data type "
                         f"{d.get('ord_data_type')}); an FRF needs complex values")
    ax = int(d.get("abscissa_spec_data_type", 0))
    if ax not in (0, FREQUENCY_AXIS):
        raise InputError(f"{where}: abscissa of data type {ax}, not frequency (18)")
    num = int(d.get("ordinate_spec_data_type", 0))
    den = int(d.get("orddenom_spec_data_type", 0))
    if num == 0:
        num = 12
        notes.append(f"record {i + 1}: response type unspecified, read as acceleration")
    if num not in RESPONSE_TYPES:
        raise InputError(f"{where}: response of data type {num}; readable are "
                         "displacement (8), velocity (11) and acceleration (12)")
    if den not in (0, FORCE):
        raise InputError(f"{where}: denominator of data type {den}, not force (13)")
    if x0 is not None and (x.size != x0.size
                           or not np.allclose(x, x0, rtol=1e-9, atol=1e-12)):
        raise InputError(f"{where}: its frequency axis differs from the first FRF's "
                         f"({x.size} points {x[0]:g}-{x[-1]:g} Hz against "
                         f"{x0.size} points {x0[0]:g}-{x0[-1]:g} Hz)")
    kind, factor = RESPONSE_TYPES[num]
    return x, y, kind, factor


def _one_reference(p: Path, rsp: list[tuple], refs: list[tuple], notes: list[str]):
    """The channel points and the one reference of a SIMO set (a roving-hammer set read as
    its reciprocal, and said so)."""
    from hydromodal.errors import InputError

    ref_set = sorted({r[:2] for r in refs})
    rsp_set = sorted({r[:2] for r in rsp})
    if len(ref_set) == 1:
        return rsp, ref_set[0]
    if len(rsp_set) == 1:
        ref = rsp_set[0]
        notes.append(f"one response ({ref[0]}{_dir_name(ref[1])}), {len(ref_set)} "
                     "references: a roving-hammer set, read as its reciprocal (the "
                     "references become the channels)")
        return refs, ref
    listed = ", ".join(f"{n}{_dir_name(dd)}" for n, dd in ref_set[:6])
    raise InputError(f"{p}: FRFs for {len(ref_set)} references ({listed}) and "
                     f"{len(rsp_set)} responses; `ema identify` reads one reference "
                     "(or one response)")


def _channel_names(points: list[tuple]) -> list[str]:
    """A unique name per channel: its entity name when that is unique, else node and
    direction (``12+Z``), repeats numbered ``#2``, ``#3``."""
    names = []
    for n, dd, ent in points:
        base = f"{n}{_dir_name(dd)}"
        names.append(ent if ent and ent.upper() != "NONE" and sum(
            e == ent for *_, e in points) == 1 else base)
    seen: dict[str, int] = {}
    for k, n in enumerate(names):
        seen[n] = seen.get(n, 0) + 1
        if seen[n] > 1:
            names[k] = f"{n}#{seen[n]}"
    return names


def _usable_points(p: Path, x0: np.ndarray, h: np.ndarray, notes: list[str]):
    """The points above 0 Hz where every channel is finite, sorted by frequency (at least
    8 of them)."""
    from hydromodal.errors import InputError

    keep = (x0 > 0) & np.all(np.isfinite(h), axis=0)
    dropped = int(x0.size - keep.sum())
    if dropped:
        notes.append(f"{dropped} point(s) at 0 Hz or not finite left out")
    f, h = x0[keep], h[:, keep]
    if f.size < 8:
        raise InputError(f"{p}: only {f.size} usable FRF points (8 needed)")
    order = np.argsort(f)
    return f[order], h[:, order]


def _range_of(text: str) -> tuple[float, float] | None:
    """``(lo, hi)`` from our own records' ``id5`` ("range 1:10 Hz"), else None."""
    import re

    m = re.search(r"range\s+([0-9.eE+-]+):([0-9.eE+-]+)\s*Hz", text)
    if not m:
        return None
    try:
        lo, hi = float(m.group(1)), float(m.group(2))
    except ValueError:
        return None
    return (lo, hi) if 0 < lo < hi else None


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())[:160] or type(exc).__name__


def is_uff(path: str | Path) -> bool:
    """Whether ``path`` is a file to be read as UFF (by its suffix, or its first line:
    UFF datasets start with a line holding ``-1``)."""
    p = Path(path)
    if not p.is_file():
        return False
    if p.suffix.lower() in (".uff", ".unv", ".uf"):
        return True
    try:
        with open(p, "rb") as fh:
            return fh.readline().strip() == b"-1"
    except OSError:
        return False
