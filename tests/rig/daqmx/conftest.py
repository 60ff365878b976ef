"""Fixtures: a rig on the fake NI-DAQmx driver, the twin behind it."""

import pytest

from hydromodal.config import load_config
from hydromodal.rig.daqmx import EXAMPLE_MAPS, channel_map_for, make_rig


@pytest.fixture
def cfg():
    return load_config(None)


@pytest.fixture
def ocfg():
    """The bundled cDAQ example's configuration: 5120 S/s, a rate the NI 9234 runs at."""
    return load_config(str(EXAMPLE_MAPS["outer"]))


def twin_rig(cfg, topology="direct", faults=(), chmap=None, **kw):
    """``(rig, fake_hardware)`` on the bundled example map of ``topology``."""
    chmap = chmap or channel_map_for(None, cfg, "daqmx-twin", topology)
    return make_rig("daqmx-twin", cfg, chmap, faults=faults, **kw)
