"""``hydromodal hardware check``: devices, the map against them, every input read once.

Nothing is driven: no output task is created (the valve stays off, the manifold closed)
and no watchdog is started; the inputs are read on demand (software-timed).
"""

from __future__ import annotations

from typing import Any

from hydromodal.rig.daqmx.channels import ChannelMap
from hydromodal.rig.daqmx.driver import Driver, device_table
from hydromodal.rig.daqmx.hwtasks import add_inputs


def hardware_check(driver: Driver, chmap: ChannelMap, cfg=None) -> dict[str, Any]:
    """List the devices, check ``chmap`` against them, read every input once.

    Raises
    ------
    hydromodal.errors.ConfigError
        The map does not fit the devices (field named).
    hydromodal.errors.RigError
        The driver cannot list its devices.
    """
    devices = device_table(driver)
    chmap.check_devices(devices)
    c = driver.constants
    inputs = []
    task = driver.Task("hydromodal-check-ai")
    try:
        ais = chmap.ai()
        add_inputs(driver, task, chmap)
        vals = task.read()
        vals = vals if len(ais) > 1 else [vals]
        for ch, v in zip(ais, vals, strict=True):
            iepe = getattr(ch, "iepe", False)  # NI-DAQmx scales an IEPE channel itself
            inputs.append({"role": ch.role, "channel": ch.channel,
                           "volts": None if iepe else float(v),
                           "value": ch.to_si(float(v)), "unit": ch.unit,
                           **({"iepe_current_ma": ch.iepe_current_ma} if iepe else {})})
    finally:
        task.close()
    d = chmap.digital["estop"]
    task = driver.Task("hydromodal-check-di")
    try:
        task.di_channels.add_di_chan(d.line, "estop",
                                     line_grouping=c.LineGrouping.CHAN_PER_LINE)
        level = bool(task.read())
    finally:
        task.close()
    inputs.append({"role": "estop", "channel": d.line, "level": "high" if level else "low",
                   "pressed": level == d.level_high})
    problems = []
    if cfg is not None:
        from hydromodal.rig.base import Measurement
        from hydromodal.rig.daqmx.direct import arm_problem

        by = {i["role"]: i for i in inputs}
        ps = by["supply_pressure"]["value"] if "supply_pressure" in by else \
            cfg.hydraulics.supply_pressure_pa
        why = arm_problem(cfg, Measurement(0.0, by["lvdt"]["value"], ps, 0.0, float("nan"),
                                           False, by["estop"]["pressed"]))
        if why:
            problems.append(f"the loop would not close now: {why}")
    return {"driver": driver.name, "devices": devices, "topology": chmap.topology,
            "map": chmap.source, "map_ok": True, "inputs": inputs, "problems": problems}
