"""Detection latency over the instant a fault strikes (issue 8 item 1), headless: tools.fault_sweep injects
each fault at evenly spread instants of sample:circle's extrusion (10-90 %) and runs the daemon's own loop
in virtual time; the latency is counted in ticks from the fault's effect onset (tools.fault_sweep's rules).
tests/faults/test_injected_faults.py proves the whole chain (pneud, status, log, telemetry, safe
outputs) at one instant; this is the spread over many.

The bounds are the measured spread (nominal profile, seed 3; docs/security.md) with a margin for a
different machine's floating point. The issue's 5 ticks hold at every instant for the jump, the open
circuit, the out-of-range reading and the stuck valve; the frozen encoder, the stuck pressure sensor and
the lost supply take longer at some instants, where the evidence is physics- or noise-limited
(docs/security.md, "Floors").
"""

from __future__ import annotations

import numpy as np
import pytest

from pneu.sim import faults
from tools import fault_sweep

# fault, instants, expected trip kind(s), bounds on the ticks after onset: (median, p90, max)
CASES = {
    # measured (8 instants): 70-90, median 74, p90 82, by the mass balance: the floor of an unidentified
    # rig's bounds (docs/security.md, "Frozen encoder"); before the loop-delay rules of docs/control.md 2.3
    # (a 20 Hz pressure loop: more valve activity, more evidence) 65-75, median 68
    "encoder_frozen:axis=0": (8, ("encoder_frozen",), (80, 90, 100)),
    "encoder_jump:axis=1,counts=-7000": (12, ("encoder_jump",), (0, 1, 1)),
    # bounded by the chance run (16 repeats for the quietest sensor an unidentified rig may have, 0.005 bar,
    # docs/security-derivations.md "Stuck pressure sensor") plus the onset tick; earlier instants where the
    # envelope has evidence trip sooner; measured (12, the 20 Hz pressure loop): median 13 / p90 13 / max 14
    # (before: median 2 by the 4-repeat sibling rule, which a live sensor reaches by chance); with the loop-delay
    # rules 11 of 12 instants trip before the effect (BEFORE_EFFECT), the 12th 5 ticks after its onset
    "pressure_stuck:axis=2,chamber=0": (12, ("pressure_stuck",), (17, 17, 17)),
    "pressure_open:axis=1,chamber=1": (12, ("pressure_open",), (0, 1, 1)),
    "pressure_out_of_range:axis=2,chamber=0": (12, ("pressure",), (0, 1, 1)),
    # measured: at every instant the trip comes before the effect (the spool's signature in the chamber
    # pressures comes before the following error leaves its band): see BEFORE_EFFECT
    # with the noise-derived threshold (4.73 sqrt(2) sigma_p = 0.150 bar; the earlier 0.08 gave 0 / 0 / 0):
    # measured 2 / 2 / 3 where the onset came first with a look-back of 8 ticks, which a line over ~0.5 ms
    # outruns; with the look-back from the longest line (D = 17 unidentified, pneu.rt.plausibility.
    # envelope_delay_ticks) 7-13, median 11, p90 13: the floor is D, the commands that may still be acting
    # (docs/security-derivations.md, "Valve stuck open"); the 5 ticks need the line identified
    "valve_stuck_open:axis=0": (12, ("valve_stuck",), (12, 15, 17)),
    # measured (8), from the first chamber 0.03 bar off its fault-free twin: 7-21, median 14, p90 18, with
    # the envelope's thresholds from the noise bound of an unidentified sensor (sigma_p 0.0225 bar: common
    # mode 0.315 bar, one chamber 0.223 bar) and the mean's fast drop (0.08 bar in 5 ticks); with the
    # loop-delay rules (the pressure loop at 8.57 Hz, docs/control.md 2.3) 21-30, median 22, p90 26; with the
    # envelope's physics-complete flow bounds (the most progressive edge, a per-edge gain up to 1.35, a vent as
    # fast as adiabatic: pneu.rt.plausibility's module doc) 25-35, median 26.5, p90 29
    "supply_lost": (8, ("supply_lost",), (28, 32, 40)),
}
# faults that may trip before their effect is visible at all (no onset in the run), and the bound on the
# ticks after the injection then; any other fault whose effect never appears fails: the fault or its onset
# rule is broken (a missing onset is never counted as a latency)
BEFORE_EFFECT = {
    "valve_stuck_open:axis=0": 40,   # measured 9-22 ticks after injection (docs/security.md); 25 with D = 17
    # with the 8.57 Hz pressure loop the chamber may move < 0.03 bar before the repeated-code rules trip:
    # they wait for the chance run of the quietest sensor (16 repeats at 0.005 bar, derivations "Stuck
    # pressure sensor"), so at most 17 ticks after the injection; measured 15 at 11 of 12 instants
    "pressure_stuck:axis=2,chamber=0": 17,
}


@pytest.fixture(scope="module")
def circle():
    from pneu import config
    from pneu.kinematics import DeltaKinematics
    from pneu.planning import samples
    cfg = config.default()
    kin = DeltaKinematics.from_config(cfg)
    job = samples.load("circle", cfg)
    twin, t0, t1 = fault_sweep.fault_free(cfg, kin, job, seed=3)
    return cfg, kin, job, twin, t0, t1


@pytest.mark.parametrize("word", list(CASES))
def test_detection_latency_over_the_instant(word, circle):
    cfg, kin, job, twin, t0, t1 = circle
    n, kinds, (b_med, b_p90, b_max) = CASES[word]
    spec = faults.parse_cli(word)
    times = np.linspace(t0 + 0.1 * (t1 - t0), t0 + 0.9 * (t1 - t0), n)
    out = [fault_sweep.run_instant(cfg, kin, job, spec, float(t), seed=3, n_reads=twin.k + 100, twin=twin) for t in times]
    missed = [r.at_s for r in out if r.trip is None]
    assert not missed, f"{word}: not detected when injected at {missed} s"
    assert {r.kind for r in out} <= set(kinds), [r.kind for r in out]
    early = [r for r in out if r.onset is None]
    if early:
        assert word in BEFORE_EFFECT, f"{word}: no effect seen at {[r.at_s for r in early]} s"
        after = [r.trip for r in early]
        print(f"\n{word}: {len(early)} of {n} instants tripped before the effect, {min(after)}-{max(after)} "
              f"ticks after the injection")
        assert max(after) <= BEFORE_EFFECT[word], after
    timed = [r for r in out if r.onset is not None]
    if not timed:
        return
    lat = np.array([r.latency for r in timed])
    med, p90, worst = np.median(lat), np.percentile(lat, 90), lat.max()
    print(f"\n{word}: {len(timed)} instants, ticks after onset median {med:.0f} / p90 {p90:.0f} / max {worst} "
          f"(at {timed[int(lat.argmax())].at_s:.3f} s)")
    assert med <= b_med and p90 <= b_p90 and worst <= b_max, lat.tolist()


# the frozen encoder on a moving piston, per plant family: named encoder_frozen (the mass balance, before
# FERROR), within the floor of an unidentified rig's bounds (docs/security.md, "Frozen encoder"). Measured at
# these three instants (20 / 50 / 80 % of the extrusion), before the loop-delay rules: nominal 67 / 146 /
# 78 ticks after onset, 25.2 / 43.5 / 27.5 mm unseen; stiction 67 / 131 / 75 ticks, 30.5 / 47.1 / 33.5 mm;
# with them the 50 % instant: nominal 169 ticks, 46.1 mm; stiction 144 ticks, 52.9 mm
FROZEN_FLOOR = {"nominal": (180, 50.0), "stiction": (155, 56.0)}


@pytest.mark.parametrize("profile", list(FROZEN_FLOOR))
def test_a_frozen_encoder_on_a_moving_piston_is_named_within_its_floor(profile):
    from pneu import config
    from pneu.kinematics import DeltaKinematics
    from pneu.planning import samples
    cfg = config.default()
    kin = DeltaKinematics.from_config(cfg)
    job = samples.load("circle", cfg)
    spec = faults.parse_cli("encoder_frozen:axis=0")
    out = fault_sweep.sweep(cfg, kin, job, spec, n=3, frac=(0.2, 0.8), seed=3, profile=profile)
    ticks, unseen_mm = FROZEN_FLOOR[profile]
    for r in out:
        assert r.kind == "encoder_frozen" and r.onset is not None, (r.at_s, r.kind, r.message)
        assert r.latency <= ticks and r.unseen_mm <= unseen_mm, (r.at_s, r.latency, r.unseen_mm)
        assert "chamber volumes changed" in r.message or "static friction" in r.message
