"""The DAQmx fake on a structure in field conditions (issue 19): its load cell and
accelerometers read the twin's own measurement chain (ambient forces, faults), so the
direct loop records what the simulated structure rig records."""

import dataclasses

import numpy as np

from hydromodal.plant.field import AmbientSource, FieldConditions, SensorFault
from hydromodal.plant.structure import load_structure
from hydromodal.rig.base import N_RECORD
from hydromodal.rig.daqmx import channel_map_for, make_rig
from hydromodal.rig.simulated import SimulatedRig
from hydromodal.runtime.controller import Controller
from tests.rig.daqmx.test_direct import _sine


def test_direct_loop_in_field_conditions_records_what_the_simulated_rig_records(cfg):
    st = load_structure()
    sens = [dataclasses.replace(s, noise_density=0.0) for s in st.sensors]
    sens[0] = dataclasses.replace(sens[0], fault=SensorFault(flipped=True, hum_m_s2=0.002))
    st = dataclasses.replace(st, sensors=tuple(sens), field=FieldConditions(
        (AmbientSource("A2", "pink", 800.0),), fixture_mass_kg=100.0))
    chmap = channel_map_for(None, cfg, "daqmx-twin", "direct", structure=st)
    rig, _ = make_rig("daqmx-twin", cfg, chmap, structure=st)
    sim = SimulatedRig(cfg, structure=st)
    a = _sine(Controller(cfg, rig=rig), 1.0, amp=0.004, f=3.4)
    b = _sine(Controller(cfg, rig=sim), 1.0, amp=0.004, f=3.4)
    assert np.ptp(b[N_RECORD + 1]) > 0.01
    np.testing.assert_allclose(a[N_RECORD], b[N_RECORD], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(a[N_RECORD + 1:], b[N_RECORD + 1:], rtol=1e-8, atol=1e-10)
    rig.close()
