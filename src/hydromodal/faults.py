"""The injectable faults, listed once (light: no numba, for the command line's help text).

Where each kind acts: :data:`RIG_FAULTS` on the digital twin
(:meth:`hydromodal.rig.simulated.SimulatedRig.inject`), :data:`HOST_FAULTS` on the loop
runner (:class:`hydromodal.runtime.faults.HostFaults`), :data:`HW_FAULTS` on the fake
NI-DAQmx hardware (``--rig daqmx-twin``).  Every module that needs a list imports it from
here.
"""

#: faults of the twin: the E-stop line, the supply, the servovalve, the loop timing, the LVDT
RIG_FAULTS = ("estop", "pressure-drop", "valve-stuck", "overrun", "lvdt-loss", "lvdt-rail",
              "lvdt-stuck", "lvdt-nan")
#: faults of the host: an unstable gain reaching the settings, a hung supervisor
HOST_FAULTS = ("gain-jump", "heartbeat")
#: faults of the fake NI-DAQmx hardware: a stalled host, late samples
HW_FAULTS = ("host-stall", "late")
#: every kind ``--fault`` accepts
FAULT_KINDS = tuple(sorted((*RIG_FAULTS, *HOST_FAULTS, *HW_FAULTS)))
