"""Names of the injectable faults (light: no numba, for the command line's help text).

The authoritative lists are ``rig.simulated.RIG_FAULTS`` and
``runtime.faults.HOST_FAULTS``; ``tests/cli/test_runtime.py`` holds them equal.
"""

FAULT_KINDS = ("estop", "gain-jump", "heartbeat", "host-stall", "late", "lvdt-loss",
               "lvdt-nan", "lvdt-rail", "lvdt-stuck", "overrun", "pressure-drop",
               "valve-stuck")
