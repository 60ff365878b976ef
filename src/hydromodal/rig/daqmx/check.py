"""``hydromodal hardware check``: what a technician needs to know before the first run.

The devices and their products; the map against them; the capabilities the loop needs
(hardware-timed single point on the direct loop, a watchdog, and which outputs it can
force: the **guard** of the valve command); the real AI/AO/DI tasks created with the
loop's timing and **committed without being started**, their coerced sample-clock
rates read back against the controller's; the DO task only verified (a committed DO
line becomes an output at a level the map did not choose — an active-low manifold would
open); every input read once on demand, after the IEPE inputs' settling; the modules'
input delays.  Nothing is driven and the watchdog is never started.

Every line of the result is ``{"item", "detail", "status", "action"}`` with status
``ok``, ``warn`` or ``FAIL`` and, when not ok, what to do (docs/hardware.md,
*First day*).
"""

from __future__ import annotations

import time
from typing import Any

from hydromodal.errors import ConfigError, RigError
from hydromodal.rig.daqmx.channels import ChannelMap
from hydromodal.rig.daqmx.common import check_capabilities
from hydromodal.rig.daqmx.driver import Driver, device_table
from hydromodal.rig.daqmx.hwtasks import HardwareTasks, add_inputs
from hydromodal.rig.daqmx.products import (
    coerced_rate,
    iepe_settle_s,
    input_delay_s,
    product,
)


def _row(item: str, detail: str, status: str = "ok", action: str = "") -> dict[str, str]:
    return {"item": item, "detail": detail, "status": status, "action": action}


def _commit_tasks(driver: Driver, chmap: ChannelMap, rate_hz: float, rows: list) -> None:
    """The loop's AI, AO and DI tasks with its timing, committed and closed again."""
    c = driver.constants
    hw = HardwareTasks(driver, chmap)
    direct = chmap.topology == "direct"
    mode = c.AcquisitionType.HW_TIMED_SINGLE_POINT if direct else \
        c.AcquisitionType.CONTINUOUS
    try:
        hw._create_digital()
        hw.ao = driver.Task("hydromodal-check-ao")
        hw._add_ao(hw.ao)
        hw.ao.timing.cfg_samp_clk_timing(rate_hz, sample_mode=mode, **(
            {"source": f"/{hw._clock_source()}/ai/SampleClock"} if direct else
            {"samps_per_chan": 4096}))
        hw.ai = driver.Task("hydromodal-check-ai-timed")
        hw._add_ai(hw.ai)
        hw.ai.timing.cfg_samp_clk_timing(rate_hz, sample_mode=mode, **(
            {} if direct else {"samps_per_chan": 10000}))
        try:
            hw._check_rates(rate_hz)
            ok = True
        except RigError as exc:
            ok, why = False, str(exc)
        for name in ("ai", "ao"):
            r = hw.rates.get(name, float("nan"))
            rows.append(_row(f"{name.upper()} sample clock", f"committed {r:g} S/s for "
                             f"{rate_hz:g} S/s asked", "ok" if abs(r - rate_hz) <= 1e-6 *
                             rate_hz else "FAIL", "" if ok else why.split(": ", 1)[-1]))
        hw.do.control(c.TaskMode.TASK_VERIFY)
        for name in ("di", "ao", "ai"):
            getattr(hw, name).control(c.TaskMode.TASK_COMMIT)
        rows.append(_row("tasks", "AI, AO and DI committed with the loop's timing, DO "
                         "verified; none started (nothing driven, no watchdog)"))
    except driver.DaqError as exc:
        rows.append(_row("tasks", f"NI-DAQmx refused: {str(exc).splitlines()[0]} (code "
                         f"{exc.error_code})", "FAIL", "fix the map entry the message "
                         "names; see the NI-DAQmx error code"))
    finally:
        for name in ("ai", "ao", "di", "do"):
            t = getattr(hw, name)
            if t is not None:
                try:
                    t.close()
                except driver.DaqError:
                    pass


def hardware_check(driver: Driver, chmap: ChannelMap, cfg=None) -> dict[str, Any]:
    """List the devices, check ``chmap`` and the capabilities against them, commit the
    loop's tasks, read every input once; one table of ``rows``.

    Raises
    ------
    hydromodal.errors.ConfigError
        The map does not fit the devices (field named).
    hydromodal.errors.RigError
        The driver cannot list its devices.
    """
    devices = device_table(driver)
    chmap.check_devices(devices)
    rows: list[dict[str, str]] = [_row("driver", driver.name)]
    for name, d in devices.items():
        p = product(d["product_type"])
        caps = []
        if d["ai"]:
            caps.append("HWTSP AI" if d["hwtsp_ai"] else "buffered AI only")
        if d["ao"]:
            caps.append("HWTSP AO" if d["hwtsp_ao"] else "buffered AO only")
        rows.append(_row(f"device {name}", f"{d['product_type']}"
                         f" ({p.family if p else 'not in the product table'})"
                         f"{'; ' + ', '.join(caps) if caps else ''}"
                         f"{'; simulated' if d.get('simulated') else ''}",
                         "ok" if p else "warn",
                         "" if p else "unknown product: check its watchdog, HWTSP and "
                         "delay in its manual (rig/daqmx/products.py)"))
    rows.append(_row("channel map", f"{chmap.source} ({chmap.topology} loop) matches "
                     "the devices"))
    try:
        guard = check_capabilities(chmap, devices)
        wd = devices[chmap.watchdog_device]
        rows.append(_row("watchdog guard", f"{chmap.watchdog_device} "
                         f"({wd['product_type']}), {chmap.watchdog_timeout_s * 1e3:g} ms: "
                         f"on expiry {guard.text(chmap)}",
                         "ok" if guard.ao_state or "amp_enable" in guard.do_roles or
                         chmap.topology == "outer" else "warn",
                         "measure it: kill the host, the lines go to these levels within "
                         "the timeout (docs/hardware.md, First day)"))
        p = product(wd["product_type"])
        if p is not None and p.locks_on_expiry:
            rows.append(_row("watchdog recovery", f"{chmap.watchdog_device} locks after "
                             "an expiry until a device reset: arming resets it and opens "
                             "the tasks again (outputs to power-up 0 V / low)", "ok"))
    except ConfigError as exc:
        rows.append(_row("capabilities", str(exc).split(": ", 1)[-1], "FAIL",
                         "change the wiring or the map as the message says"))
        guard = None
    rate = chmap.sample_rate_hz or (cfg.controller.rate_hz if cfg is not None else 0.0)
    if cfg is not None and chmap.sample_rate_hz and \
            abs(chmap.sample_rate_hz - cfg.controller.rate_hz) > 1e-9:
        rows.append(_row("controller rate", f"[controller] rate_hz = "
                         f"{cfg.controller.rate_hz:g} but [daqmx] sample_rate_hz = "
                         f"{chmap.sample_rate_hz:g}", "FAIL", "set both to the rate the "
                         "modules commit (the sample-clock lines below)"))
    if guard is not None and rate:
        _commit_tasks(driver, chmap, rate, rows)
    settle = max([iepe_settle_s(devices[a.channel.split("/", 1)[0]]["product_type"])
                  for a in chmap.accelerometers if a.iepe], default=0.0)
    for a in chmap.accelerometers:
        pt = devices[a.channel.split("/", 1)[0]]["product_type"]
        d = input_delay_s(pt, coerced_rate(pt, rate)) if rate else 0.0
        if d:
            rows.append(_row(f"delay {a.role}", f"{a.channel} ({pt}): {d * 1e3:.3f} ms "
                             f"input delay at {coerced_rate(pt, rate):g} S/s = "
                             f"{360 * 5.0 * d:.1f} deg at 5 Hz; the EMA corrects it",
                             "ok"))
    inputs = _read_inputs(driver, chmap, settle)
    for i in inputs:
        if "level" in i:
            rows.append(_row(f"input {i['role']}", f"{i['channel']}: {i['level']} = "
                             f"{'PRESSED' if i['pressed'] else 'released'}",
                             "warn" if i["pressed"] else "ok",
                             "release the E-stop (or check its wiring and pressed_level)"
                             if i["pressed"] else ""))
        elif "iepe_current_ma" in i:
            rows.append(_row(f"input {i['role']}", f"{i['channel']}: IEPE "
                             f"{i['iepe_current_ma']:g} mA = {i['value']:.6g} {i['unit']}"
                             f" (read {settle:.1f} s after the excitation came on)"))
        else:
            rows.append(_row(f"input {i['role']}", f"{i['channel']}: {i['volts']:.4f} V = "
                             f"{i['value']:.6g} {i['unit']}"))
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
            rows.append(_row("arming", why, "FAIL", "fix what it names before a run"))
        else:
            rows.append(_row("arming", "LVDT, supply pressure and E-stop allow the loop "
                             "to close"))
    problems += [f"{r['item']}: {r['detail']}" for r in rows
                 if r["status"] == "FAIL" and r["item"] != "arming"]
    return {"driver": driver.name, "devices": devices, "topology": chmap.topology,
            "map": chmap.source, "map_ok": True, "inputs": inputs, "rows": rows,
            "guard": None if guard is None else guard.text(chmap), "problems": problems}


def _read_inputs(driver: Driver, chmap: ChannelMap, settle_s: float) -> list[dict]:
    """Every input once, on demand (software-timed), the IEPE inputs after their
    AC-coupling settling."""
    c = driver.constants
    inputs = []
    task = driver.Task("hydromodal-check-ai")
    try:
        ais = chmap.ai()
        add_inputs(driver, task, chmap)
        if settle_s > 0:
            task.control(c.TaskMode.TASK_COMMIT)  # the excitation comes on
            time.sleep(settle_s)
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
    return inputs
