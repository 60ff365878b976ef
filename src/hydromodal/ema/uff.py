"""Universal File Format exports of an EMA run (pyuff): what modal software reads.

* **UFF 15** — nodes: the exciter point and every sensor, numbered by the structure
  file's ``node`` fields (sensors ``1..S`` and the exciter ``1000`` by default; no
  geometry is known, coordinates are 0);
* **UFF 58** — one FRF record per sensor: accelerance (m/s²)/N against the load-cell
  force at the exciter point, frequency axis in Hz (uneven spacing when the survey
  zoomed), complex double;
* **UFF 55** — the identified modes: natural frequency, viscous damping ratio, real
  shapes at the sensor nodes.  When the structure names a ``driving_point_sensor`` (a
  sensor at the exciter's point and direction), the shapes are mass-normalised and the
  modal mass of each unit-norm shape is given; otherwise the shapes are unit-norm and
  the modal mass is written as 0 (unknown).

Everything stays SI (UFF unit code 1).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from hydromodal.plant.structure import Structure

EXCITER_NODE = 1000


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
              modes, title: str = "hydromodal EMA") -> Path:
    """Write UFF 15, 58 (one per sensor) and 55 (one per mode) into one file."""
    import pyuff

    path = Path(path)
    if path.exists():
        path.unlink()
    uf = pyuff.UFF(str(path))
    sn, sd, xn, xd = nodes(structure)
    all_nodes = [*sn, xn]
    uf.write_sets(pyuff.prepare_15(node_nums=all_nodes, def_cs=[0] * len(all_nodes),
                                   disp_cs=[0] * len(all_nodes), color=[1] * len(all_nodes),
                                   x=[0.0] * len(all_nodes), y=[0.0] * len(all_nodes),
                                   z=[0.0] * len(all_nodes)), mode="add")
    freqs = np.asarray(freqs, float)
    uniform = freqs.size > 2 and np.allclose(np.diff(freqs), freqs[1] - freqs[0],
                                             rtol=1e-6, atol=1e-9)
    for k, name in enumerate(structure.sensor_names):
        uf.write_sets(pyuff.prepare_58(
            id1=f"{title}: {name} / force", id2=structure.name, id3="accelerance",
            id4="hydromodal", id5="NONE", func_type=4, ver_num=0, load_case_id=0,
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
