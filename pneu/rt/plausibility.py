"""Fast sensor and actuator plausibility checks (docs/security.md), called by the loop after
:meth:`pneu.rt.safety.SafetyMonitor.tracking` while a job's path runs (PRINTING, PAUSED): the regime
the thresholds below were measured in. Homing, easing off the end stops and the park move have other
pressure transients and are covered by the checks of :mod:`pneu.rt.safety` alone.

The checks of :mod:`pneu.rt.safety` catch gross faults (a reading outside any physical window, a
jump no piston can make, a following error over FERROR). Several faults pass those for tens of ticks
while the controller, trusting a bad reading, drives a piston hard. Each check here looks for the
signature the fault leaves in the signals the loop already has. Measured numbers: docs/security.md;
the fault-free margins of every check: ``bench/false_trips.py``.

**Chamber model envelope** (the evidence for a stuck spool, a lost supply and a stuck pressure sensor).
For each of the six chambers, each tick, the polytropic chamber equation of PLANT.md 1.4,

    p' = n R T / V (mdot_in - mdot_out) - n p A q' / V       (chamber A: V = V0A + A y; B: V0B + A (L - y))

with the ISO 6358 valve flow of PLANT.md 1.1 (fill from the supply, vent to ambient, fully open edge
times the spool opening), gives an *interval* for the pressure change since the last tick rather than a
value: the controller's model is not the plant (PLANT.md 3.3, the mismatched and hard profiles), so
every uncertain term is bounded instead of guessed:

- the spool opening: anywhere between the smallest and the largest command of the last D ticks
  (:func:`envelope_delay_ticks`: the DAC's ZOH, the compute tick, the longest line the rig may have, the
  spool's 2 % settling and the sensor's lag, PLANT.md 1.3 and 5: 17 ticks with an unidentified rig's 5 ms
  line), widened by the dead band and the null offset (``_OPENING_MARGIN``);
- the metering edge's shape: the least flow at an opening a is a^1.5 of the full-open flow (the most
  progressive edge of PLANT.md 1.3; a linear edge passes a), the most is a;
- the flow gain (C and b +-20 %, a per-edge area gain up to 1.35, gas temperature off 293 K after fast
  fills and vents; a vent as fast as adiabatic, kappa times the isothermal rate) and the
  supply pressure (regulator +-0.15 bar, droop of the shared line, PLANT.md 5): ``_GAIN_LO/HI``,
  ``_SUPPLY_LO/HI_BAR``; the laminar leak of every edge (1-3 % of C, PLANT.md 1.3) both ways;
- the volume-change term p A q' / V with the polytropic exponent anywhere in 1.0-1.4 and the piston
  speed anywhere between the last three encoder steps (the sensor lags the encoder by ~1 ms).

The residual of a chamber is how far its measured change over the last ``safety.model_window_ticks``
ticks lies outside the sum of those intervals (0 inside; a window that still holds ticks from before the
envelope had its history counts 0). Its thresholds follow from the pressure noise sigma_p
(``safety.pressure_noise_bar``, identified when measured) and ``safety.noise_k`` (:func:`noise_thresholds_bar`):
a residual is the difference of two readings, noise sqrt(2) sigma_p.
A residual over its threshold means the pneumatics did not do what the command does:

- Valve not responding (stuck spool): both chambers of one axis outside their envelopes in *opposite*
  directions by more than x sqrt(2) sigma_p, Q(x)^2 = Q(k) (two independent readings out at once) (the spool connects A and B to supply and exhaust the other way round from the command):
  20-40 ticks before the following error would show it. Backstop: a command saturated the same way (``|u - centre| >
  safety.valve_saturated_v``) long enough for every earlier command to have left the chambers
  (:func:`valve_force_delay_ticks`) and then at least ``safety.valve_check_ticks`` ticks, the piston not
  moving the way it pushes since, and the pressure difference along the push fell since by more
  than 2 k sigma_p plus what a drooping supply can take back from the filled chamber
  (:func:`valve_force_bar`): an open spool fills the push side and vents the other, so only a spool
  that does not follow the command can make that force fall. safe() cannot close a
  stuck spool: detection names the cause and stops the other axes and the extruder.
- Supply lost: a chamber below its envelope while its sibling is not above its own, on
  ``safety.supply_model_ticks`` ticks in a row (a chamber being filled falls or lags: the shared supply
  line empties through the valves, PLANT.md 5; the confirmation lets a spool stuck the other way show
  its second chamber first, so it is named a valve). Common mode: one supply feeds the three valves, so
  a lost supply leaves chambers short on several axes at once, each by less than the per-chamber
  threshold while the spools swing across centre: the largest shortfall of each axis (its sibling not
  above), summed over the axes when two or more have one, over 2 k sigma_p (two axes' residuals) on
  ``safety.supply_common_ticks`` ticks (a stuck spool or a stuck sensor is one axis). The per-chamber
  rule's threshold is k sqrt(2) sigma_p. Backstops: the
  mean of the six pressures ``safety.supply_fall_bar`` below its value at the path's start, or falling
  more than ``safety.supply_drop_bar`` within ``safety.supply_drop_ticks`` ticks.
- Stuck pressure sensor: the same ADC code on ``safety.pressure_stuck_short_ticks`` ticks in a row
  while the envelope of that chamber over those ticks excludes "no change" by more than
  ``safety.pressure_stuck_gap_bar`` (a live reading repeats only when the chamber barely changes); or
  on ``safety.pressure_stuck_sibling_ticks`` ticks while the axis's other chamber moved more than
  ``safety.pressure_stuck_sibling_bar`` (one spool and one piston drive both chambers, PLANT.md 1.4:
  a chamber holds still only while its sibling does; fault-free max 0.039 bar); or the same code on
  ``safety.pressure_stuck_ticks`` ticks in a row in which the axis's command or its other chamber
  changed (the noise-limited rule: a live 12-bit reading with 0.05-0.1 % FS noise, PLANT.md 5,
  repeated at most 6 times in 16 M fault-free sensor samples; the count of runs falls ~11x per extra
  repeat, so 10 repeats extrapolate to ~1 false trip in 10^4 hours).

**Open-circuit pressure sensor**: a reading at or below ``safety.pressure_open_bar``. The SDE1 reads 0 V
= 0 bar gauge with its wire off (PLANT.md 5); a chamber of a pressurized rig sits far above ambient.

**Frozen encoder** (derivation: docs/security-derivations.md, "Frozen encoder"). There is no second
position sensor, and a piston held by static friction (stick-slip at low speed, at every reversal and
start) shows no count change for as long as the net force on it stays below its breakaway, while the
controller, seeing no motion, opens the valve. Two properties of a held piston tell it from a frozen
counter on a moving one (PLANT.md 1.4, 3.2), each checked while the count stands still:

- force balance: friction holds it, so |A mean(p_A - p_B)| over ``safety.frozen_window_ticks`` ticks
  stays within ``F_S,max + |G|max + coupling + A (2 e_off + e_gain |dp| + k sigma_p sqrt(2/n))``
  (``safety.frozen_breakaway_n``, ``frozen_gravity_n``, ``frozen_coupling_n``, ``pressure_offset_bar``,
  ``pressure_gain_error``, ``noise_k``, ``pressure_noise_bar``);
- mass balance: it changes no chamber volume, so A (p_A - p_B) changes by what the valve flows alone allow:
  per tick an interval from the commands that can still act (the envelope's look-back
  :func:`envelope_delay_ticks`; largest dead band
  and null offset ``safety.valve_null_band``, a metering edge up to a^1.5, flow gain
  ``safety.valve_flow_gain_lo`` .. 1.7, b 0.2-0.45, supply -0.6/+0.3 bar, dead volume +-30 %, the readings'
  offset and noise toward less flow, 3 % edge leaks), summed over a window of 24 ticks and compared with
  the change between means of 8 readings at its ends, beyond 2 k sigma_p / sqrt(8) A plus the sensors'
  gain error. A moving piston's growing and shrinking volumes take up the flow (a frozen counter with the
  controller saturating the valve), so its force builds slower than a held piston's must.

A moving piston is told apart only once its volume term exceeds the uncertainty of the flow: ~0.7 m/s on
an unidentified rig's bounds (the floor, docs/security.md); identified values (pneu.identified) narrow it.

Trip evidence (``axis``, ``value``, ``limit``, ``rule``, ``chamber``: the fields of
pneu.rt.states.fault_message): ``rule`` (a FaultRule) names which rule of a fault code tripped, where one
code has several: the frozen encoder's force balance gives the force and its bound (N), its mass balance
the measured force change over the window and the stuck-piston limit it crossed (N); the envelope's valve trip gives the smaller of the two chamber residuals against
its threshold (bar), the saturated-command backstop the fall of the pressure difference along the push and its limit (bar); the supply
trips give the chamber's shortfall (chamber model), the summed shortfall (common mode), or the mean
pressure (its fall, its drop); the stuck-sensor trips give the number of identical readings and the
chamber (0 = P1, 1 = P2).

Cost: all arithmetic is one compiled kernel (:func:`_tick`, one inline helper per check) over preallocated
state arrays; ``check``
is one call and the unpacking of its result. ``margins`` holds, after every tick, each check's
statistic divided by its threshold (``MARGIN_NAMES``; >= 1 trips), and ``worst`` the largest of each
since it was zeroed: the false-trip bench reads it, and the loop keeps it in the status block for the
job summary.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pneu.config import piston_area_m2, valve_sign
from pneu.control.models import RHO0_KG_M3, flow_function
from pneu.rt.states import MARGIN_NAMES, Fault, FaultRule

# envelope constants (see the module doc); the residual threshold and the windows are config keys
_GAIN_LO, _GAIN_HI = 0.6, 1.7           # flow gain: C +-20 %, b (hard profile), a per-edge area gain of an asymmetric
                                        # flow map up to 1.35 (as the frozen check's _FROZEN_GAIN_HI), gas temperature
_POLY_LO, _POLY_HI = 1.0, 1.4           # polytropic exponent of the volume-change term (PLANT.md 1.4)
_LEAK = 0.04                            # laminar edge leak, a fraction of the full-open flow (PLANT.md 1.3: 1-3 %)
_OPENING_MARGIN = 0.08                  # dead band 0-5 % + null offset +-2 % + spool overshoot (PLANT.md 1.3)
_SUPPLY_LO_BAR, _SUPPLY_HI_BAR = -0.6, 0.3  # supply abs pressure around pneumatics.supply_bar_abs (droop, regulator)
_MOTION_STEPS = 3                       # encoder steps the piston speed is bounded by
# frozen-encoder mass balance (docs/security.md, "Frozen encoder"): bounds of a stuck piston's force change
_B_LO, _B_HI = 0.2, 0.45                # critical pressure ratio b of a spool valve (PLANT.md 1.3)
_EDGE_EXP_MAX = 1.5                     # most progressive metering edge, area ~ a^n (n 1-1.5)
_FROZEN_GAIN_HI = 1.7                   # C +-20 % times a per-edge area gain up to 1.35 (asymmetric flow map)
_V0_TOL = 0.3                           # dead volume +-30 % (PLANT.md 1.4)
_EDGE_LEAK = 0.03                       # laminar leak of a closed edge, of its full-open flow (PLANT.md 1.3)
_FROZEN_SETTLE_TICKS = 2                # the first reading used: sensor lag (1 ms) after the last count change
_MASS_WINDOW_TICKS = 24                 # W: the mass balance compares the force change over W ticks ...
_MASS_AVERAGE_TICKS = 8                 # ... between averages of M readings at each end (noise / sqrt(M))

H = 48  # ring length (ticks of history): the frozen encoder's mass-balance window and averages
_FORCE_LAG_TICKS = 2                    # the pressure sensor's lag in ticks (1 ms first order, PLANT.md 5), rounded up
_SPOOL_SETTLE_DAMPING = 0.7             # the spool's zeta (PLANT.md 1.3): 2 % settling in 4 / (zeta omega_n)
_SENSOR_SETTLE_TAUS = 5.0               # a first-order sensor within e^-5 of a new trend
_STUCK_RUN_MAX = 23                     # ticks of a stuck-sensor run the envelope and sibling tests look back

# ring columns
_RP, _RU, _RY, _RLO, _RHI, _RM, _RE = 0, 6, 9, 12, 18, 24, 25
_RFL, _RFH = 28, 31                    # per axis: the stuck-piston force-change interval of the tick (N)
_RCOLS = 34
# int state
_IC, _IST, _ISAME, _ISAT, _IK, _ISUP, _ICOM = 0, 3, 6, 12, 15, 16, 22
_INT_N = 23
# float state
_FSS, _FPU, _FSG, _FM0, _FPP, _FRS = 0, 3, 6, 9, 10, 16
_FLT_N = 22
# parameters
# The kernel's parameter vector, slot by slot: the name its index constant _P_<NAME> is generated
# from, and the daemon key that sets it (None: derived from the rig's geometry and pneumatics below).
PARAMETERS: tuple[tuple[str, str | None], ...] = (
    ("HEAT_RATIO", None),
    ("GAS_RT", None),
    ("SUPPLY_LO_PA", None),
    ("SUPPLY_HI_PA", None),
    ("AMBIENT_PA", None),
    ("SONIC_CONDUCTANCE", None),
    ("CRITICAL_RATIO", None),
    ("PISTON_AREA_M2", None),
    ("DEAD_VOLUME_A_M3", None),
    ("DEAD_VOLUME_B_M3", None),
    ("STROKE_M", None),
    ("CENTRE_V", None),
    ("HALF_SPAN_V", None),
    ("VALVE_SIGN", None),
    ("DELAY_MAX_TICKS", None),
    ("WINDOW_TICKS", 'model_window_ticks'),
    ("VALVE_RESIDUAL_BAR", None),
    ("SUPPLY_RESIDUAL_BAR", None),
    ("OPEN_BAR", 'pressure_open_bar'),
    ("STUCK_TICKS", 'pressure_stuck_ticks'),
    ("STUCK_SHORT_TICKS", 'pressure_stuck_short_ticks'),
    ("STUCK_GAP_BAR", 'pressure_stuck_gap_bar'),
    ("SUPPLY_FALL_BAR", 'supply_fall_bar'),
    ("SUPPLY_DROP_BAR", 'supply_drop_bar'),
    ("SUPPLY_DROP_TICKS", 'supply_drop_ticks'),
    ("PRESSURE_NOISE_BAR", None),
    ("PRESSURE_OFFSET_BAR", 'pressure_offset_bar'),
    ("PRESSURE_GAIN_ERROR", 'pressure_gain_error'),
    ("NOISE_K", 'noise_k'),
    ("NULL_BAND", 'valve_null_band'),
    ("FLOW_GAIN_LO", 'valve_flow_gain_lo'),
    ("FROZEN_BREAKAWAY_A_N", None),
    ("FROZEN_BREAKAWAY_B_N", None),
    ("FROZEN_BREAKAWAY_C_N", None),
    ("FROZEN_GRAVITY_N", 'frozen_gravity_n'),
    ("FROZEN_COUPLING_N", 'frozen_coupling_n'),
    ("FROZEN_WINDOW_TICKS", 'frozen_window_ticks'),
    ("VALVE_CHECK_TICKS", 'valve_check_ticks'),
    ("VALVE_SATURATED_V", 'valve_saturated_v'),
    ("VALVE_FORCE_DELAY_TICKS", None),
    ("VALVE_FORCE_BAR", None),
    ("STUCK_SIBLING_TICKS", 'pressure_stuck_sibling_ticks'),
    ("STUCK_SIBLING_BAR", 'pressure_stuck_sibling_bar'),
    ("SUPPLY_MODEL_TICKS", 'supply_model_ticks'),
    ("SUPPLY_COMMON_BAR", None),
    ("SUPPLY_COMMON_TICKS", 'supply_common_ticks'),
)
for _slot, (_name, _key) in enumerate(PARAMETERS):
    globals()["_P_" + _name] = _slot  # numba reads module ints as constants
_PAR_N = len(PARAMETERS)

_NM = len(MARGIN_NAMES)
# ``out``: the trip's evidence (the fields of pneu.rt.states.fault_message), then one margin per
# MARGIN_NAMES entry; the index constants _M_<NAME> are generated from MARGIN_NAMES
_E_AXIS, _E_VALUE, _E_LIMIT, _E_RULE, _E_CHAMBER = 0, 1, 2, 3, 4
_E_N = 5
for _slot, _name in enumerate(MARGIN_NAMES):
    globals()["_M_" + _name.upper()] = _E_N + _slot
_MEAN_FALL, _MEAN_DROP, _CHAMBER_MODEL, _COMMON_MODE, _SATURATED, _FORCE_BALANCE, _MASS_BALANCE = (
    int(FaultRule.MEAN_FALL), int(FaultRule.MEAN_DROP), int(FaultRule.CHAMBER_MODEL), int(FaultRule.COMMON_MODE),
    int(FaultRule.SATURATED_COMMAND), int(FaultRule.FORCE_BALANCE), int(FaultRule.MASS_BALANCE))
# Fault codes as plain ints for the kernel (pneu.rt.states.Fault)
_OPEN, _STUCK, _SUPPLY, _FROZEN, _VALVE = (int(Fault.PRESSURE_OPEN), int(Fault.PRESSURE_STUCK), int(Fault.SUPPLY_LOST),
                                           int(Fault.ENCODER_FROZEN), int(Fault.VALVE_STUCK))


def _normal_tail(x: float) -> float:
    return 0.5 * math.erfc(x / math.sqrt(2.0))


def _tail_inverse(q: float) -> float:
    """x with a standard normal's one-sided tail Q(x) = q (bisection; q in (1e-300, 0.5))."""
    lo, hi = 0.0, 40.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if _normal_tail(mid) > q:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def chance_repeat_ticks(sigma_p_min_bar: float, lsb_bar: float, k: float) -> int:
    """The shortest run of one repeated ADC code a stuck-sensor rule may trip on: a live sensor on a
    steady chamber repeats its code by chance (docs/security-derivations.md, "Stuck pressure sensor"). R
    repeats are R + 1 readings true + white noise in one code: over the codes j, sum_j P_j^(R+1), P_j the
    chance of code j (taken at the worst offset of the true pressure within a code). The run trips only
    where that chance is within the one-sided tail Q(k) every noise test keeps. The quietest sensor the rig
    may have (``sigma_p_min_bar``) repeats most, so it sets R: 16 at sigma_p = 2 codes, 11 at 6.4."""
    budget = _normal_tail(k)
    r = sigma_p_min_bar / lsb_bar  # noise in codes
    span = int(math.ceil(8.0 * r)) + 2
    worst = np.zeros(200)
    for off in np.linspace(0.0, 0.5, 11):  # the true pressure's place within its code (symmetric about 0.5)
        edges = (np.arange(-span, span + 2) - off) / max(r, 1e-12)
        pj = np.diff(0.5 * np.array([math.erfc(-e / math.sqrt(2.0)) for e in edges]))
        worst = np.maximum(worst, [float((pj ** (n + 1)).sum()) for n in range(200)])
    hits = np.flatnonzero(worst <= budget)
    if not len(hits):
        raise ValueError(f"pressure noise {sigma_p_min_bar} bar is too small for a repeated-code rule within "
                         f"Q({k}) in 200 ticks")
    return int(max(hits[0], 2))


def noise_thresholds_bar(sigma_p_bar: float, k: float) -> tuple[float, float, float]:
    """The envelope's residual thresholds from the pressure noise (docs/security.md, "Fault checks from
    physics"): a residual is a difference of two readings, noise sqrt(2) sigma_p. Every test keeps the
    one-sided tail Q(k) of one k-sigma reading. Supply, one chamber: k sqrt(2) sigma_p. Supply, common mode
    (the shortfalls of two axes summed, noise 2 sigma_p): 2 k sigma_p. Valve (both chambers of one axis out
    at once, opposite ways, independent noise): x sqrt(2) sigma_p with Q(x)^2 = Q(k).
    Returns (valve, supply per chamber, supply common mode), bar."""
    x_valve = _tail_inverse(math.sqrt(_normal_tail(k)))
    s2 = math.sqrt(2.0) * sigma_p_bar
    return x_valve * s2, k * s2, 2.0 * k * sigma_p_bar


def valve_force_bar(sigma_p_bar: float, k: float) -> float:
    """The saturated-command backstop's threshold (bar of A (p_A - p_B) / A): the change of a pressure
    difference between two ticks is four readings' noise, 2 sigma_p, held to the one-sided Q(k)."""
    return 2.0 * k * sigma_p_bar


def _settle_s(cfg) -> float:
    """Command to chamber, the slowest a rig may be: the DAC's ZOH, the compute tick, the longest line
    (`valves.line_delay_max_s`, identified when measured) and the spool's 2 % settling 4 / (zeta omega_n)."""
    tick = cfg.control.period_s
    omega_n = 2.0 * math.pi * cfg.valves.bandwidth_hz
    return 0.5 * tick + tick + cfg.valves.line_delay_max_s + 4.0 / (_SPOOL_SETTLE_DAMPING * omega_n)


def envelope_delay_ticks(cfg) -> int:
    """D, the envelope's look-back: a command older than D ticks no longer acts on the opening by more
    than the spool's 2 % settling (docs/security-derivations.md, "Valve stuck open", item 2), plus one
    sensor time constant (the reading lags the chamber): 17 ticks unidentified (5 ms line), 12 with none."""
    t = _settle_s(cfg) + cfg.sensors.pressure_lag_s
    return int(math.ceil(t / cfg.control.period_s - 1e-9))


def valve_force_delay_ticks(cfg) -> int:
    """Ticks a saturated command must have lasted before the backstop's window starts: every command from
    before it has left the chambers (docs/security-derivations.md, "Valve stuck"). The DAC's ZOH, the
    compute tick, the longest line the rig may have, the spool's 2 % settling 4 / (zeta omega_n) and five
    of the pressure sensor's time constants: 21 ticks unidentified (5 ms line), 16 with no line."""
    t = _settle_s(cfg) + _SENSOR_SETTLE_TAUS * cfg.sensors.pressure_lag_s
    return int(math.ceil(t / cfg.control.period_s - 1e-9))


@njit(cache=True)
def _envelope(par, ring, k, dt_s, resid):
    """One-tick pressure-change interval of each chamber into the ring (bar), and the signed residual of
    the measured change over the window against the summed intervals (bar, 0 inside). PLANT.md 1.1, 1.4."""
    s = k % H
    sp = (k - 1) % H
    dmax = int(par[_P_DELAY_MAX_TICKS])
    kappa, rt, patm, cmax, b, area = par[_P_HEAT_RATIO], par[_P_GAS_RT], par[_P_AMBIENT_PA], par[_P_SONIC_CONDUCTANCE], par[_P_CRITICAL_RATIO], par[_P_PISTON_AREA_M2]
    ps_lo, ps_hi, stroke = par[_P_SUPPLY_LO_PA], par[_P_SUPPLY_HI_PA], par[_P_STROKE_M]
    for i in range(3):
        # spool opening bounds from the commands that can still be acting (command index k-1 is u_prev of tick k)
        smin = 1e9
        smax = -1e9
        for d in range(dmax + 1):
            x = par[_P_VALVE_SIGN] * (ring[(k - 1 - d) % H, _RU + i] - par[_P_CENTRE_V]) / par[_P_HALF_SPAN_V]
            smin = min(smin, x)
            smax = max(smax, x)
        a_lo = max(-1.0, smin - _OPENING_MARGIN)
        a_hi = min(1.0, smax + _OPENING_MARGIN)
        y_m = min(max(ring[sp, _RY + i] * 1e-3, 0.0), stroke)
        dy_lo = 1e9
        dy_hi = -1e9
        for d in range(_MOTION_STEPS):
            dy = (ring[(k - d) % H, _RY + i] - ring[(k - d - 1) % H, _RY + i]) * 1e-3
            dy_lo = min(dy_lo, dy)
            dy_hi = max(dy_hi, dy)
        for j in range(2):
            p_pa = max(ring[sp, _RP + 2 * i + j] * 1e5 + patm, 0.2 * patm)
            if j == 0:
                vol = par[_P_DEAD_VOLUME_A_M3] + area * y_m
                side = 1.0   # A fills for an opening > 0 and grows with y
            else:
                vol = par[_P_DEAD_VOLUME_B_M3] + area * (stroke - y_m)
                side = -1.0
            # full-opening pressure rates (Pa per tick): adiabatic fill from the supply, isothermal vent
            q = cmax * RHO0_KG_M3 / vol * dt_s
            fill_lo = kappa * rt * q * ps_lo * flow_function(p_pa / ps_lo, b)
            fill_hi = kappa * rt * q * ps_hi * flow_function(p_pa / ps_hi, b)
            vent = rt * q * p_pa * flow_function(patm / p_pa, b)
            o1 = side * a_lo
            o2 = side * a_hi
            if o1 > o2:
                o1, o2 = o2, o1
            # a metering edge passes between a^n and a of its full-open flow at opening a (n 1-1.5, PLANT.md
            # 1.3): the least fill and the least vent take the most progressive edge
            lo = o1 ** _EDGE_EXP_MAX * fill_lo if o1 > 0.0 else o1 * vent
            hi = o2 * fill_hi if o2 > 0.0 else -((-o2) ** _EDGE_EXP_MAX) * vent
            # the fastest vent is adiabatic (n = kappa: the gas cools as it leaves), the slowest isothermal
            lo *= _GAIN_LO if lo > 0.0 else _GAIN_HI * kappa
            hi *= _GAIN_HI if hi > 0.0 else _GAIN_LO
            leak = _LEAK * (fill_hi + vent)
            lo -= leak
            hi += leak
            # volume change dp = -n p dV / V, dV = side * A * dy
            m1 = -side * p_pa * area * dy_lo / vol
            m2 = -side * p_pa * area * dy_hi / vol
            mlo = min(m1, m2)
            mhi = max(m1, m2)
            lo += _POLY_HI * mlo if mlo < 0.0 else _POLY_LO * mlo
            hi += _POLY_HI * mhi if mhi > 0.0 else _POLY_LO * mhi
            ring[s, _RLO + 2 * i + j] = lo * 1e-5
            ring[s, _RHI + 2 * i + j] = hi * 1e-5
    nwin = int(par[_P_WINDOW_TICKS])
    for c in range(6):
        slo = 0.0
        shi = 0.0
        for w in range(nwin):
            slo += ring[(k - w) % H, _RLO + c]
            shi += ring[(k - w) % H, _RHI + c]
        dm = ring[s, _RP + c] - ring[(k - nwin) % H, _RP + c]
        if dm > shi:
            resid[c] = dm - shi
        elif dm < slo:
            resid[c] = dm - slo
        else:
            resid[c] = 0.0


@njit(cache=True, inline="always")
def _record(par, iv, fv, ring, k, counts, p_bar, u_v, y_mm, q_ref_mm):
    """This tick's signals into the ring; on the path's first tick (k == 0) the history starts here.
    Returns the mean of the six chamber pressures (bar)."""
    s = k % H
    mean = 0.0
    for i in range(3):
        ring[s, _RU + i] = u_v[i]
        ring[s, _RY + i] = y_mm[i]
        ring[s, _RE + i] = q_ref_mm[i] - y_mm[i]
        for j in range(2):
            ring[s, _RP + 2 * i + j] = p_bar[i, j]
            mean += p_bar[i, j]
    mean /= 6.0
    ring[s, _RM] = mean
    if k == 0:
        for i in range(3):
            iv[_IC + i] = counts[i]
            iv[_IST + i] = 0
            iv[_ISAT + i] = 0
            fv[_FSS + i] = 0.0
            fv[_FPU + i] = u_v[i]
            fv[_FSG + i] = 0.0
        iv[_ICOM] = 0
        for c in range(6):
            iv[_ISAME + c] = 0
            iv[_ISUP + c] = 0
            fv[_FPP + c] = ring[s, _RP + c]
            ring[s, _RLO + c] = 0.0
            ring[s, _RHI + c] = 0.0
        fv[_FM0] = mean
    return mean


@njit(cache=True, inline="always")
def _check_open_circuit(par, ring, s, out):
    """A chamber reading at or below the open-circuit level (PLANT.md 5: 0 V = 0 bar gauge)."""
    code = 0
    lowest = 1e9
    for c in range(6):
        v = ring[s, _RP + c]
        if v < lowest:
            lowest = v
            if v <= par[_P_OPEN_BAR] and code == 0:
                code = _OPEN
                out[_E_AXIS] = c // 2
                out[_E_VALUE] = v
                out[_E_LIMIT] = par[_P_OPEN_BAR]
                out[_E_CHAMBER] = c % 2
    out[_M_PRESSURE_OPEN] = par[_P_OPEN_BAR] / max(lowest, 1e-9)
    return code


@njit(cache=True, inline="always")
def _update_envelope(par, ring, k, s, dt_s, resid):
    """The chamber model envelope of this tick and the six residuals (0 while the window still holds
    ticks from before the envelope had its history). Returns whether the envelope is warm."""
    warm = k >= int(par[_P_DELAY_MAX_TICKS]) + _MOTION_STEPS + 1
    if warm:
        _envelope(par, ring, k, dt_s, resid)
        if k < int(par[_P_DELAY_MAX_TICKS]) + _MOTION_STEPS + int(par[_P_WINDOW_TICKS]):
            for c in range(6):
                resid[c] = 0.0
    else:
        for c in range(6):
            ring[s, _RLO + c] = 0.0
            ring[s, _RHI + c] = 0.0
            resid[c] = 0.0
    return warm


@njit(cache=True, inline="always")
def _check_stuck_sensor(par, iv, fv, ring, k, s, u_v, warm, out):
    """Repeated ADC codes: the long run with the pneumatics changing, the short run the envelope excludes,
    the run next to a sibling chamber that moved (module doc)."""
    code = 0
    for i in range(3):
        moved = u_v[i] != fv[_FPU + i] or ring[s, _RP + 2 * i] != fv[_FPP + 2 * i] \
            or ring[s, _RP + 2 * i + 1] != fv[_FPP + 2 * i + 1]
        fv[_FPU + i] = u_v[i]
        for j in range(2):
            c = 2 * i + j
            v = ring[s, _RP + c]
            if v != fv[_FPP + c]:
                iv[_ISAME + c] = 0
            elif moved:
                iv[_ISAME + c] += 1
            run = iv[_ISAME + c]
            out[_M_PRESSURE_STUCK_RUN] = max(out[_M_PRESSURE_STUCK_RUN], run / par[_P_STUCK_TICKS])
            if run >= par[_P_STUCK_TICKS] and code == 0:
                code = _STUCK
                out[_E_AXIS], out[_E_VALUE], out[_E_LIMIT] = i, run + 1, par[_P_STUCK_TICKS]
                out[_E_CHAMBER] = j
            if warm and run >= 1:
                n = min(run, _STUCK_RUN_MAX)
                slo = 0.0
                shi = 0.0
                for w in range(n):
                    slo += ring[(k - w) % H, _RLO + c]
                    shi += ring[(k - w) % H, _RHI + c]
                gap = max(slo, -shi, 0.0)  # how far "no change" lies outside the envelope of the run
                if run >= par[_P_STUCK_SHORT_TICKS]:
                    out[_M_PRESSURE_STUCK_MODEL] = max(out[_M_PRESSURE_STUCK_MODEL], gap / par[_P_STUCK_GAP_BAR])
                    if gap > par[_P_STUCK_GAP_BAR] and code == 0:
                        code = _STUCK
                        out[_E_AXIS], out[_E_VALUE], out[_E_LIMIT] = i, run + 1, par[_P_STUCK_SHORT_TICKS]
                        out[_E_CHAMBER] = j
            if run >= par[_P_STUCK_SIBLING_TICKS]:
                # the same spool and piston drive both chambers (PLANT.md 1.4): a steady chamber next to
                # one that changed this much over the same ticks is a frozen reading
                n = min(run, _STUCK_RUN_MAX)
                sib = 2 * i + 1 - j
                moved_bar = abs(ring[s, _RP + sib] - ring[(k - n) % H, _RP + sib])
                out[_M_PRESSURE_STUCK_SIBLING] = max(out[_M_PRESSURE_STUCK_SIBLING], moved_bar / par[_P_STUCK_SIBLING_BAR])
                if moved_bar > par[_P_STUCK_SIBLING_BAR] and code == 0:
                    code = _STUCK
                    out[_E_AXIS], out[_E_VALUE], out[_E_LIMIT] = i, run + 1, par[_P_STUCK_SIBLING_TICKS]
                    out[_E_CHAMBER] = j
    for c in range(6):
        fv[_FPP + c] = ring[s, _RP + c]
    return code


@njit(cache=True, inline="always")
def _check_supply_mean(par, fv, ring, k, mean, out):
    """The mean of the six pressures: its fall below the path's start, its drop within a few ticks."""
    fall = fv[_FM0] - mean
    out[_M_SUPPLY_FALL] = fall / par[_P_SUPPLY_FALL_BAR]
    if fall > par[_P_SUPPLY_FALL_BAR]:
        out[_E_AXIS], out[_E_VALUE], out[_E_LIMIT], out[_E_RULE] = -1, mean, fv[_FM0] - par[_P_SUPPLY_FALL_BAR], _MEAN_FALL
        return _SUPPLY
    nd = int(par[_P_SUPPLY_DROP_TICKS])
    if k >= nd:
        drop = ring[(k - nd) % H, _RM] - mean
        out[_M_SUPPLY_DROP] = drop / par[_P_SUPPLY_DROP_BAR]
        if drop > par[_P_SUPPLY_DROP_BAR]:
            out[_E_AXIS], out[_E_VALUE], out[_E_LIMIT], out[_E_RULE] = -1, mean, drop, _MEAN_DROP
            return _SUPPLY
    return 0


@njit(cache=True, inline="always")
def _check_supply_chamber(par, iv, resid, out):
    """A chamber short of its envelope (its sibling not above its own) on consecutive ticks."""
    code = 0
    res = par[_P_SUPPLY_RESIDUAL_BAR]
    for c in range(6):
        sib = c + 1 if c % 2 == 0 else c - 1
        if resid[c] < 0.0 and resid[sib] <= 0.0:
            out[_M_SUPPLY_MODEL] = max(out[_M_SUPPLY_MODEL], -resid[c] / res)
            # confirmed on consecutive ticks: a spool stuck the other way shows the same first tick, until
            # its other chamber leaves its envelope upwards too (the valve rule)
            iv[_ISUP + c] = iv[_ISUP + c] + 1 if -resid[c] > res else 0
            if iv[_ISUP + c] >= par[_P_SUPPLY_MODEL_TICKS] and code == 0:
                code = _SUPPLY
                # the chamber named (axis, and P1/P2 as 0/1 in the limit), the shortfall in bar
                out[_E_AXIS], out[_E_VALUE], out[_E_LIMIT], out[_E_RULE] = c // 2, -resid[c], res, _CHAMBER_MODEL
                out[_E_CHAMBER] = c % 2
        else:
            iv[_ISUP + c] = 0
    return code


@njit(cache=True, inline="always")
def _check_supply_common(par, iv, resid, out):
    """Common mode: one supply feeds all three valves, so a lost supply leaves a chamber short on several
    axes at once, each too little for the per-chamber threshold while the spools swing across centre;
    a stuck spool or a noisy chamber is one axis. Summed over the axes with a short chamber (its sibling
    not above its own), counted only with two or more axes."""
    total = 0.0
    n_ax = 0
    for i in range(3):
        worst = 0.0
        for j in range(2):
            c = 2 * i + j
            if resid[c] < 0.0 and resid[2 * i + 1 - j] <= 0.0 and -resid[c] > worst:
                worst = -resid[c]
        if worst > 0.0:
            total += worst
            n_ax += 1
    if n_ax < 2:
        total = 0.0
    out[_M_SUPPLY_COMMON] = total / par[_P_SUPPLY_COMMON_BAR]
    iv[_ICOM] = iv[_ICOM] + 1 if total > par[_P_SUPPLY_COMMON_BAR] else 0
    if iv[_ICOM] >= par[_P_SUPPLY_COMMON_TICKS]:
        out[_E_AXIS], out[_E_VALUE], out[_E_LIMIT], out[_E_RULE] = -1, total, par[_P_SUPPLY_COMMON_BAR], _COMMON_MODE
        return _SUPPLY
    return 0


@njit(cache=True, inline="always")
def _opening_bounds(par, ring, k, i):
    """Bounds of the two edge pairs' openings of valve i over the commands that can still act (the
    envelope's look-back D, :func:`envelope_delay_ticks`): (pos_lo, pos_hi, neg_lo, neg_hi), pos
    the P->A / B->R pair (s > 0), neg the P->B / A->R pair. Lower bounds take the largest dead band plus
    null offset and the most progressive metering edge (area ~ a^n), upper bounds none (PLANT.md 1.3)."""
    smin = 1e9
    smax = -1e9
    for d in range(int(par[_P_DELAY_MAX_TICKS]) + 1):
        x = par[_P_VALVE_SIGN] * (ring[(k - 1 - d) % H, _RU + i] - par[_P_CENTRE_V]) / par[_P_HALF_SPAN_V]
        smin = min(smin, x)
        smax = max(smax, x)
    band = par[_P_NULL_BAND]
    pos_lo = min(1.0, max(0.0, (smin - band) / (1.0 - band))) ** _EDGE_EXP_MAX
    neg_lo = min(1.0, max(0.0, (-smax - band) / (1.0 - band))) ** _EDGE_EXP_MAX
    pos_hi = min(1.0, max(0.0, smax + band))
    neg_hi = min(1.0, max(0.0, -smin + band))
    return pos_lo, pos_hi, neg_lo, neg_hi


@njit(cache=True, inline="always")
def _chamber_rates(par, p_gauge_bar, vol_lo, vol_hi, dt_s):
    """Full-opening pressure rates of one chamber (Pa per tick), as (fill_lo, fill_hi, vent_lo, vent_hi):
    the slowest a fill / vent can be (isothermal, lowest supply, b 0.2, the largest dead volume, the reading
    biased by offset and noise toward less flow) and the fastest (adiabatic fill, highest supply, b 0.45, the
    smallest volume), PLANT.md 1.1, 1.3, 1.4, 5. Flow gain bounds are applied by the caller."""
    patm, rt, kappa = par[_P_AMBIENT_PA], par[_P_GAS_RT], par[_P_HEAT_RATIO]
    e_p = (par[_P_PRESSURE_OFFSET_BAR] + par[_P_NOISE_K] * par[_P_PRESSURE_NOISE_BAR]) * 1e5
    p = p_gauge_bar * 1e5 + patm
    p_hi = p + e_p
    p_lo = max(p - e_p, patm)
    ps_lo, ps_hi = par[_P_SUPPLY_LO_PA], par[_P_SUPPLY_HI_PA]
    cr = par[_P_SONIC_CONDUCTANCE] * RHO0_KG_M3 * dt_s
    fill_lo = rt * cr * ps_lo * flow_function(p_hi / ps_lo, _B_LO) / vol_hi
    fill_hi = kappa * rt * cr * ps_hi * flow_function(p_lo / ps_hi, _B_HI) / vol_lo
    vent_lo = rt * cr * p_lo * flow_function(patm / p_lo, _B_LO) / vol_hi
    vent_hi = kappa * rt * cr * p_hi * flow_function(patm / p_hi, _B_HI) / vol_lo
    return fill_lo, fill_hi, vent_lo, vent_hi


@njit(cache=True, inline="always")
def _stuck_force_rate(par, ring, k, s, i, dt_s):
    """The interval of the change of A (p_A - p_B) over this tick (N) that a piston of axis i held still
    can show: the mass flows alone (a stuck piston changes no volume), every uncertain term bounded
    (docs/security.md, "Frozen encoder", the mass balance)."""
    area, stroke = par[_P_PISTON_AREA_M2], par[_P_STROKE_M]
    y_m = min(max(ring[s, _RY + i] * 1e-3, 0.0), stroke)
    va = par[_P_DEAD_VOLUME_A_M3]
    vb = par[_P_DEAD_VOLUME_B_M3]
    fa_lo, fa_hi, va_lo, va_hi = _chamber_rates(par, ring[s, _RP + 2 * i], (1.0 - _V0_TOL) * va + area * y_m,
                                                (1.0 + _V0_TOL) * va + area * y_m, dt_s)
    fb_lo, fb_hi, vb_lo, vb_hi = _chamber_rates(par, ring[s, _RP + 2 * i + 1],
                                                (1.0 - _V0_TOL) * vb + area * (stroke - y_m),
                                                (1.0 + _V0_TOL) * vb + area * (stroke - y_m), dt_s)
    pos_lo, pos_hi, neg_lo, neg_hi = _opening_bounds(par, ring, k, i)
    # laminar leaks, each at most _EDGE_LEAK of its edge's full-open flow (PLANT.md 1.3: 1-3 % per edge):
    # A->R, P->B and A->B lower the force, P->A, B->R and B->A raise it, whatever the spool does
    leak_down = _EDGE_LEAK * (2.0 * va_hi + fb_hi)
    leak_up = _EDGE_LEAK * (fa_hi + 2.0 * vb_hi)
    g_lo = par[_P_FLOW_GAIN_LO]
    # s > 0 fills A and vents B (force to +y), s < 0 the other way; both pairs may act within the window
    lo = g_lo * pos_lo * (fa_lo + vb_lo) - _FROZEN_GAIN_HI * neg_hi * (va_hi + fb_hi) - leak_down
    hi = _FROZEN_GAIN_HI * pos_hi * (fa_hi + vb_hi) - g_lo * neg_lo * (va_lo + fb_lo) + leak_up
    return area * lo, area * hi


@njit(cache=True, inline="always")
def _mass_balance(par, ring, k, i, code, out):
    """The mass-balance rule of the frozen encoder on axis i (docs/security.md, "Frozen encoder"): the
    measured change of A (p_A - p_B) over the window against what a stuck piston's valve flows allow."""
    area_n_per_bar = par[_P_PISTON_AREA_M2] * 1e5
    w_n, m_n = _MASS_WINDOW_TICKS, _MASS_AVERAGE_TICKS
    df = 0.0
    slo = 0.0
    shi = 0.0
    dpa = 0.0
    dpb = 0.0
    for j in range(m_n):
        t1 = (k - j) % H
        t0 = (k - j - w_n) % H
        da = ring[t1, _RP + 2 * i] - ring[t0, _RP + 2 * i]
        db = ring[t1, _RP + 2 * i + 1] - ring[t0, _RP + 2 * i + 1]
        df += area_n_per_bar * (da - db)
        dpa += abs(da)
        dpb += abs(db)
        for t in range(w_n):
            slo += ring[(k - j - t) % H, _RFL + i]
            shi += ring[(k - j - t) % H, _RFH + i]
    df /= m_n
    slo /= m_n
    shi /= m_n
    # two means of M readings of two chambers, and each sensor's gain error on its own change
    e_n = area_n_per_bar * (2.0 * par[_P_NOISE_K] * par[_P_PRESSURE_NOISE_BAR] / math.sqrt(m_n)
                            + par[_P_PRESSURE_GAIN_ERROR] * (dpa + dpb) / m_n)
    short = slo - df   # > 0: less force built than a stuck piston's valve flows must build
    over = df - shi    # > 0: more than they can
    worst = max(short, over)
    out[_M_FROZEN_MASS] = max(out[_M_FROZEN_MASS], worst / e_n)
    if worst > e_n and code == 0:
        code = _FROZEN
        lim = slo - e_n if short >= over else shi + e_n
        out[_E_AXIS], out[_E_VALUE], out[_E_LIMIT], out[_E_RULE] = i, df, lim, _MASS_BALANCE
    return code


@njit(cache=True, inline="always")
def _check_frozen_encoder(par, iv, fv, ring, k, s, counts, dt_s, out):
    """A frozen encoder on a piston that moves, told apart from a piston held by static friction
    (docs/security.md, "Frozen encoder"): while the count stands still, a stuck piston (1) has the friction
    to hold its force, |A (p_A - p_B)| <= F_S,max + |G| + e_F, and (2) changes no chamber volume, so its
    force changes by what the mass flows alone allow. Either violated: the piston moves."""
    code = 0
    area_n_per_bar = par[_P_PISTON_AREA_M2] * 1e5
    nf = int(par[_P_FROZEN_WINDOW_TICKS])
    sig = par[_P_PRESSURE_NOISE_BAR]
    kk = par[_P_NOISE_K]
    for i in range(3):
        if counts[i] != iv[_IC + i]:
            iv[_IST + i] = 0
            fv[_FSS + i] = 0.0
            iv[_IC + i] = counts[i]
            continue
        iv[_IST + i] += 1
        fv[_FSS + i] += dt_s
        r = iv[_IST + i]
        # (1) force balance over the last nf ticks of the run (noise averaged over them)
        if r >= nf:
            dp = 0.0
            for w in range(nf):
                dp += ring[(k - w) % H, _RP + 2 * i] - ring[(k - w) % H, _RP + 2 * i + 1]
            dp /= nf
            bound = (par[_P_FROZEN_BREAKAWAY_A_N + i] + par[_P_FROZEN_GRAVITY_N] + par[_P_FROZEN_COUPLING_N]
                     + area_n_per_bar * (2.0 * par[_P_PRESSURE_OFFSET_BAR] + par[_P_PRESSURE_GAIN_ERROR] * abs(dp)
                                         + kk * sig * math.sqrt(2.0 / nf)))
            imb = abs(area_n_per_bar * dp)
            out[_M_FROZEN_FORCE] = max(out[_M_FROZEN_FORCE], imb / bound)
            if imb > bound and code == 0:
                code = _FROZEN
                out[_E_AXIS], out[_E_VALUE], out[_E_LIMIT], out[_E_RULE] = i, imb, bound, _FORCE_BALANCE
        # (2) mass balance over a sliding window of the run: the change between the means of the last M
        # readings and of the M readings W ticks before, against the mean of the stuck-piston intervals
        # summed over each reading pair's W ticks
        if r > _FROZEN_SETTLE_TICKS:
            dlo, dhi = _stuck_force_rate(par, ring, k, s, i, dt_s)
            ring[s, _RFL + i] = dlo
            ring[s, _RFH + i] = dhi
        if r >= _FROZEN_SETTLE_TICKS + _MASS_WINDOW_TICKS + _MASS_AVERAGE_TICKS:
            code = _mass_balance(par, ring, k, i, code, out)
    return code


@njit(cache=True, inline="always")
def _check_valve_model(par, resid, out):
    """Stuck spool: both chambers of one axis off their envelopes the opposite ways."""
    code = 0
    res = par[_P_VALVE_RESIDUAL_BAR]
    for i in range(3):
        ra = resid[2 * i]
        rb = resid[2 * i + 1]
        if ra * rb < 0.0:
            r = min(abs(ra), abs(rb))
            out[_M_VALVE_MODEL] = max(out[_M_VALVE_MODEL], r / res)
            if r > res and code == 0:
                code = _VALVE
                out[_E_AXIS], out[_E_VALUE], out[_E_LIMIT], out[_E_RULE] = i, r, res, _CHAMBER_MODEL
    return code


@njit(cache=True, inline="always")
def _check_valve_saturated(par, iv, fv, ring, k, s, u_v, out):
    """The backstop: a command saturated one way long enough for the spool and the line to have delivered
    it, the piston not moving that way, and the axis's pressure force along the push fell (docs/
    security-derivations.md, "Valve stuck"): a spool open toward the push fills that side's chamber from the
    supply and vents the other, and a piston not moving that way does not grow the filled chamber, so the
    force cannot fall except by noise and a supply that droops below the filled chamber."""
    code = 0
    c_v = par[_P_CENTRE_V]
    n = int(par[_P_VALVE_CHECK_TICKS])
    need = n + int(par[_P_VALVE_FORCE_DELAY_TICKS])
    for i in range(3):
        off = u_v[i] - c_v
        if off > par[_P_VALVE_SATURATED_V] or off < -par[_P_VALVE_SATURATED_V]:
            sg = par[_P_VALVE_SIGN] if off > 0.0 else -par[_P_VALVE_SIGN]
            if sg == fv[_FSG + i]:
                iv[_ISAT + i] += 1
            else:
                fv[_FSG + i] = sg
                iv[_ISAT + i] = 1
        else:
            iv[_ISAT + i] = 0
            fv[_FSG + i] = 0.0
        if iv[_ISAT + i] < need or k < need:
            continue
        sg = fv[_FSG + i]  # +1: the push is to +y, filling chamber A (the envelope's opening > 0)
        # the window: from the first tick every acting command was this one's, as far back as the ring holds
        w = min(iv[_ISAT + i] - int(par[_P_VALVE_FORCE_DELAY_TICKS]), H - _FORCE_LAG_TICKS - 2)
        along = False
        for d in range(w + _FORCE_LAG_TICKS):  # the sensor lags the encoder: the volumes just before count too
            if sg * (ring[(k - d) % H, _RY + i] - ring[(k - d - 1) % H, _RY + i]) > 0.0:
                along = True
        if along:
            continue
        t0 = (k - w) % H
        f_then = sg * (ring[t0, _RP + 2 * i] - ring[t0, _RP + 2 * i + 1])
        f_now = sg * (ring[s, _RP + 2 * i] - ring[s, _RP + 2 * i + 1])
        filled = ring[t0, _RP + 2 * i] if sg > 0.0 else ring[t0, _RP + 2 * i + 1]
        droop = max(0.0, (filled * 1e5 + par[_P_AMBIENT_PA] - par[_P_SUPPLY_LO_PA]) * 1e-5)
        limit = par[_P_VALVE_FORCE_BAR] + droop
        fall = f_then - f_now
        out[_M_VALVE_FORCE] = max(out[_M_VALVE_FORCE], fall / limit)
        if fall > limit and code == 0:
            code = _VALVE
            out[_E_AXIS], out[_E_VALUE], out[_E_LIMIT], out[_E_RULE] = i, fall, limit, _SATURATED
    return code


@njit(cache=True)
def _tick(par, iv, fv, ring, counts, p_bar, u_v, y_mm, q_ref_mm, qd_ref_mm_s, dt_s, out):
    """One tick of every check, in order; the first that trips ends the tick. Returns a Fault code
    (0 = fine); out[:_E_N] the evidence of a trip, out[_E_N:] the margins (statistic / threshold) of
    this tick (checks after the tripping one leave theirs 0)."""
    for m in range(_NM):
        out[_E_N + m] = 0.0
    out[_E_RULE] = 0.0
    out[_E_CHAMBER] = -1.0
    k = iv[_IK]
    s = k % H
    mean = _record(par, iv, fv, ring, k, counts, p_bar, u_v, y_mm, q_ref_mm)
    iv[_IK] = k + 1
    if k == 0:
        return 0
    code = _check_open_circuit(par, ring, s, out)
    if code:
        return code
    resid = fv[_FRS:_FRS + 6]
    warm = _update_envelope(par, ring, k, s, dt_s, resid)
    code = _check_stuck_sensor(par, iv, fv, ring, k, s, u_v, warm, out)
    if code:
        return code
    code = _check_supply_mean(par, fv, ring, k, mean, out)
    if code:
        return code
    code = _check_supply_chamber(par, iv, resid, out)
    if code:
        return code
    code = _check_supply_common(par, iv, resid, out)
    if code:
        return code
    code = _check_frozen_encoder(par, iv, fv, ring, k, s, counts, dt_s, out)
    if code:
        return code
    code = _check_valve_model(par, resid, out)
    if code:
        return code
    return _check_valve_saturated(par, iv, fv, ring, k, s, u_v, out)


@njit(cache=True)
def _check(par, iv, fv, ring, counts, p_bar, u_v, y_mm, q_ref_mm, qd_ref_mm_s, dt_s, out, worst):
    """:func:`_tick`, and the running worst of each margin into ``worst``."""
    code = _tick(par, iv, fv, ring, counts, p_bar, u_v, y_mm, q_ref_mm, qd_ref_mm_s, dt_s, out)
    for m in range(_NM):
        if out[_E_N + m] > worst[m]:
            worst[m] = out[_E_N + m]
    return code


class Plausibility:
    def __init__(self, cfg):
        d, pn, val, cyl = cfg.safety, cfg.pneumatics, cfg.valves, cfg.cylinders
        par = np.zeros(_PAR_N)
        par[_P_HEAT_RATIO] = pn.heat_ratio
        par[_P_GAS_RT] = pn.gas_constant_j_per_kg_k * pn.air_temperature_k
        par[_P_SUPPLY_LO_PA] = (pn.supply_bar_abs + _SUPPLY_LO_BAR) * 1e5
        par[_P_SUPPLY_HI_PA] = (pn.supply_bar_abs + _SUPPLY_HI_BAR) * 1e5
        par[_P_AMBIENT_PA] = pn.ambient_bar_abs * 1e5
        par[_P_SONIC_CONDUCTANCE] = val.sonic_conductance_m3_per_s_pa
        par[_P_CRITICAL_RATIO] = val.critical_pressure_ratio
        par[_P_PISTON_AREA_M2] = piston_area_m2(cfg)
        par[_P_DEAD_VOLUME_A_M3] = cyl.dead_volume_a_cm3 * 1e-6
        par[_P_DEAD_VOLUME_B_M3] = cyl.dead_volume_b_cm3 * 1e-6
        par[_P_STROKE_M] = cyl.stroke_mm * 1e-3
        par[_P_CENTRE_V] = val.centre_v
        par[_P_HALF_SPAN_V] = 0.5 * (val.max_v - val.min_v)
        # which way a command above centre pushes: filling chamber A (upper) drives the piston to +y
        par[_P_VALVE_SIGN] = valve_sign(cfg)
        for name, key in PARAMETERS:
            if key is not None:
                par[globals()["_P_" + name]] = getattr(d, key)
        par[_P_PRESSURE_NOISE_BAR] = d.pressure_noise_bar
        par[_P_VALVE_RESIDUAL_BAR], par[_P_SUPPLY_RESIDUAL_BAR], par[_P_SUPPLY_COMMON_BAR] = noise_thresholds_bar(
            d.pressure_noise_bar, d.noise_k)
        par[_P_FROZEN_BREAKAWAY_A_N:_P_FROZEN_BREAKAWAY_A_N + 3] = d.frozen_breakaway_n
        par[_P_VALVE_FORCE_BAR] = valve_force_bar(d.pressure_noise_bar, d.noise_k)
        par[_P_VALVE_FORCE_DELAY_TICKS] = valve_force_delay_ticks(cfg)
        par[_P_DELAY_MAX_TICKS] = envelope_delay_ticks(cfg)
        # a repeated code is a stuck sensor only past the run the quietest live sensor shows by chance
        from pneu.hal.calibration import ADC_CODES
        self.chance_repeat_ticks = chance_repeat_ticks(d.pressure_noise_min_bar,
                                                       cfg.sensors.pressure_full_scale_bar / ADC_CODES, d.noise_k)
        par[_P_STUCK_TICKS] = max(par[_P_STUCK_TICKS], self.chance_repeat_ticks)
        par[_P_STUCK_SIBLING_TICKS] = max(par[_P_STUCK_SIBLING_TICKS], self.chance_repeat_ticks)
        longest = max(int(par[_P_DELAY_MAX_TICKS]) + _MOTION_STEPS + 1 + int(par[_P_WINDOW_TICKS]), int(par[_P_SUPPLY_DROP_TICKS]) + 1,
                      int(par[_P_VALVE_CHECK_TICKS]) + _FORCE_LAG_TICKS + 2, int(par[_P_FROZEN_WINDOW_TICKS]) + 1)
        if longest > H:
            raise ValueError(f"daemon plausibility windows need {longest} ticks of history; the ring holds {H}")
        self.par = par
        self.iv = np.zeros(_INT_N, dtype=np.int64)
        self.fv = np.zeros(_FLT_N)
        self.ring = np.zeros((H, _RCOLS))
        self.out = np.zeros(_E_N + _NM)
        self.margins = self.out[_E_N:]  # a view: each check's statistic / threshold after the last tick
        # the worst of each since it was last zeroed (the loop points this into the status block and
        # zeroes it when a path starts)
        self.worst = np.zeros(_NM)
        self.have_prev = False
        self.axis, self.value, self.limit, self.rule, self.chamber = -1, 0.0, 0.0, 0, -1

    def reset(self) -> None:
        """Forget the history (after homing, enable, reset): the next tick starts fresh."""
        self.have_prev = False
        self.iv[_IK] = 0

    def check(self, fb, u_prev_v, y_mm, q_ref_mm, qd_ref_mm_s, dt_s: float) -> int:
        """One tick of every check. ``u_prev_v`` is the command that acted during the last period."""
        self.have_prev = True
        code = _check(self.par, self.iv, self.fv, self.ring, fb.counts, fb.pressures_bar, u_prev_v, y_mm,
                      q_ref_mm, qd_ref_mm_s, float(dt_s), self.out, self.worst)
        if code:
            o = self.out
            self.axis, self.value, self.limit = int(o[_E_AXIS]), float(o[_E_VALUE]), float(o[_E_LIMIT])
            self.rule, self.chamber = int(o[_E_RULE]), int(o[_E_CHAMBER])
        return int(code)
