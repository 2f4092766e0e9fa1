"""The frozen-encoder rule of pneu.rt.plausibility (docs/security.md, "Frozen encoder"): a count that
stands still is a piston held by static friction, or a frozen encoder on a piston that moves. A held
piston (1) has the friction to hold its force and (2) changes no chamber volume, so its chamber pressures
change by the valve flows alone. These tests feed the checker chamber pressures integrated here from the
chamber equations of PLANT.md 1.4 with the ISO 6358 flow of PLANT.md 1.1 (isothermal, written out below,
not the checker's code): a held piston whose valve fills one chamber and vents the other, and the same
valve on a piston that moves, whose growing and shrinking volumes take up the flow.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pneu.hal.base import Feedback
from pneu.rt import plausibility
from pneu.rt.plausibility import Plausibility
from pneu.rt.states import MARGIN_NAMES, Fault, FaultRule, fault_message

DT_S = 1e-3
Y_MM = 250.0  # mid-stroke: the largest chamber volumes, the slowest pressure change per unit flow


def _ellipse(r, b):
    """ISO 6358 flow function (PLANT.md 1.1)."""
    if r >= 1.0:
        return 0.0
    if r <= b:
        return 1.0
    return math.sqrt(1.0 - ((r - b) / (1.0 - b)) ** 2)


class Axis0:
    """Axis A's two chambers, integrated per tick: spool fully open towards +y (P->A, B->R) with flow
    gain ``gain`` on the config's conductance, the piston moving at ``v_m_s`` (0: held)."""

    def __init__(self, cfg, gain, v_m_s, p_a_bar=2.0, p_b_bar=3.5):
        pn, cyl = cfg.pneumatics, cfg.cylinders
        self.area = math.pi * (cyl.bore_mm * 1e-3) ** 2 / 4.0
        self.v0a, self.v0b, self.stroke = cyl.dead_volume_a_cm3 * 1e-6, cyl.dead_volume_b_cm3 * 1e-6, cyl.stroke_mm * 1e-3
        self.rt = pn.gas_constant_j_per_kg_k * pn.air_temperature_k
        self.ps, self.patm = pn.supply_bar_abs * 1e5, pn.ambient_bar_abs * 1e5
        self.cr = cfg.valves.sonic_conductance_m3_per_s_pa * 1.185 * gain
        self.b = cfg.valves.critical_pressure_ratio
        self.pa = p_a_bar * 1e5 + self.patm
        self.pb = p_b_bar * 1e5 + self.patm
        self.y = Y_MM * 1e-3
        self.v = v_m_s

    def step(self):
        n_sub = 10
        h = DT_S / n_sub
        for _ in range(n_sub):
            va = self.v0a + self.area * self.y
            vb = self.v0b + self.area * (self.stroke - self.y)
            m_in = self.cr * self.ps * _ellipse(self.pa / self.ps, self.b)
            m_out = self.cr * self.pb * _ellipse(self.patm / self.pb, self.b)
            self.pa += h * (self.rt * m_in - self.pa * self.area * self.v) / va
            self.pb += h * (-self.rt * m_out + self.pb * self.area * self.v) / vb
            self.y += h * self.v

    @property
    def force_n(self):
        return self.area * (self.pa - self.pb)


def _feed(cfg, axis, ticks, counting_ticks=40):
    """Run the checker: ``counting_ticks`` with the encoder counting and the valves at centre, then the
    count of axis A frozen and its valve saturated towards +y while ``axis`` integrates. Returns the
    checker, the tick of the trip (None) and the force at each tick."""
    p = Plausibility(cfg)
    fb = Feedback()
    fb.counts[:] = (1000, 2000, 3000)
    fb.pistons_mm[:] = Y_MM
    fb.pressures_bar[:] = ((2.0, 3.5), (3.0, 3.0), (3.0, 3.0))
    centre = cfg.valves.centre_v
    u = np.full(3, centre)
    zeros = np.zeros(3)
    for _ in range(counting_ticks):   # a healthy, slowly counting encoder: no frozen rule reads it
        fb.counts[:] += 1
        fb.pistons_mm[:] += 1e-3
        assert p.check(fb, u, fb.pistons_mm, fb.pistons_mm, zeros, DT_S) == 0
    u[0] = cfg.valves.max_v if plausibility.valve_sign(cfg) > 0 else cfg.valves.min_v
    forces = []
    for k in range(ticks):
        axis.step()
        fb.pressures_bar[0] = ((axis.pa - axis.patm) * 1e-5, (axis.pb - axis.patm) * 1e-5)
        forces.append(axis.force_n)
        if p.check(fb, u, fb.pistons_mm, fb.pistons_mm, zeros, DT_S):
            return p, k, forces
    return p, None, forces


def _force_bound(cfg, dp_bar):
    """The force-balance bound of docs/security.md restated: F_S,max + |G|max + coupling + A (2 e_off +
    e_gain |dp| + k sigma_p sqrt(2 / n))."""
    s = cfg.safety
    a = math.pi * (cfg.cylinders.bore_mm * 1e-3) ** 2 / 4.0 * 1e5
    return (s.frozen_breakaway_n[0] + s.frozen_gravity_n + s.frozen_coupling_n
            + a * (2 * s.pressure_offset_bar + s.pressure_gain_error * abs(dp_bar)
                   + s.noise_k * s.pressure_noise_bar * math.sqrt(2.0 / s.frozen_window_ticks)))


@pytest.mark.parametrize("gain", [1.0, 0.65])
def test_a_held_piston_whose_valve_swings_its_force_from_one_breakaway_to_the_other_is_not_tripped(cfg, gain):
    """Held at 74 N one way, the valve saturated the other way: the held piston's chambers fill and vent
    by the flows alone until its force reaches 80 N the other way (the largest breakaway an unidentified
    rig may have). No trip, at the nominal flow and at a flow near the bound's least (0.6 of the config's
    conductance), and the mass-balance statistic stays below its threshold."""
    axis = Axis0(cfg, gain, 0.0)
    assert axis.force_n == pytest.approx(-73.6, abs=0.1)
    ticks = 0
    probe = Axis0(cfg, gain, 0.0)
    while probe.force_n < 80.0:
        probe.step()
        ticks += 1
    assert 80 < ticks < 400                                   # ~0.1-0.3 s of a saturated valve
    p, trip, forces = _feed(cfg, axis, ticks)
    assert trip is None, (trip, p.rule, p.value, p.limit)
    assert forces[-1] >= 80.0
    m = p.worst[MARGIN_NAMES.index("frozen_mass")]
    assert m < 1.0, m
    # the force balance read 80 N against a bound of ~127 N
    assert p.worst[MARGIN_NAMES.index("frozen_force")] == pytest.approx(80.0 / _force_bound(cfg, 80.0 / 49.087), abs=0.03)


def test_a_frozen_count_on_a_piston_that_moves_at_0_8_m_s_trips_the_mass_balance(cfg):
    """The same valve on a piston moving at 0.8 m/s: the volume change takes up most of the flow, so the
    force builds at a fraction of a held piston's rate. The mass balance trips once its window (settle 2 +
    W 24 + M 8 ticks of the frozen count) has seen it, with the measured change and the least a held
    piston must show as the evidence; the held piston of the same start shows more by then. On an
    unidentified rig's bounds (flow 0.6-1.7 of the config's, sigma_p 0.0225 bar) this is the floor: at 0.6
    m/s the statistic reaches 0.45 of its threshold here, at 0.7 m/s it trips after 83 ticks
    (docs/security.md, "Frozen encoder")."""
    held = Axis0(cfg, 0.65, 0.0)
    p, trip, forces = _feed(cfg, Axis0(cfg, 1.0, 0.8), 200)
    assert trip is not None
    first = plausibility._FROZEN_SETTLE_TICKS + plausibility._MASS_WINDOW_TICKS + plausibility._MASS_AVERAGE_TICKS
    assert first - 1 <= trip <= first + 15, trip
    assert p.axis == 0 and p.rule == FaultRule.MASS_BALANCE
    assert p.value < p.limit                                   # built less force than a held piston must
    for _ in range(trip + 1):
        held.step()
    assert held.force_n - (-73.6) > forces[trip] - (-73.6) + 10.0   # the held piston is >10 N further
    msg = fault_message(Fault.ENCODER_FROZEN, p.axis, p.value, p.limit, p.rule)
    assert "chamber volumes changed" in msg and f"{p.value:+.1f} N" in msg


def test_a_force_no_friction_can_hold_trips_the_force_balance_on_the_windows_last_tick(cfg):
    """Pressures standing at a force above the bound: the count may stand still only while friction
    holds, so the rule trips on the frozen_window_ticks-th tick of the frozen count."""
    dp = 3.0  # bar: 147 N
    bound = _force_bound(cfg, dp)
    assert 120.0 < bound < 135.0, bound
    p = Plausibility(cfg)
    fb = Feedback()
    fb.counts[:] = (1000, 2000, 3000)
    fb.pistons_mm[:] = Y_MM
    fb.pressures_bar[:] = ((1.5 + dp, 1.5), (3.0, 3.0), (3.0, 3.0))
    u = np.full(3, cfg.valves.centre_v)
    zeros = np.zeros(3)
    for _ in range(20):  # counting: the force is that of an accelerating piston, no rule reads it
        fb.counts[0] += 1
        assert p.check(fb, u, fb.pistons_mm, fb.pistons_mm, zeros, DT_S) == 0
    n = cfg.safety.frozen_window_ticks
    codes = [p.check(fb, u, fb.pistons_mm, fb.pistons_mm, zeros, DT_S) for _ in range(n)]
    assert codes == [0] * (n - 1) + [int(Fault.ENCODER_FROZEN)]
    assert p.rule == FaultRule.FORCE_BALANCE and p.axis == 0
    assert p.value == pytest.approx(dp * 49.087, abs=0.01) and p.limit == pytest.approx(bound, abs=1e-6)
