"""The fake offers what the backends call with the names and values of the real
``nidaqmx`` package (skipped where the package is not installed)."""

import inspect

import pytest

from hydromodal.rig.daqmx import fake

nidaqmx = pytest.importorskip("nidaqmx")
from nidaqmx import constants as real_constants  # noqa: E402
from nidaqmx.system import Device  # noqa: E402
from nidaqmx.system.watchdog import WatchdogTask  # noqa: E402


@pytest.mark.parametrize("name", sorted(vars(fake.constants)))
def test_constants_have_the_real_names_and_values(name):
    mine, real = getattr(fake.constants, name), getattr(real_constants, name)
    for member in mine:
        assert real[member.name].value == member.value


def _params(fn):
    return list(inspect.signature(fn).parameters)


@pytest.mark.parametrize("path", [
    "ai_channels.add_ai_voltage_chan", "ai_channels.add_ai_accel_chan",
    "ao_channels.add_ao_voltage_chan",
    "do_channels.add_do_chan", "di_channels.add_di_chan", "timing.cfg_samp_clk_timing",
    "triggers.start_trigger.cfg_dig_edge_start_trig", "read", "write", "start", "stop",
    "close"])
def test_task_methods_take_the_real_parameters(path):
    from nidaqmx.task import Timing
    from nidaqmx.task.collections import (
        AIChannelCollection,
        AOChannelCollection,
        DIChannelCollection,
        DOChannelCollection,
    )
    from nidaqmx.task.triggering import StartTrigger

    real_owner = {"ai_channels": AIChannelCollection, "ao_channels": AOChannelCollection,
                  "do_channels": DOChannelCollection, "di_channels": DIChannelCollection,
                  "timing": Timing, "triggers.start_trigger": StartTrigger}
    owner, _, meth = path.rpartition(".")
    real = getattr(real_owner.get(owner, nidaqmx.Task), meth)
    mine = {"ai_channels": fake._AIChannels, "ao_channels": fake._AOChannels,
            "do_channels": fake._DOChannels, "di_channels": fake._DIChannels,
            "timing": fake._Timing, "triggers.start_trigger": fake._StartTrigger
            }.get(owner, fake.FakeTask)
    mp, rp = _params(getattr(mine, meth))[1:], _params(real)[1:]
    assert mp == rp[:len(mp)], f"{path}: fake {mp} vs nidaqmx {rp}"


def test_iepe_channel_defaults_are_the_real_ones():
    """The fake's add_ai_accel_chan defaults (units, sensitivity units, excitation) are
    nidaqmx's, member for member (so a call that relies on one behaves alike)."""
    from nidaqmx.task.collections import AIChannelCollection

    real = inspect.signature(AIChannelCollection.add_ai_accel_chan).parameters
    mine = inspect.signature(fake._AIChannels.add_ai_accel_chan).parameters
    for name in ("units", "sensitivity_units", "current_excit_source", "terminal_config"):
        assert mine[name].default.name == real[name].default.name
        assert mine[name].default.value == real[name].default.value
    for name in ("min_val", "max_val", "sensitivity", "current_excit_val"):
        assert mine[name].default == real[name].default


def test_watchdog_and_device_and_streams_exist_in_nidaqmx():
    for m in ("cfg_watchdog_ao_expir_states", "cfg_watchdog_do_expir_states", "start",
              "reset_timer", "expired", "clear_expiration", "stop", "close"):
        assert hasattr(WatchdogTask, m)
    assert _params(fake.FakeWatchdogTask.__init__)[1:] == \
        _params(WatchdogTask.__init__)[1:4]
    dev = fake.FakeDevice("Dev1", "PCIe-6363")
    for a in ("name", "product_type", "ai_physical_chans", "ao_physical_chans", "do_lines",
              "di_lines", "ai_voltage_rngs", "ao_voltage_rngs", "ai_samp_modes",
              "ai_meas_types", "is_simulated"):
        assert hasattr(dev, a) and hasattr(Device, a)
    from nidaqmx.system.watchdog import AOExpirationState, DOExpirationState
    from nidaqmx.task._in_stream import InStream
    from nidaqmx.task._out_stream import OutStream

    assert AOExpirationState._fields == fake.AOExpirationState._fields
    assert DOExpirationState._fields == fake.DOExpirationState._fields
    assert hasattr(InStream, "total_samp_per_chan_acquired")
    assert hasattr(OutStream, "regen_mode")


def test_real_driver_wraps_nidaqmx_and_the_ctypes_wait():
    from hydromodal.rig.daqmx.driver import real_driver
    from hydromodal.rig.daqmx.timing import wait_for_next_sample_clock

    d = real_driver()
    assert d.Task is nidaqmx.Task and d.wait_for_next_sample_clock is \
        wait_for_next_sample_clock
    assert d.DaqError is nidaqmx.errors.DaqError


@pytest.mark.parametrize("cls, meth", [
    ("AnalogMultiChannelReader", "read_one_sample"),
    ("AnalogMultiChannelReader", "read_many_sample"),
    ("DigitalSingleChannelReader", "read_one_sample_multi_line"),
    ("AnalogSingleChannelWriter", "write_one_sample"),
    ("AnalogSingleChannelWriter", "write_many_sample"),
    ("AnalogMultiChannelWriter", "write_one_sample"),
    ("DigitalMultiChannelReader", "read_one_sample_one_line")])
def test_stream_readers_and_writers_take_the_real_parameters(cls, meth):
    import nidaqmx.stream_readers as readers
    import nidaqmx.stream_writers as writers

    real = getattr(getattr(readers, cls, None) or getattr(writers, cls), meth)
    mp, rp = _params(getattr(getattr(fake, cls), meth))[1:], _params(real)[1:]
    assert mp == rp[:len(mp)], f"{cls}.{meth}: fake {mp} vs nidaqmx {rp}"


def test_the_per_sample_calls_through_nidaqmx_make_one_interpreter_call_each():
    """nidaqmx 1.7's own classes over a stub interpreter (as its unit tests do): the
    backends' read_ai / read_estop / write_command are one C call each; Task.read and
    Task.write query the channels' names and types first (21 calls for the three)."""
    from hydromodal.config import load_config
    from hydromodal.rig.daqmx import channel_map_for
    from hydromodal.rig.daqmx.driver import real_driver
    from hydromodal.rig.daqmx.hwtasks import HardwareTasks
    from hydromodal.rig.daqmx.stubinterp import stub_nidaqmx

    cfg = load_config(None)
    chmap = channel_map_for(None, cfg, "daqmx-twin", "direct")
    ni = real_driver()
    with stub_nidaqmx() as stub:
        hw = HardwareTasks(ni, chmap)
        hw._create_digital()
        hw.ao, hw.ai = ni.Task("ao"), ni.Task("ai")
        hw._add_ao(hw.ao)
        hw._add_ai(hw.ai)
        hw.make_streams()
        stub.calls.clear()
        assert list(hw.read_ai()) == [0.0] * 4 and hw.read_estop() is False  # line high
        hw.write_command(0.5)
        assert dict(stub.calls) == {"read_analog_f64": 1, "read_digital_lines": 1,
                                    "write_analog_scalar_f64": 1}
        stub.calls.clear()
        hw.ai.read(), hw.di.read(), hw.ao.write(0.5)
        assert sum(stub.calls.values()) == 21 and stub.calls["get_chan_attribute_int32"] == 14
        for t in (hw.ai, hw.ao, hw.di, hw.do):
            t.close()
