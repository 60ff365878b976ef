"""Building a rig by name: the one place above which nobody names the twin's class.

Everything above ``rig/`` (runtime, tuning, the EMA, the panel, the command line) asks for
a rig here and then talks to it through :class:`~hydromodal.rig.base.Rig` alone:
:func:`make_rig` for the rig of ``--rig`` (``sim``: the digital twin; ``daqmx``: an
NI-DAQmx rig on the real driver; ``daqmx-twin``: the same backend on the fake driver with
the twin behind its terminals), :func:`make_twin` for a simulated rig wherever the
application simulates on purpose (tuning, calibration, the EMA's default);
:func:`make_rig_group` / :func:`make_twin_group` for several exciters on one structure.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from hydromodal.errors import InputError
from hydromodal.faults import HW_FAULTS

if TYPE_CHECKING:
    from hydromodal.config import RigConfig
    from hydromodal.plant.structure import Structure
    from hydromodal.rig.base import Rig, RigGroup


def make_twin(cfg: RigConfig, model: str = "nonlinear", faults=(),
              structure: Structure | None = None, manifold_open: bool = False,
              start_m: float = 0.0) -> Rig:
    """The digital twin of ``cfg`` (:class:`hydromodal.rig.simulated.SimulatedRig`)."""
    from hydromodal.rig.simulated import SimulatedRig

    return SimulatedRig(cfg, model, list(faults), structure=structure,
                        manifold_open=manifold_open, start_m=start_m)


def make_rig(kind: str, cfg: RigConfig, *, model: str = "nonlinear", faults=(),
             structure: Structure | None = None, config_path=None,
             topology: str | None = None, pace: bool = False) -> Rig:
    """The rig of ``--rig KIND``: the twin (``sim``) or an NI-DAQmx rig on the real
    driver or the fake (``daqmx-twin``, paced to the wall clock with ``pace``).  With
    ``structure`` the exciter stands on it: the twin's plant is coupled to it, and a DAQmx
    map must measure its force and every sensor (``daqmx-twin`` without a map: the example
    map with one accelerometer per sensor).

    Raises
    ------
    InputError
        A fault of the fake hardware asked of the plain twin.
    """
    if kind == "sim":
        if any(f[0] in HW_FAULTS for f in faults):
            raise InputError("--fault host-stall and late act on the fake NI-DAQmx driver "
                             "only (--rig daqmx-twin)")
        return make_twin(cfg, model, faults, structure=structure)
    from hydromodal.rig import daqmx

    chmap = daqmx.channel_map_for(config_path, cfg, kind, topology, structure=structure)
    rig, _ = daqmx.make_rig(kind, cfg, chmap, model=model, faults=faults, pace=pace,
                            structure=structure)
    return rig


def make_twin_group(cfgs, structure: Structure, model: str = "nonlinear",
                    faults: dict | None = None, manifold_open: bool = False,
                    start_m: float = 0.0) -> RigGroup:
    """The digital twin of several exciters on ``structure`` (one per exciter point;
    :class:`hydromodal.rig.simulated_group.SimulatedRigGroup`): ``cfgs`` one
    configuration per exciter or one for all, ``faults`` ``{exciter: [(kind, time_s[,
    value]), ...]}``."""
    from hydromodal.rig.simulated_group import SimulatedRigGroup

    return SimulatedRigGroup(cfgs, structure, model, faults, manifold_open=manifold_open,
                             start_m=start_m)


def make_rig_group(kind: str, cfgs, structure: Structure, *, model: str = "nonlinear",
                   faults: dict | None = None, config_path=None,
                   pace: bool = False) -> RigGroup:
    """The lockstep group of ``--rig KIND`` for the exciters of ``structure``: the twin
    (``sim``), or every exciter on one NI-DAQmx card on the real driver (``daqmx``: the
    configuration file's ``[daqmx]`` map with ``[daqmx.exciters]``) or the fake with the
    twin of the group behind its terminals (``daqmx-twin``, without a map the bundled
    X Series example with further exciters on free channels; paced with ``pace``).

    Raises
    ------
    InputError
        A fault of the fake hardware on the twin.
    ConfigError
        A bad group map (file, exciter, table, key and limit named), none for
        ``daqmx``, or one the group rig does not run.
    """
    for fs in (faults or {}).values():
        if kind == "sim" and any(f[0] in HW_FAULTS for f in fs):
            raise InputError("--fault host-stall and late act on the fake NI-DAQmx driver "
                             "only (--rig daqmx-twin)")
    if kind == "sim":
        return make_twin_group(cfgs, structure, model, faults)
    from hydromodal.rig.daqmx.group import group_map_for, make_group

    gmap = group_map_for(config_path, cfgs, kind, structure)
    grp, _ = make_group(kind, cfgs, gmap, structure, model=model, faults=faults, pace=pace)
    return grp
