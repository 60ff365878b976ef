"""NI-DAQmx backends: the direct loop and the outer loop, on the real driver or the fake.

``make_rig("daqmx", ...)`` drives real hardware through the ``nidaqmx`` package;
``make_rig("daqmx-twin", ...)`` runs the very same backend code against
:mod:`hydromodal.rig.daqmx.fake`, whose terminals are wired to the digital twin.
See docs/hardware.md.
"""

from __future__ import annotations

from pathlib import Path

from hydromodal.errors import ConfigError, RigError
from hydromodal.rig.daqmx.channels import ChannelMap, load_channel_map

RIG_KINDS = ("sim", "daqmx", "daqmx-twin")
HW_FAULTS = ("host-stall", "late")  #: faults of the fake hardware (``--rig daqmx-twin``)
_DATA = Path(__file__).resolve().parents[2] / "data"
EXAMPLE_MAPS = {"direct": _DATA / "rig-daqmx-x-series.toml",
                "outer": _DATA / "rig-daqmx-cdaq-outer.toml"}


def channel_map_for(config_path, cfg, kind: str, topology: str | None = None) -> ChannelMap:
    """The ``[daqmx]`` map of the configuration file; the fake falls back on the bundled
    example of the topology (``topology`` chooses it: ``direct`` or ``outer``).

    Raises
    ------
    ConfigError
        The real driver needs a map and the configuration has none, or the map is bad.
    """
    from hydromodal.config.rig import PRESETS, preset_path

    chmap = None
    if config_path is not None:
        p = preset_path(config_path) if config_path in PRESETS else Path(config_path)
        chmap = None if p is None else load_channel_map(p, cfg)
    if chmap is not None:
        if topology is not None and chmap.topology != topology:
            raise ConfigError(f"{chmap.source}: [daqmx] topology = {chmap.topology!r} but "
                              f"--topology {topology} was asked for")
        return chmap
    if kind == "daqmx":
        raise ConfigError(f"{config_path or 'the default configuration'}: no [daqmx] channel "
                          "map: --rig daqmx needs one (docs/hardware.md; example "
                          f"{EXAMPLE_MAPS['direct'].name})")
    return load_channel_map(EXAMPLE_MAPS[topology or "direct"], cfg)


def make_rig(kind: str, cfg, chmap: ChannelMap, model: str = "nonlinear", faults=(),
             pace: bool = False):
    """A DAQmx rig of ``chmap``'s topology on the real driver (``daqmx``) or the fake
    (``daqmx-twin``, twin behind it; ``faults`` and ``pace`` act there).

    Returns ``(rig, fake_hardware_or_None)``.
    """
    from hydromodal.rig.daqmx.direct import DirectRig
    from hydromodal.rig.daqmx.outer import OuterLoopRig

    cls = DirectRig if chmap.topology == "direct" else OuterLoopRig
    if kind == "daqmx":
        if faults:
            raise RigError("--fault acts on the simulated rigs only (--rig sim or daqmx-twin)")
        from hydromodal.rig.daqmx.driver import real_driver

        return cls(cfg, chmap, real_driver()), None
    if kind != "daqmx-twin":
        raise RigError(f"unknown rig {kind!r} (known: {', '.join(RIG_KINDS)})")
    from hydromodal.rig.daqmx.fake import FakeHardware, fake_driver
    from hydromodal.rig.simulated import RIG_FAULTS

    hw = FakeHardware(cfg, chmap, model=model, faults=faults, pace=pace)
    rig = cls(cfg, chmap, fake_driver(hw), fault_sink=hw,
              fault_kinds=(*RIG_FAULTS, *HW_FAULTS))
    return rig, hw
