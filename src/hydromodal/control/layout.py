"""Index layout of the controller's parameter and state arrays.

State is data (DESIGN.md): the compiled tick reads settings from a flat float array
``cp`` (indices ``C_*``) and keeps its memories in ``cs`` (indices ``S_*``), so that
the same numbers can be logged, reset or inspected from the slow side.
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
C_KP = 12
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
C_GEN_AMP = 23  # [m]
C_GEN_FREQ = 24  # [Hz]
C_GEN_OFFSET = 25  # [m]
C_GEN_T0 = 26  # step time [s]
N_CTRL_PARAMS = 27

GEN_HOLD, GEN_STEP, GEN_SINE = 0.0, 1.0, 2.0

# ---- state (memories of the loop) ------------------------------------------------
S_T = 0  # controller time [s]
S_INIT = 1  # 0 before the first tick
S_PHASE = 2  # sine phase [rad]
S_I = 3  # integral term [V]
S_D = 4  # filtered derivative term [V]
S_DX_PREV = 5  # previous derivative input [V]
S_FX1 = 6  # filter input memories [V]
S_FX2 = 7
S_FY1 = 8  # filter output memories [V]
S_FY2 = 9
S_REF = 10  # reference [m]
S_FB = 11  # feedback (filtered) [m]
S_ERR = 12  # error [m]
S_U = 13  # command [V]
S_RAW = 14  # unfiltered feedback [m]
N_CTRL_STATES = 15
