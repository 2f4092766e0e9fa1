"""The valves step's pulses: how each one's approach is read from the hold's last command, the repeated wide
pulses, and the step on the second plant family (stiction seed 4, whose C read +10..+12 % and overlap
-11..-21 % with one wide pulse per level and every fine pulse taken as reached from the centre)."""

from __future__ import annotations


import numpy as np
import pytest

from pneu.identify import steps
from pneu.identify.truth import rows
from simrig import identify_on_sim


def test_a_pulse_is_reached_from_the_side_of_the_holds_last_command():
    kinds = np.array(["centre", "centre", "centre", "centre", "back", "back", "wide"])
    levels = np.array([0.010, 0.010, 0.010, -0.004, 0.040, -0.040, -0.45])
    u_prev = np.array([0.042, -0.031, 0.013, -0.030, 0.090, -0.010, 0.02])
    ap = steps.pulse_approach(kinds, levels, u_prev)
    # from above, from below, within 2 h (0.006) of the last command: unknown; a back pulse from its overshoot
    assert ap.tolist() == [-1.0, 1.0, 0.0, 1.0, -1.0, 1.0, -1.0]


def test_the_upper_wide_levels_repeat_and_at_most_two_valves_pulse_wide_together():
    pulses = steps._valve_pulses()
    wide = [lv for lv, kind in pulses if kind == "wide"]
    assert len(pulses) == 65 and len(wide) == 20
    for lv in (0.25, 0.35, 0.45):
        assert wide.count(lv) == 3 and wide.count(-lv) == 3
    assert wide.count(0.15) == 1 and wide.count(-0.15) == 1
    is_wide = np.array([kind == "wide" for _, kind in pulses])
    n = len(pulses)
    together = [sum(is_wide[(j + 7 * i) % n] for i in range(3)) for j in range(n)]   # slot j: pulse (j + 7 i) % n
    assert max(together) == 2


@pytest.fixture(scope="module")
def stiction4():
    data, raws, params, log = identify_on_sim("stiction", 4, ["sensors", "valves"])
    return data, raws["valves"], {(r["name"], r["axis"]): r for r in rows(data, params)}, log


def test_second_family_conductance_overlap_and_exponent_within_tolerance(stiction4):
    data, raw, res, log = stiction4
    for ax in ("A+", "A-", "B+", "B-", "C+", "C-"):
        r = res[("sonic_conductance", ax)]
        assert abs(r["error"]) <= 0.10, r        # main: +5.4 .. +10.5 %, five of six outside
    for ax in "ABC":
        assert abs(res[("dead_band", ax)]["error"]) <= 0.20, res[("dead_band", ax)]   # main: -11 .. -21 %
        assert abs(res[("null_offset", ax)]["error"]) <= 0.01
    # the plant's progressive edge, area ~ a^1.2 (main: 1.25 on every valve)
    assert np.allclose(data["valves"]["flow_map_exponent"], 1.2, atol=0.026)


def test_the_holds_commands_are_not_the_centre_and_the_step_stays_within_its_time(stiction4):
    data, raw, res, log = stiction4
    kinds, s, ap = raw["kind"], raw["s"], raw["approach"]
    centre = (kinds == "centre") & np.isfinite(s) & (s != 0)
    # some centre pulses came from the far side of their command (7 of 90 on this seed; "from the centre"
    # would make it none), and those within 2 h of the hold's command are left out
    against = centre & (ap != 0) & (ap != np.sign(s))
    assert against.sum() >= 5
    assert (centre & (ap == 0)).sum() <= 0.2 * centre.sum()
    rig_s = float(log.split("valves: done in ")[1].split(" s")[0])
    assert rig_s <= 13.2 + 4.0     # the step's budget: main's 13.2 s plus 4 s


def test_the_conductance_reaches_the_controller_with_the_b_it_was_measured_with(stiction4):
    """C is the pulses' flow divided by the ISO 6358 flow function of the assumed b: with C, the model takes
    that b (a config whose b changed since would otherwise pass another flow at the same ratios)."""
    from pneu import config, identified
    data, _, _, _ = stiction4
    cfg = config.default()
    other = cfg.with_overrides({"valves": {"critical_pressure_ratio": 0.42}})
    assert data["valves"]["critical_pressure_ratio_assumed"] == cfg.valves.critical_pressure_ratio == 0.3
    applied = identified.apply(other, data)
    assert identified.decisions(data, other)["conductance"]["use"]
    assert applied.valves.critical_pressure_ratio == 0.3
    c = 0.5 * (np.mean(data["valves"]["sonic_conductance_pos_m3_per_s_pa"]) + np.mean(data["valves"]["sonic_conductance_neg_m3_per_s_pa"]))
    assert applied.valves.sonic_conductance_m3_per_s_pa == pytest.approx(c)
    # not trusted: neither C nor b replaced
    untrusted = {**data, "valves": {**data["valves"], "sonic_conductance_rel_sigma": [0.5, 0.5, 0.5]}}
    assert identified.apply(other, untrusted).valves.critical_pressure_ratio == 0.42
