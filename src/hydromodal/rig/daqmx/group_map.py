"""The channel map of several exciters on one card or chassis (issue 22,
docs/model-notes.md §41, docs/hardware.md *Several exciters*).

The first exciter's roles are the ``[daqmx]`` table as for one exciter; every further
exciter point of the structure has a table ``[daqmx.exciters.<name>]`` with its own role
tables (``lvdt``, ``command``, ``manifold``, ``amp_enable``, ``valve_current``,
``load_cell``, ``supply_pressure``, ``estop``)::

    [daqmx]                        # exciter 1 (the structure's exciter_point), as today
    topology = "direct"
    [daqmx.lvdt]
    channel = "Dev1/ai0"
    ...
    [daqmx.exciters.XB.lvdt]       # the second exciter point, XB
    channel = "Dev1/ai9"
    [daqmx.exciters.XB.command]
    channel = "Dev1/ao1"
    [daqmx.exciters.XB.manifold]
    line = "Dev1/port0/line3"
    [daqmx.exciters.XB.amp_enable]
    line = "Dev1/port0/line4"

``supply_pressure`` and ``estop`` are shared when a further exciter does not give its
own (one hydraulic power unit, one E-stop chain); the accelerometers are the
structure's, listed once at the top.  Each exciter's map is validated by
:func:`~hydromodal.rig.daqmx.channels.parse_channel_map` (every message of the
one-exciter map, the exciter named); then, across exciters: one clock (every analogue
input on the device or chassis of the first exciter's LVDT, every analogue output on
the one of its command), no physical channel or line of two exciters (the shared roles
aside), and the exciters are the structure's exciter points.  This module validates;
:mod:`hydromodal.rig.daqmx.group` runs such a map (docs/model-notes.md §44).
"""

from __future__ import annotations

from dataclasses import dataclass

from hydromodal.errors import ConfigError
from hydromodal.rig.daqmx.channels import ChannelMap, parse_channel_map, read_daqmx_table

#: the roles a further exciter takes from the first when it does not give its own
SHARED_ROLES = ("supply_pressure", "estop")
#: the top-level keys every exciter's map inherits
_TOP = ("topology", "watchdog_device", "watchdog_timeout_s", "late_trip_count",
        "wait_timeout_s", "block_samples", "buffer_blocks", "sample_rate_hz")


def clock_domain(phys: str) -> str:
    """The device whose clock a physical channel runs on: a C Series module's chassis
    (``cDAQ1Mod4/ai0`` -> ``cDAQ1``), else its device (``Dev1/ai0`` -> ``Dev1``)."""
    dev = phys.split("/", 1)[0]
    head, sep, tail = dev.rpartition("Mod")
    return head if sep and head and tail.isdigit() else dev


@dataclass(frozen=True)
class GroupChannelMap:
    """The validated map of several exciters: one :class:`ChannelMap` per exciter, in
    the structure's exciter-point order (the first also holds the accelerometers)."""

    source: str
    names: tuple[str, ...]
    maps: tuple[ChannelMap, ...]
    #: per exciter, the roles it shares with the first (``supply_pressure``, ``estop``)
    shared: tuple[tuple[str, ...], ...]

    def __getitem__(self, name: str) -> ChannelMap:
        return self.maps[self.names.index(name)]

    @property
    def ai_domain(self) -> str:
        """The device or chassis whose sample clock every analogue input runs on."""
        return clock_domain(self.maps[0].analog["lvdt"].channel)


def parse_group_map(table, source: str, structure, cfg=None) -> GroupChannelMap:
    """Validate a ``[daqmx]`` table with ``[daqmx.exciters]`` for the exciter points of
    ``structure``.

    Raises
    ------
    ConfigError
        Naming the file, the exciter, the table and the key.
    """
    top = f"{source}: [daqmx]"
    if not isinstance(table, dict):
        raise ConfigError(f"{top} must be a table")
    names = tuple(structure.exciter_points)
    raw = table.get("exciters", {})
    if not isinstance(raw, dict) or not all(isinstance(v, dict) for v in raw.values()):
        raise ConfigError(f"{top} exciters must be tables [daqmx.exciters.<exciter point>]")
    unknown = [n for n in raw if n not in names[1:]]
    if unknown:
        what = ("the first exciter point: its roles are the [daqmx] table's"
                if unknown[0] == names[0] else "not an exciter point of structure "
                f"{structure.name!r} ({', '.join(names)})")
        raise ConfigError(f"{top} exciters.{unknown[0]}: {what}")
    missing = [n for n in names[1:] if n not in raw]
    if missing:
        raise ConfigError(f"{top} exciters.{missing[0]} missing: structure "
                          f"{structure.name!r} has exciter points {', '.join(names)}, one "
                          "[daqmx.exciters.<name>] table each after the first")
    first = {k: v for k, v in table.items() if k != "exciters"}
    maps = [parse_channel_map(first, source, cfg)]
    shared: list[tuple[str, ...]] = [()]
    for n in names[1:]:
        own = raw[n]
        bad = [k for k in own if k in _TOP or k == "accelerometers"]
        if bad:
            raise ConfigError(f"{top} exciters.{n}.{bad[0]}: give it once, in [daqmx] "
                              "(one card or chassis, one watchdog, the structure's "
                              "accelerometers)")
        sub = {k: first[k] for k in _TOP if k in first}
        inherit = tuple(r for r in SHARED_ROLES if r not in own and r in first)
        sub.update({r: first[r] for r in inherit})
        sub.update(own)
        maps.append(parse_channel_map(sub, f"{source} (exciter {n!r}: "
                                      f"[daqmx.exciters.{n}.<role>])", cfg))
        shared.append(inherit)
    _check_across(source, names, maps, shared)
    return GroupChannelMap(source, names, tuple(maps), tuple(shared))


def _check_across(source: str, names, maps: list[ChannelMap], shared) -> None:
    """One clock for the inputs, one for the outputs; no line of two exciters."""
    ai0 = clock_domain(maps[0].analog["lvdt"].channel)
    ao_role = "command" if maps[0].topology == "direct" else "reference"
    ao0 = clock_domain(maps[0].analog[ao_role].channel)
    seen: dict[str, str] = {}
    for n, m, sh in zip(names, maps, shared, strict=True):
        for c in m.ai():
            if clock_domain(c.channel) != ai0:
                raise ConfigError(f"{source}: exciter {n!r}: {c.role} {c.channel!r} is "
                                  f"not on {ai0}: every exciter's inputs run on one sample "
                                  f"clock (the device or chassis of the first LVDT, {ai0})")
        ao = m.analog[ao_role].channel
        if clock_domain(ao) != ao0:
            raise ConfigError(f"{source}: exciter {n!r}: {ao_role} {ao!r} is not on {ao0}: "
                              "every exciter's output runs on one sample clock and start "
                              f"trigger (the first exciter's {ao_role}, {ao0})")
        for role, phys in m.physical_names().items():
            if role in sh:
                continue
            key = phys.lower()
            if key in seen:
                raise ConfigError(f"{source}: exciter {n!r}: {role} {phys!r} is already "
                                  f"{seen[key]}: one line, one exciter")
            seen[key] = f"exciter {n!r}'s {role}"


def load_group_map(path, structure, cfg=None) -> GroupChannelMap | None:
    """The ``[daqmx]`` table of a rig TOML file for the exciters of ``structure``,
    validated; ``None`` if the file has none."""
    from pathlib import Path

    table = read_daqmx_table(path)
    return None if table is None else parse_group_map(table, str(Path(path)), structure, cfg)
