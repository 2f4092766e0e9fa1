"""The saturated-command backstop of pneu.rt.plausibility (docs/security-derivations.md, "Valve stuck"):
a spool open toward the push fills that side's chamber from the supply and vents the other, and a piston
that does not move that way does not grow the filled chamber, so the pressure difference along the push
cannot fall beyond the noise and what a drooping supply takes back from the filled chamber.

The checker is fed chamber pressures integrated here from PLANT.md 1.4's chamber equation with the ISO
6358 flow of PLANT.md 1.1 (isothermal, flow either way through an edge, written out below, not the
checker's code). The envelope's own thresholds are lifted in these tests, and the count
moves every tick (the frozen encoder's rules read the count, this one the position), so the backstop is the rule
under test (the envelope names a stuck spool first on a rig whose flows its model bounds; the backstop
uses only the flows' signs).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pneu.hal.base import Feedback
from pneu.rt import plausibility
from pneu.rt.plausibility import Plausibility, envelope_delay_ticks, valve_force_bar, valve_force_delay_ticks
from pneu.rt.states import MARGIN_NAMES, Fault, FaultRule, fault_message
from test_plausibility_frozen import _ellipse as _psi  # the ISO 6358 flow function (PLANT.md 1.1), written once

DT_S = 1e-3
Y_MM = 250.0


def _edge(c_kg, p1, p2, b):
    """Mass flow from p1 to p2 through an open edge (negative when p2 > p1)."""
    if p1 >= p2:
        return c_kg * p1 * _psi(p2 / p1, b)
    return -c_kg * p2 * _psi(p1 / p2, b)


class Axis0:
    """Axis A's chambers with the spool open ``opening`` (+1: P->A and B->R, the +y push; -1 the other
    way round), the piston at ``v_m_s``, the supply at ``supply_bar_abs(tick)``."""

    def __init__(self, cfg, opening, v_m_s, p_a_bar, p_b_bar, supply_bar_abs=None):
        pn, cyl = cfg.pneumatics, cfg.cylinders
        self.area = math.pi * (cyl.bore_mm * 1e-3) ** 2 / 4.0
        self.v0a, self.v0b, self.stroke = cyl.dead_volume_a_cm3 * 1e-6, cyl.dead_volume_b_cm3 * 1e-6, cyl.stroke_mm * 1e-3
        self.rt = pn.gas_constant_j_per_kg_k * pn.air_temperature_k
        self.patm = pn.ambient_bar_abs * 1e5
        self.supply = supply_bar_abs or (lambda k: pn.supply_bar_abs)
        self.c = cfg.valves.sonic_conductance_m3_per_s_pa * 1.185 * abs(opening)
        self.sign = 1.0 if opening > 0 else -1.0
        self.b = cfg.valves.critical_pressure_ratio
        self.pa = p_a_bar * 1e5 + self.patm
        self.pb = p_b_bar * 1e5 + self.patm
        self.y = Y_MM * 1e-3
        self.v = v_m_s
        self.k = 0

    def step(self):
        ps = self.supply(self.k) * 1e5
        self.k += 1
        n_sub = 10
        h = DT_S / n_sub
        for _ in range(n_sub):
            va = self.v0a + self.area * self.y
            vb = self.v0b + self.area * (self.stroke - self.y)
            if self.sign > 0:   # P -> A, B -> R
                m_a = _edge(self.c, ps, self.pa, self.b)
                m_b = -_edge(self.c, self.pb, self.patm, self.b)
            else:               # A -> R, P -> B
                m_a = -_edge(self.c, self.pa, self.patm, self.b)
                m_b = _edge(self.c, ps, self.pb, self.b)
            self.pa += h * (self.rt * m_a - self.pa * self.area * self.v) / va
            self.pb += h * (self.rt * m_b + self.pb * self.area * self.v) / vb
            self.y += h * self.v


def _checker(cfg):
    p = Plausibility(cfg)
    # the envelope's and the supply's rules out of the way: the backstop is under test
    for name in ("VALVE_RESIDUAL_BAR", "SUPPLY_RESIDUAL_BAR", "SUPPLY_COMMON_BAR", "SUPPLY_FALL_BAR",
                 "SUPPLY_DROP_BAR", "STUCK_GAP_BAR"):
        p.par[getattr(plausibility, "_P_" + name)] = 1e9
    # a chamber vented to ambient reads 0 bar gauge, noise-free here
    p.par[plausibility._P_OPEN_BAR] = -1.0
    for name in ("STUCK_TICKS", "STUCK_SHORT_TICKS", "STUCK_SIBLING_TICKS"):
        p.par[getattr(plausibility, "_P_" + name)] = 1e9
    return p


def _feed(cfg, axis, ticks, p_a_bar, p_b_bar):
    """Valves at centre for 30 ticks, then axis A's command saturated toward +y while ``axis``
    integrates. Returns the checker and the tick of the trip (None)."""
    p = _checker(cfg)
    fb = Feedback()
    fb.counts[:] = (1000, 2000, 3000)
    fb.pistons_mm[:] = Y_MM
    fb.pressures_bar[:] = ((p_a_bar, p_b_bar), (3.0, 3.0), (3.0, 3.0))
    u = np.full(3, cfg.valves.centre_v)
    zeros = np.zeros(3)
    for _ in range(30):
        fb.counts[:] += 1
        assert p.check(fb, u, fb.pistons_mm, fb.pistons_mm, zeros, DT_S) == 0
    u[0] = cfg.valves.max_v if plausibility.valve_sign(cfg) > 0 else cfg.valves.min_v
    for k in range(ticks):
        axis.step()
        fb.pressures_bar[0] = ((axis.pa - axis.patm) * 1e-5, (axis.pb - axis.patm) * 1e-5)
        fb.pistons_mm[0] = axis.y * 1e3
        fb.counts[:] += 1
        code = p.check(fb, u, fb.pistons_mm, fb.pistons_mm, zeros, DT_S)
        if code:
            assert code == Fault.VALVE_STUCK and p.rule == FaultRule.SATURATED_COMMAND
            return p, k
    return p, None


def test_the_backstop_waits_for_the_line_spool_and_sensor_and_its_threshold_is_four_readings_noise(cfg):
    # ZOH 0.5 + tick 1 + line 5 + spool 2 % settling 4 / (0.7 x 2 pi 100 Hz) = 9.09 + sensor 5 x 1 ms
    assert valve_force_delay_ticks(cfg) == 21
    assert valve_force_delay_ticks(cfg.with_overrides({"valves": {"line_delay_max_s": 0.0}})) == 16
    # the envelope's look-back: the same settling plus one sensor time constant (the reading lags the chamber)
    assert envelope_delay_ticks(cfg) == 17
    assert envelope_delay_ticks(cfg.with_overrides({"valves": {"line_delay_max_s": 0.003}})) == 15
    assert envelope_delay_ticks(cfg.with_overrides({"valves": {"line_delay_max_s": 0.0}})) == 12
    assert Plausibility(cfg).par[plausibility._P_DELAY_MAX_TICKS] == 17
    # the frozen encoder's mass balance bounds the opening over the same commands (_opening_bounds reads D)
    no_line = cfg.with_overrides({"valves": {"line_delay_max_s": 0.0, "line_delay_min_s": 0.0}})
    assert Plausibility(no_line).par[plausibility._P_DELAY_MAX_TICKS] == 12
    # two differences of two readings: 2 sigma_p, at k = 7 and the unidentified sensor's 0.0225 bar
    assert valve_force_bar(0.0225, 7.0) == pytest.approx(0.315)
    assert valve_force_bar(0.0075, 7.0) == pytest.approx(0.105)


@pytest.mark.parametrize("p_a_bar,p_b_bar,v_m_s", [(1.0, 4.0, 0.0), (4.0, 1.0, 0.0), (3.0, 3.0, -0.2)])
def test_an_open_spool_never_trips_it(cfg, p_a_bar, p_b_bar, v_m_s):
    """Fault-free: the spool follows the command; held, or pushed back against the push (the piston
    compressing the filled chamber), the force along the push only rises."""
    axis = Axis0(cfg, +1.0, v_m_s, p_a_bar, p_b_bar)
    p, tick = _feed(cfg, axis, 200, p_a_bar, p_b_bar)
    assert tick is None
    assert p.worst[MARGIN_NAMES.index("valve_force")] <= 0.0


def test_a_drooping_supply_taking_back_from_a_full_chamber_is_allowed_for(cfg):
    """The filled chamber sits near the supply and the supply droops 0.6 bar (the envelope's lowest
    supply): the chamber flows back into the line and the force along the push falls by more than the
    noise threshold alone (0.315 bar), but no more than the droop allowance."""
    ps = cfg.pneumatics.supply_bar_abs
    droop = lambda k: ps - min(0.6, 0.6 * k / 40.0)  # noqa: E731
    axis = Axis0(cfg, +1.0, 0.0, ps - 1.013 - 0.02, 0.0, supply_bar_abs=droop)
    p, tick = _feed(cfg, axis, 200, ps - 1.013 - 0.02, 0.0)
    drop = (ps - 1.013 - 0.02) - (axis.pa - axis.patm) * 1e-5
    assert drop > valve_force_bar(cfg.safety.pressure_noise_bar, cfg.safety.noise_k)
    assert tick is None
    assert 0.0 < p.worst[MARGIN_NAMES.index("valve_force")] < 1.0


def test_a_piston_running_along_the_push_is_not_judged(cfg):
    """A piston moving fast along the push grows the filled chamber faster than the supply fills it: the
    force may fall without a fault, so the rule leaves the axis alone."""
    axis = Axis0(cfg, +1.0, 1.5, 3.0, 3.0)
    p, tick = _feed(cfg, axis, 150, 3.0, 3.0)
    assert (axis.pa - axis.patm) * 1e-5 < 3.0   # the filled chamber did lose pressure
    assert tick is None


@pytest.mark.parametrize("v_m_s", [0.0, -0.3])
def test_a_spool_stuck_the_other_way_trips_it_after_the_delay_and_names_the_rule(cfg, v_m_s):
    """The spool stuck open toward -y while the command saturates toward +y: A vents, B fills, the
    piston held or driven back. Tripped once the command has lasted the delay plus the window."""
    axis = Axis0(cfg, -1.0, v_m_s, 3.0, 3.0)
    p, tick = _feed(cfg, axis, 200, 3.0, 3.0)
    # first judged once the command has lasted the delay plus valve_check_ticks; then as soon as the fall
    # since the delay passes 2 k sigma_p (here ~0.03 bar/ms at mid-stroke: ~10 ticks, slower pushed back)
    need = valve_force_delay_ticks(cfg) + cfg.safety.valve_check_ticks
    assert tick is not None and need - 1 <= tick <= valve_force_delay_ticks(cfg) + 20
    assert p.axis == 0 and p.value > p.limit >= valve_force_bar(cfg.safety.pressure_noise_bar, cfg.safety.noise_k)
    m = fault_message(Fault.VALVE_STUCK, p.axis, p.value, p.limit, FaultRule(p.rule))
    assert "axis A" in m and "saturated command" in m and "bar" in m and " mm" not in m
