"""Index layout of the simulated rig's arrays, shared by the numba kernels and the Python side.

The kernels take plain float64 arrays (numba compiles module-level integer constants in), so every
named quantity has a fixed slot here. All values inside these arrays are SI (m, m/s, Pa, kg, K, s, N).
"""

# ---------------------------------------------------------------- plant state x (NX,)
X_Q = 0        # 0..2  q_i: slider displacement d_i along guide i from A_i (m), PLANT.md 3.3
X_P = 3        # 3..5  platform centre p (m)
X_V = 6        # 6..11 velocities of [q1 q2 q3 px py pz] (m/s)
X_S = 12       # 12..14 valve spool position s in [-1, 1] (fraction of half stroke), PLANT.md 1.3
X_SD = 15      # 15..17 spool velocity (1/s)
X_MA = 18      # 18..20 air mass in chamber A (upper, P1) (kg), PLANT.md 1.4
X_MB = 21      # 21..23 air mass in chamber B (lower, P2) (kg)
X_TA = 24      # 24..26 gas temperature in chamber A (K)
X_TB = 27      # 27..29 gas temperature in chamber B (K)
X_Z = 30       # 30..32 LuGre bristle deflection z (m), PLANT.md 2.1
X_PS = 33      # supply node pressure after the shared line (Pa abs), PLANT.md 5
X_LAG = 34     # 34..39 pressure-sensor first-order lag states (Pa abs), order (axis, chamber) row-major
X_T = 40       # plant time (s)
X_HYS = 41     # 41..43 valve command after the spool's hysteresis (backlash) band, PLANT.md 5
NX = 44

# ---------------------------------------------------------------- per-axis parameters ax (NAX, 3)
AX_MS = 0        # slider + piston mass (kg)
AX_V0A = 1       # dead volume chamber A (m^3)
AX_V0B = 2       # dead volume chamber B (m^3)
AX_CMAX = 3      # sonic conductance at full opening (m^3/(s Pa))
AX_B = 4         # critical pressure ratio
AX_DB = 5        # dead band (fraction of half range)
AX_NULL = 6      # null offset (fraction of half range)
AX_WN = 7        # spool natural frequency (rad/s)
AX_ZETA = 8      # spool damping ratio
AX_LEAK = 9      # leakage per edge as a fraction of C_max
AX_CAB = 10      # A<->B piston-seal leak conductance (m^3/(s Pa))
AX_FC0 = 11      # Coulomb friction at zero gauge pressure (N)
AX_FCP = 12      # Coulomb rise per Pa of (p_A + p_B) gauge (N/Pa)
AX_KBRK = 13     # breakaway / Coulomb ratio
AX_VS = 14       # Stribeck velocity (m/s)
AX_SIG0 = 15     # LuGre bristle stiffness (N/m)
AX_SIG1 = 16     # LuGre bristle damping (N s/m)
AX_SIG2 = 17     # viscous friction (N s/m)
AX_MU = 18       # guide friction coefficient on the normal load
AX_RIP = 19      # relative position ripple of the Coulomb level
AX_RIPPH = 20    # ripple phase (rad)
AX_ENC = 21      # encoder scale factor (1 + error)
AX_HYST = 22     # valve hysteresis half-width (fraction of half range)
# the stiction family only (pneu.sim.stiction; profiles "stiction", "stiction-mismatched"); the first family
# never reads these slots
AX_KF_POS = 23   # Coulomb friction while the piston slides toward +y (N)
AX_KF_NEG = 24   # Coulomb friction while it slides toward -y (N)
AX_KF_BRK = 25   # breakaway / Coulomb ratio (static friction = ratio x the Coulomb level of that direction)
AX_KF_VS = 26    # Stribeck velocity (m/s)
AX_KF_VISC = 27  # viscous friction (N s/m)
AX_OR_CDA = 28   # orifice discharge area Cd Av at full opening (m^2), PLANT.md 1.2
AX_OR_PA = 29    # per-edge area gains of the asymmetric flow map: P->A, A->R, P->B, B->R
AX_OR_AR = 30
AX_OR_PB = 31
AX_OR_BR = 32
AX_OR_EXP = 33   # flow-map exponent: area = Cd Av gain a(s)^exp (a progressive spool edge for exp > 1)
AX_OR_TAU = 34   # spool first-order lag (s), PLANT.md 1.3's alternative form
AX_OR_LEAK = 35  # laminar leak of every edge as a fraction of the full-open choked flow per Pa of drop
NAX = 36

# ---------------------------------------------------------------- scalars sc (NSC,)
SC_MP = 0        # platform mass (kg)
SC_MR = 1        # rod-pair mass per limb (kg)
SC_G = 2         # gravity (m/s^2)
SC_AREA = 3      # piston area (m^2)
SC_BORE = 4      # bore (m)
SC_STROKE = 5    # stroke (m)
SC_ORIGIN = 6    # d at y = 0 (m)
SC_ROD = 7       # rod length l (m)
SC_R = 8         # gas constant (J/(kg K))
SC_KAPPA = 9     # heat-capacity ratio
SC_TSUP = 10     # supply air temperature (K)
SC_TWALL = 11    # cylinder wall temperature (K)
SC_PATM = 12     # ambient pressure (Pa abs)
SC_HWALL = 13    # wall heat-transfer coefficient (W/(m^2 K)); 0 = adiabatic
SC_PREG = 14     # regulator set pressure (Pa abs)
SC_CREG = 15     # regulator + shared line sonic conductance (m^3/(s Pa))
SC_BREG = 16     # its critical pressure ratio
SC_VLINE = 17    # supply line + manifold volume (m^3)
SC_RLAM = 18     # laminar transition pressure ratio (ISO 6358)
SC_KSTOP = 19    # end-stop stiffness (N/m)
SC_CSTOP = 20    # end-stop damping (N s/m)
SC_TAUP = 21     # pressure-sensor lag time constant (s)
SC_RIPWL = 22    # friction ripple wavelength (m)
SC_BAUM = 23     # Baumgarte natural frequency (rad/s) of the constraint stabilisation
SC_FRICTION = 24 # 1 = friction on, 0 = off (physics tests)
SC_FAMILY = 25   # plant family: 0 = LuGre / ISO 6358 (pneu.sim.plant), 1 = stick-slip / orifice (pneu.sim.stiction)
SC_OR_C1 = 26    # orifice constants (PLANT.md 1.2) from kappa and R: C1 = sqrt(k/R (2/(k+1))^((k+1)/(k-1)))
SC_OR_C2 = 27    # C2 = sqrt(2k/(R(k-1)))
SC_OR_PCR = 28   # critical pressure ratio (2/(k+1))^(k/(k-1))
SC_OR_LAM = 29   # laminar-branch slope: r^(1/k) sqrt(1 - r^((k-1)/k)) / (1 - r) at r = laminar_ratio
NSC = 30

# ---------------------------------------------------------------- SimHal's packed per-tick buffers
# numba charges ~65 ns per array argument of a call from Python, so SimHal keeps everything one tick touches
# in three flat blocks (its named arrays -- x, aux, adc_codes, counter_raw, the Feedback arrays -- are views
# into them) and the per-tick kernels (pneu.sim.tick) take slices of the blocks inside.
# float work block fw (FW_N,): plant state and everything the kernels write
FW_X = 0                    # the plant state x (NX)
FW_AUX = FW_X + NX          # the plant's auxiliary outputs (N_AUX_SLOTS)
N_AUX_SLOTS = 20            # = pneu.sim.plant.N_AUX
FW_UV = FW_AUX + N_AUX_SLOTS  # (3,) DAC output voltages the chambers see (after any line delay)
FW_FORCED = FW_UV + 3       # (3,) spool positions forced by a fault (NaN = free)
FW_FLAGS = FW_FORCED + 3    # (2,) [valve_sign, supply_ok]
FW_VIN = FW_FLAGS + 2       # (3,) the valve voltages of the write() being processed
FW_K1 = FW_VIN + 3          # (NX,) Heun stage 1
FW_K2 = FW_K1 + NX          # (NX,) Heun stage 2
FW_XT = FW_K2 + NX          # (NX,) Heun predictor
FW_GEN = FW_XT + NX         # (6,) generalised forces
FW_ACC = FW_GEN + 6         # (6,) accelerations
FW_LAM = FW_ACC + 6         # (3,) Lagrange multipliers
FW_S = FW_LAM + 3           # (3, 3) rod vectors (multibody scratch)
FW_PHIY = FW_S + 9          # (3, 6) constraint Jacobian
FW_W = FW_PHIY + 18         # (6, 3) M^-1 Phi_y^T
FW_A3 = FW_W + 18           # (3, 3) Schur complement
FW_VEC = FW_A3 + 9          # (16,) multibody vectors
FW_PIST = FW_VEC + 16       # (3,) Feedback.pistons_mm
FW_PRESS = FW_PIST + 3      # (3, 2) Feedback.pressures_bar
FW_STICK = FW_PRESS + 6    # (3, 3) stiction family: rows mode (1 stuck, 0 sliding), anchor q (m), sliding direction
FW_MOB = FW_STICK + 9       # (6, 3) stiction family: constrained mobility d(y'')/d(force on q_j) (scratch)
FW_SCR = FW_MOB + 18        # (6, 3) stiction family: scratch of the stuck-set solves
FW_N = FW_SCR + 18
# constant block kc (KC_N,): geometry, sensor errors and the calibration constants, fixed after construction
KC_GA = 0                   # (3, 3) guide top points A_i (m)
KC_GB = 9                   # (3, 3) platform joint offsets b_i (m)
KC_GU = 18                  # (3, 3) guide unit vectors u_i
KC_MINV = 27                # (6, 6) inverse mass matrix
KC_OFFSET = 63              # (3, 2) pressure-sensor offsets (bar)
KC_GAIN = 69                # (3, 2) pressure-sensor gains
KC_H = 75                   # plant sub-step (s)
KC_BAR_PER_V = 76           # sensor bar per volt (sensor side, as drawn)
KC_ADC_CODES_PER_V = 77     # ADC codes per volt (4096 / full scale)
KC_ADC_V_PER_CODE = 78      # Calibration: ADC volts per code
KC_CAL_BAR_PER_V = 79       # Calibration: bar per volt
KC_MM_PER_COUNT = 80        # Calibration: count_sign * mm per count
KC_VALVE_MIN_V = 81         # Calibration: valve range
KC_VALVE_MAX_V = 82
KC_DAC_CODES = 83           # 4096.0
KC_DAC_FULL_SCALE_V = 84    # 10.0
KC_DAC_V_PER_CODE = 85      # DAC volts per code
KC_N = 86
# int64 block iw (IW_N + 3 * delay rows,): the card registers, counters and bookkeeping
IW_APPLIED = 0              # (3,) PCI-1720U output codes (the last latched write)
IW_NEW = 3                  # (3,) codes of the write() being processed
IW_ADC = 6                  # (3, 2) PCI-1710UL codes
IW_RAW = 12                 # (3,) 32-bit counter registers
IW_EXT = 15                 # (3,) extended counts (unwrap state)
IW_ENC = 18                 # (3,) encoder counter start offsets
IW_COUNTS = 21              # (3,) Feedback.counts
IW_ZERO = 24                # (3,) Hal.zero_counts (homing)
IW_SIGN = 27                # encoder count sign (+1: counts grow downward)
IW_DELAY_I = 28             # line-delay ring index
IW_SUBSTEPS = 29            # plant sub-steps done (t = substeps * h, exact multiple of the step)
IW_DELAY_ROWS = 30          # rows of the line-delay ring (0 = no line delay)
IW_DELAY = 31               # (rows, 3) line-delay ring of codes
IW_N = 31
