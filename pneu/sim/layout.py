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
NAX = 23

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
NSC = 25
