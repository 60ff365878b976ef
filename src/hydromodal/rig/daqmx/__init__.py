"""NI-DAQmx backends: the direct loop and the outer loop, on the real driver or the fake.

``make_rig("daqmx", ...)`` drives real hardware through the ``nidaqmx`` package;
``make_rig("daqmx-twin", ...)`` runs the very same backend code against
:mod:`hydromodal.rig.daqmx.fake`, whose terminals are wired to the digital twin.
See docs/hardware.md.
"""

from __future__ import annotations

from pathlib import Path

from hydromodal.errors import ConfigError, RigError
from hydromodal.faults import HW_FAULTS, RIG_FAULTS
from hydromodal.rig.daqmx.channels import ChannelMap, load_channel_map

RIG_KINDS = ("sim", "daqmx", "daqmx-twin")
_DATA = Path(__file__).resolve().parents[2] / "data"
EXAMPLE_MAPS = {"direct": _DATA / "rig-daqmx-x-series.toml",
                "outer": _DATA / "rig-daqmx-cdaq-outer.toml"}


#: free AI channels of the example maps' devices for accelerometers (``--rig daqmx-twin``
#: on a structure without a map): X Series differential pairs behind an external
#: conditioner; the cDAQ's four NI 9234 modules, IEPE
_TWIN_ACCEL_CHANNELS = {
    "direct": [f"Dev1/ai{i}" for i in (4, 5, 6, 7, 16, 17, 18, 19, 20, 21, 22, 23)],
    "outer": [f"cDAQ1Mod{m}/ai{i}" for m in (4, 6, 7, 8) for i in range(4)],
}


def twin_accelerometers(chmap: ChannelMap, structure) -> ChannelMap:
    """The bundled example map with one 100 mV/g accelerometer per sensor of
    ``structure`` (IEPE on the NI 9234s of the outer loop; behind an external conditioner
    on the X Series), for ``--rig daqmx-twin`` when the configuration has no map.

    Raises
    ------
    ConfigError
        The structure has more sensors than the example's devices have channels.
    """
    import dataclasses

    from hydromodal.rig.daqmx.channels import Accelerometer

    free = _TWIN_ACCEL_CHANNELS[chmap.topology]
    names = structure.sensor_names
    if len(names) > len(free):
        raise ConfigError(f"structure {structure.name!r}: {len(names)} sensors, but the "
                          f"example map {Path(chmap.source).name} has room for {len(free)} "
                          "accelerometers: write a [daqmx] map (docs/hardware.md)")
    outer = chmap.topology == "outer"
    acc = tuple(Accelerometer(i + 1, n, free[i], 100.0, 2.0 if outer else 0.0, 50.0,
                              "pseudo_diff" if outer else "diff", 1.0,
                              f"{chmap.source} (accelerometers for {structure.name})")
                for i, n in enumerate(names))
    return dataclasses.replace(chmap, accelerometers=acc)


def channel_map_for(config_path, cfg, kind: str, topology: str | None = None,
                    structure=None) -> ChannelMap:
    """The ``[daqmx]`` map of the configuration file; the fake falls back on the bundled
    example of the topology (``topology`` chooses it: ``direct`` or ``outer``), with one
    accelerometer per sensor of ``structure`` when one is given
    (:func:`twin_accelerometers`).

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
    chmap = load_channel_map(EXAMPLE_MAPS[topology or "direct"], cfg)
    return chmap if structure is None else twin_accelerometers(chmap, structure)


def make_rig(kind: str, cfg, chmap: ChannelMap, model: str = "nonlinear", faults=(),
             pace: bool = False, structure=None):
    """A DAQmx rig of ``chmap``'s topology on the real driver (``daqmx``) or the fake
    (``daqmx-twin``, twin behind it; ``faults`` and ``pace`` act there).

    ``structure``: the structure under test (``ema run``): the map must measure its force
    and sensors, and the fake's twin is the exciter standing on it.

    Returns ``(rig, fake_hardware_or_None)``.

    Raises
    ------
    ConfigError
        The map does not measure what the structure needs (entry named).
    """
    from hydromodal.rig.daqmx.direct import DirectRig
    from hydromodal.rig.daqmx.outer import OuterLoopRig

    cls = DirectRig if chmap.topology == "direct" else OuterLoopRig
    if kind == "daqmx":
        if faults:
            raise RigError("--fault acts on the simulated rigs only (--rig sim or daqmx-twin)")
        from hydromodal.rig.daqmx.driver import real_driver

        return cls(cfg, chmap, real_driver(), structure=structure), None
    if kind != "daqmx-twin":
        raise RigError(f"unknown rig {kind!r} (known: {', '.join(RIG_KINDS)})")
    from hydromodal.rig.daqmx.fake import FakeHardware, fake_driver

    if structure is not None:
        chmap.check_structure(structure)  # before the twin is built
    hw = FakeHardware(cfg, chmap, model=model, faults=faults, pace=pace, structure=structure)
    rig = cls(cfg, chmap, fake_driver(hw), fault_sink=hw,
              fault_kinds=(*RIG_FAULTS, *HW_FAULTS), structure=structure)
    return rig, hw
