"""The exciter on a structure: a reaction-mass (inertial) exciter coupled to a modal model.

The cylinder is fixed to the structure at the mount point; the piston moves the load
mass M (piston + reaction mass).  With x the piston position *relative to the cylinder*
(what the LVDT measures), y_s the mount point's absolute displacement and q_r the modal
coordinates (docs/model-notes.md §18):

    F_a = Pl A_H1 + Ps A_H2 - C_l x' - K_l x        force on the moving mass
    m_r (q_r'' + 2 zeta_r w_r q_r' + w_r^2 q_r) = -phi_r(mount) F_a     reaction on the bridge
    y_s'' = sum_r phi_r(mount) q_r''
    M (x'' + y_s'') = F_a                           the moving mass (absolute acceleration)

and the chamber flow of eq. 1.29/1.54 uses the relative velocity x'.  The load cell
reports -F_a, the force the exciter applies to the structure; the
accelerometers measure sum_r phi_r(k) q_r'' plus white noise of the given density.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from hydromodal.config import RigConfig
from hydromodal.control.tick import tick
from hydromodal.plant.compiled import (
    P_M,
    P_OIL,
    actuator_force,
    chamber_dpl,
    clamp_current,
    saturate,
    valve_dynamics,
)
from hydromodal.plant.structure import Structure
from hydromodal.rig.base import N_RECORD
from hydromodal.rig.simulated import (
    RS_T,
    SimulatedRig,
    apply_outputs,
    record_sample,
    rig_read,
)


@njit(cache=True, error_model="numpy")
def coupled_rhs(z, i, p, modal, dz):
    """Right-hand side of the coupled state ``[v, x, Pl, dQ, Q, q_1, q_1', ...]``."""
    v, x, pl, dq, q = z[0], z[1], z[2], z[3], z[4]
    fa = actuator_force(v, x, pl, p)
    ys_acc = 0.0
    nr = modal.shape[0]
    for r in range(nr):
        w, zeta, m, phi = modal[r, 0], modal[r, 1], modal[r, 2], modal[r, 3]
        qr, qd = z[5 + 2 * r], z[6 + 2 * r]
        qdd = -phi * fa / m - 2.0 * zeta * w * qd - w * w * qr
        dz[5 + 2 * r] = qd
        dz[6 + 2 * r] = qdd
        ys_acc += phi * qdd
    dz[0] = fa / p[P_M] - ys_acc
    dz[1] = v
    dz[2] = chamber_dpl(v, pl, q, p)
    dz[3], dz[4] = valve_dynamics(dq, q, i, p)


@njit(cache=True, error_model="numpy")
def coupled_step(z, p, modal, current, dt, nsub, work):
    """RK4 over one tick (``work``: (6, n) scratch); saturations as in ``plant_step``."""
    i = clamp_current(current, p)
    h = dt / nsub
    n = z.size
    k1, k2, k3, k4, tmp = work[0], work[1], work[2], work[3], work[4]
    for _ in range(nsub):
        coupled_rhs(z, i, p, modal, k1)
        for j in range(n):
            tmp[j] = z[j] + 0.5 * h * k1[j]
        coupled_rhs(tmp, i, p, modal, k2)
        for j in range(n):
            tmp[j] = z[j] + 0.5 * h * k2[j]
        coupled_rhs(tmp, i, p, modal, k3)
        for j in range(n):
            tmp[j] = z[j] + h * k3[j]
        coupled_rhs(tmp, i, p, modal, k4)
        for j in range(n):
            z[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
        z[0], z[1], z[2] = saturate(z[0], z[1], z[2], p)


@njit(cache=True, error_model="numpy")
def run_structure_block(cs, cp, z, pp, rs, rp, modal, shapes, noise, n, nsub, work, out,
                        wave=None):
    """``n`` ticks of read -> tick -> write on the coupled twin.

    ``out`` rows: the ``RECORD_FIELDS`` then the load-cell force [N] and one acceleration
    per sensor [m/s^2] (with white noise of standard deviation ``noise[k]``).
    """
    dt = cp.dt
    nr = modal.shape[0]
    ns = shapes.shape[0]
    dz = work[5]
    for j in range(n):
        t = rs[RS_T]
        x, v, pl = z[1], z[0], z[2]
        fa = actuator_force(v, x, pl, pp)
        lv, ps, cycle, estop = rig_read(z, pp, rs, rp, cp)
        u = tick(cs, cp, lv, ps, cycle, estop, wave)
        i = apply_outputs(pp, rs, rp, cp, u, cs.manifold, dt)
        # accelerations at the tick instant (with this tick's current applied)
        coupled_rhs(z, i, pp, modal, dz)
        record_sample(out, j, t, cs, u, i, ps, pp[P_OIL], x, v, dz[0], pl)
        out[N_RECORD, j] = -fa  # load cell: the force into the structure
        for k in range(ns):
            a = 0.0
            for r in range(nr):
                a += shapes[k, r] * dz[6 + 2 * r]
            if noise[k] > 0.0:
                a += noise[k] * np.random.standard_normal()  # noqa: NPY002
            out[N_RECORD + 1 + k, j] = a
        coupled_step(z, pp, modal, i, dt, nsub, work)
        rs[RS_T] = t + dt


class StructureRig(SimulatedRig):
    """The simulated rig mounted on a structure (reaction-mass exciter)."""

    def __init__(self, cfg: RigConfig, structure: Structure, model: str = "nonlinear",
                 faults: list[tuple] | None = None) -> None:
        super().__init__(cfg, model, faults)
        self.structure = structure
        self.modal = structure.modal_array()
        self.shapes = structure.shape_matrix()
        fs = cfg.controller.rate_hz
        self.noise = np.array([s.noise_density * math.sqrt(fs / 2.0) for s in structure.sensors])
        nr = len(structure.modes)
        z = np.zeros(5 + 2 * nr)
        self.z = z
        self.work = np.zeros((6, z.size))
        # the structure's fastest mode must be resolved by the tick as well
        wmax = float(np.max(self.modal[:, 0]))
        self.nsub = max(self.nsub, math.ceil(wmax / fs / 0.5))
        self.extra_fields = ("force", *[f"acc_{s.name}" for s in structure.sensors])

    def read(self):  # noqa: D102 - per-sample path not offered on the coupled twin
        raise NotImplementedError("StructureRig runs in compiled blocks only")

    def run_block(self, cs: np.ndarray, cp: np.ndarray, n: int,
                  wave: np.ndarray | None = None) -> np.ndarray:
        out = np.empty((N_RECORD + len(self.extra_fields), n))
        run_structure_block(cs, cp, self.z, self.pp, self.rs, self.rp, self.modal, self.shapes,
                            self.noise, n, self.nsub, self.work, out, wave)
        return out
