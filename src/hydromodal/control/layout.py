"""Index layout of the controller's parameter and state arrays.

State is data (DESIGN.md): the compiled tick reads settings from a flat float array
``cp`` (indices ``C_*``), written only by the slow side between ticks, and keeps its
memories in ``cs`` (indices ``S_*``), so that the same numbers can be logged, reset or
inspected from the slow side.  Commands that are events rather than levels (start a
trip reset, reset the compensator) are sequence counters: the tick acts when
``cp[C_..._SEQ]`` differs from the value it saw last.
"""

# ---- parameters (settings snapshot written by the slow side) ---------------------
C_DT = 0  # tick period [s]
C_KW = 1  # transducer sensitivity [V/m], eq. 2.10
C_XMIN = 2  # stroke_min [m]
C_XMAX = 3  # stroke_max [m]
C_LV_MIN = 4  # conditioner output range [V]
C_LV_MAX = 5
C_AO_MIN = 6  # analog output range [V] (intersection with amplifier input)
C_AO_MAX = 7
C_KSA = 8  # amplifier gain [A/V], eq. 2.11
C_AMP_IN_MIN = 9
C_AMP_OUT_MIN = 10
C_AMP_OUT_MAX = 11
C_KP = 12  # target gains; the active ones follow them smoothly (bumpless)
C_TI = 13  # [s], inf = no integral action
C_TD = 14  # [s]
C_N = 15  # derivative filter factor
C_D_ON_MEAS = 16  # 1.0 derivative on measurement, 0.0 on error (eq. 2.2)
C_FB0 = 17  # low-pass filter (biquad) coefficients, a0 = 1
C_FB1 = 18
C_FB2 = 19
C_FA1 = 20
C_FA2 = 21
C_GEN_KIND = 22  # 0 hold, 1 step, 2 sine
C_GEN_AMP = 23  # target amplitude [m] (before compensation)
C_GEN_FREQ = 24  # [Hz]
C_GEN_OFFSET = 25  # target offset [m]
C_GEN_T0 = 26  # step time [s] (simulation)
C_GEN_RUN = 27  # 1 run the signal, 0 stop it (sine fades out over whole cycles)
C_FADE_CYCLES = 28  # sine fade-in/out length in cycles (0 = abrupt, as in the thesis)
C_GAIN_TAU = 29  # time constant of the gain transition [s] (0 = immediate)
C_OFFSET_RATE = 30  # offset ramp speed [m/s]
C_REF_MIN = 31  # reference limits [m] (inside the soft stroke limits)
C_REF_MAX = 32
C_MODE = 33  # requested state: 0 CONFIGURE, 1 CONTROL
C_VALVE_ON = 34  # servovalve switch
C_MANIFOLD_ON = 35  # manifold switch
C_ESTOP = 36  # 1 = emergency stop pressed
C_SAFETY_ON = 37  # 0 only for pure simulation (tuning, `simulate`)
C_COMP_ON = 38  # amplitude compensator switch
C_COMP_MIN = 39  # R_c clamp (thesis: 0.9 .. 1.1)
C_COMP_MAX = 40
C_COMP_CYCLES = 41  # cycles averaged per update
C_COMP_SETTLE = 42  # cycles skipped after an update or a change
C_COMP_STEADY_TOL = 43  # relative spread of the averaged cycles that counts as steady
C_COMP_CONV_TOL = 44  # |A - H_res| / A below which the compensator reports convergence
C_COMP_RESET_SEQ = 45
C_RESET_SEQ = 46  # trip reset
C_HEARTBEAT = 47  # incremented by the supervisor
C_SOFT_MIN = 48  # stroke soft limits [m]
C_SOFT_MAX = 49
C_FE_ABS = 50  # following error limit = abs + rel * amplitude [m]
C_FE_REL = 51
C_FE_TICKS = 52
C_ACC_MAX = 53  # acceleration trip level [m/s^2]
C_ACC_LAG = 54  # ticks between the three positions of the acceleration estimate
C_SAT_TICKS = 55  # ticks of saturated valve current that trip
C_PS_MIN = 56  # supply pressure range [Pa]
C_PS_MAX = 57
C_PS_TICKS = 58  # debounce
C_OVERRUN_S = 59  # cycle time that trips [s]
C_HB_TICKS = 60  # ticks without heartbeat that trip
C_STUCK_TICKS = 61  # identical LVDT readings that count as stuck ...
C_STUCK_I = 62  # ... while |I| exceeds this [A]
C_RAIL_MARGIN = 63  # [V] reading within this of a rail is a lost signal
C_ISAT = 64  # servovalve saturation current [A]
C_ACC_TICKS = 65  # debounce of the acceleration trip
C_AF = 66  # 4th-order low-pass of the acceleration estimate: 2 sections [b0 b1 b2 a1 a2]
C_STEP_RISE = 76  # rise time of a shaped step [s] (0: a true step, as in the thesis runs)
N_CTRL_PARAMS = 77

GEN_HOLD, GEN_STEP, GEN_SINE = 0.0, 1.0, 2.0
#: a periodic waveform played back from a table (one period, ``wave`` argument of the
#: tick; ``C_GEN_FREQ`` is 1 / period) -- the broadband multisine survey of ``ema``
GEN_WAVE = 3.0

# ---- trip codes ------------------------------------------------------------------
TRIP_NONE = 0
TRIP_ESTOP = 1
TRIP_STROKE = 2
TRIP_LVDT_RANGE = 3
TRIP_LVDT_NAN = 4
TRIP_LVDT_STUCK = 5
TRIP_FOLLOWING = 6
TRIP_ACCEL = 7
TRIP_VALVE_SAT = 8
TRIP_PRESSURE = 9
TRIP_OVERRUN = 10
TRIP_HEARTBEAT = 11
TRIP_NAMES = {
    TRIP_ESTOP: "estop",
    TRIP_STROKE: "stroke",
    TRIP_LVDT_RANGE: "lvdt-range",
    TRIP_LVDT_NAN: "lvdt-nan",
    TRIP_LVDT_STUCK: "lvdt-stuck",
    TRIP_FOLLOWING: "following-error",
    TRIP_ACCEL: "acceleration",
    TRIP_VALVE_SAT: "valve-saturation",
    TRIP_PRESSURE: "supply-pressure",
    TRIP_OVERRUN: "overrun",
    TRIP_HEARTBEAT: "heartbeat",
}

# ---- state (memories of the loop) ------------------------------------------------
S_T = 0  # controller time [s]
S_INIT = 1  # 0 before the first tick
S_PHASE = 2  # sine phase [rad]
S_I = 3  # integral term [V]
S_D = 4  # filtered derivative term [V]
S_DX_PREV = 5  # previous derivative input [V]
S_FX1 = 6  # filter memories [V]
S_FX2 = 7
S_FY1 = 8
S_FY2 = 9
S_REF = 10  # reference [m]
S_FB = 11  # feedback (filtered) [m]
S_ERR = 12  # error [m]
S_U = 13  # command [V]
S_RAW = 14  # unfiltered feedback [m]
S_MODE = 15  # active state: 0 CONFIGURE, 1 CONTROL
S_MANIFOLD = 16  # manifold output
S_TRIP = 17  # latched trip code
S_TRIP_T = 18
S_TRIP_V1 = 19  # the values that caused it
S_TRIP_V2 = 20
S_RESET_SEEN = 21
S_KP = 22  # active gains
S_TI = 23
S_TD = 24
S_ENV = 25  # sine envelope 0..1
S_FADE = 26  # +1 fading in, -1 fading out, 0 none
S_RUNNING = 27  # 1 while a signal is being generated
S_AMP_FROM = 28  # amplitude ramp (incl. R_c) [m]
S_AMP_TO = 29
S_AMP_TAU = 30  # 0..1
S_AMP = 31  # active amplitude [m]
S_OFF_FROM = 32  # offset ramp [m]
S_OFF_TO = 33
S_OFF_TAU = 34
S_OFF_DUR = 35
S_OFF = 36  # active offset [m]
S_CYCLES = 37  # whole cycles completed at full envelope
S_RC = 38  # compensation ratio R_c (eq. 2.23)
S_COMP_RESET_SEEN = 39
S_CN = 40  # per-cycle least-squares accumulators of the raw feedback
S_CY = 41
S_CS = 42
S_CC = 43
S_CSS = 44
S_CCC = 45
S_CSC = 46
S_CYS = 47
S_CYC = 48
S_H_RES = 49  # last whole-cycle response amplitude [m]
S_H_STATIC = 50  # last whole-cycle static value [m]
S_AVG_SUM = 51  # sum / min / max of H_res over the cycles being averaged
S_AVG_MIN = 52
S_AVG_MAX = 53
S_AVG_N = 54
S_SKIP = 55  # cycles still to skip
S_COMP_UPDATES = 56
S_COMP_CONVERGED = 57
S_COMP_ERR = 58  # last averaged (A - H_res) / A
S_FE_CNT = 59
S_SAT_CNT = 60
S_PS_CNT = 61
S_HB_LAST = 62
S_HB_CNT = 63
S_STUCK_CNT = 64
S_LAST_RAW_V = 65
S_RAIL_CNT = 66
S_ACC_EST = 67  # acceleration estimate [m/s^2]
S_RING_POS = 68
S_ACC_CNT = 69
S_LOOP_CLOSED = 70  # 1 while CONTROL with the servovalve on (the loop is closed)
S_RING = 71  # ring buffer of filtered positions for the acceleration estimate
RING_LEN = 64
S_AF = S_RING + RING_LEN  # acceleration low-pass: 2 sections x (x1, x2, y1, y2)
S_STEP_LVL = S_AF + 8  # shaped step: level 0..1, ramp from / to, progress 0..1
S_STEP_FROM = S_STEP_LVL + 1
S_STEP_TO = S_STEP_LVL + 2
S_STEP_TAU = S_STEP_LVL + 3
N_CTRL_STATES = S_STEP_LVL + 4
