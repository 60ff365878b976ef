"""Which outputs the watchdog forces on expiry, from what the watchdog device can do.

* **Direct loop.**  The command AO goes to 0 V where the watchdog device sets AO
  expiration states (cDAQ chassis); an X Series watchdog sets DIO/PFI lines only, so
  there the map must put the servo-amplifier enable — or a relay that cuts the valve
  command — on a DO line of the watchdog device (``[daqmx.amp_enable]``), which the
  watchdog drives to its off level.  The manifold DO goes off in both cases.
* **Outer loop.**  The interlock DO goes off (the external controller disables the
  valve); the reference AO is left as it is (``NO_CHANGE`` where AO states exist): at
  the moment the interlock drops, 0 V would be a *position* command to wherever 0 V
  is, a jump the controller might still act on while its enable relay opens.
* ``amp_enable`` when the map has it is always a guarded DO line.

:func:`watchdog_guard` decides from the product table (:mod:`.products`); an unknown
watchdog product is assumed to take AO states unless the map gives ``amp_enable``.
"""

from __future__ import annotations

from dataclasses import dataclass

from hydromodal.errors import ConfigError
from hydromodal.rig.daqmx.channels import ChannelMap
from hydromodal.rig.daqmx.products import product


@dataclass(frozen=True)
class Guard:
    """The watchdog's expiration states."""

    device: str
    product_type: str
    ao: str  #: AO channel given a state ("" if none)
    ao_state: str  #: "0 V", "no change" or "" (not guarded)
    do_roles: tuple[str, ...]  #: DO roles forced to their off level

    def text(self, chmap: ChannelMap) -> str:
        """One sentence for ``hardware check`` and the trip messages."""
        parts = [f"{r} DO {chmap.digital[r].line} off" for r in self.do_roles]
        if self.ao_state == "0 V":
            parts.insert(0, f"AO {self.ao} 0 V")
        elif self.ao_state == "no change":
            parts.append(f"AO {self.ao} held (NO_CHANGE)")
        s = ", ".join(parts)
        if not self.ao_state:
            s += f"; AO {self.ao} not guarded (the {self.product_type} watchdog sets no AO " \
                 "state)" + (": the amplifier enable cuts the command"
                             if "amp_enable" in self.do_roles else "")
        return s


def _on_device(phys: str, device: str) -> bool:
    dev = phys.split("/", 1)[0]
    return dev == device or dev.startswith(device + "Mod")


def watchdog_guard(chmap: ChannelMap, product_type: str) -> Guard:
    """The expiration states for ``chmap`` on a watchdog device of ``product_type``.

    Raises
    ------
    ConfigError
        The direct loop's command cannot be guarded (an X Series watchdog and no
        ``[daqmx.amp_enable]``), or a guarded DO line is not on the watchdog device.
    """
    p = product(product_type)
    has_amp = "amp_enable" in chmap.digital
    ao_ok = p.watchdog_ao if p is not None else not has_amp
    wd = chmap.watchdog_device
    out_role = "command" if chmap.topology == "direct" else "reference"
    ao = chmap.analog[out_role].channel
    do_roles = tuple(r for r in (("manifold", "amp_enable") if chmap.topology == "direct"
                                 else ("interlock", "amp_enable")) if r in chmap.digital)
    for r in do_roles:
        line = chmap.digital[r].line
        if not _on_device(line, wd):
            raise ConfigError(f"{chmap.source}: [daqmx.{r}] line = {line!r}: not on the "
                              f"watchdog device {wd!r}, so the watchdog cannot force it off "
                              "(put it on a DO line of the watchdog device)")
    if chmap.topology == "direct":
        if not ao_ok and not has_amp:
            fam = p.family if p is not None else product_type
            raise ConfigError(
                f"{chmap.source}: [daqmx] watchdog_device = {wd!r} ({product_type}, {fam}): "
                "its watchdog sets DIO/PFI lines only, not the command AO: wire the "
                "servo-amplifier enable (or a relay that cuts the valve command) to a DO "
                f"line of {wd} and name it in [daqmx.amp_enable] (docs/hardware.md)")
        return Guard(wd, product_type, ao, "0 V" if ao_ok else "", do_roles)
    return Guard(wd, product_type, ao, "no change" if ao_ok else "", do_roles)
