"""The CI slice of bench/robustness.py (issue 15): circle and sphere x {stiction, stiction-mismatched} x
seeds 1-2, fault-free, through the daemon's loop headless (default config, scheme "best").

What it asserts, per run: no plausibility check trips or comes within reach of its threshold (closest
margin < 1: no fault is injected, so any trip is a false trip), and on the stiction profile the print
completes within the issue's tracking targets (max <= 1.0 mm, RMS <= 0.3 mm).

The frozen-encoder rules these runs used to trip (a short open-valve window, 8/8 runs 17-69 ms into the
path, on a piston held by its static friction while the controller built its breakaway) are the force and
mass balance of docs/security.md, "Frozen encoder": a held piston has the friction to hold its force and
changes no chamber volume. The envelope's supply thresholds, which stiction-mismatched's 3x noise tripped
(0.08-0.13 bar residuals against 0.08 / 0.09), follow from the noise bound (0.223 / 0.315 bar).

stiction-mismatched's tracking is the controller's, not the checks': measured here (docs/control.md 5.1),
seed 1 completes within the targets (circle 0.70 / 0.19 mm, sphere 0.61 / 0.20 mm), seed 2 (a 4.2 ms line
the unidentified controller cannot predict, friction drops up to 36 N) does not: circle 3.44 / 1.34 mm,
sphere 4.45 mm; the tracking targets on it are a strict expected failure. Every print completes: the
following-error allowance at standstill is the most a fault-free piston held by its seal lags (10.56 mm on
an unidentified rig, docs/security-derivations.md "Following error"); the 3 mm it replaced tripped seed 2's
sphere at 3.20 mm.
"""

import importlib.util
from pathlib import Path

import pytest

_SPEC = importlib.util.spec_from_file_location(
    "robustness", Path(__file__).resolve().parents[2] / "bench" / "robustness.py")
robustness = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(robustness)

PLAUSIBILITY_KINDS = ("encoder_frozen", "pressure_stuck", "pressure_open", "supply_lost", "valve_stuck")


def _rows(profile):
    return [robustness.run_one(("sim", profile, seed, sample)) for seed in (1, 2) for sample in ("circle", "sphere")]


@pytest.fixture(scope="module")
def stiction():
    return _rows("stiction")


@pytest.fixture(scope="module")
def stiction_mismatched():
    return _rows("stiction-mismatched")


def test_stiction_slice_completes_without_false_trips_and_within_the_tracking_targets(stiction):
    bad = [(r["seed"], r["sample"], r["trip"]) for r in stiction if not r["completed"]]
    assert not bad, bad
    for r in stiction:
        assert r["ee_max_mm"] <= 1.0 and r["ee_rms_mm"] <= 0.3, r
        assert r["closest_margin"] < 1.0, r


def test_stiction_mismatched_slice_has_no_plausibility_trip(stiction_mismatched):
    """3x noise, 0-5 ms line delay, drawn friction and flow maps: no check of pneu.rt.plausibility trips
    nor reaches its threshold (a following error, the controller's, is the other test's)."""
    for r in stiction_mismatched:
        assert r["trip"] is None or r["trip"]["kind"] not in PLAUSIBILITY_KINDS, r["trip"]
        assert r["closest_margin"] < 1.0, (r["seed"], r["sample"], r["closest_check"], r["closest_margin"])


def test_stiction_mismatched_slice_completes_without_a_false_trip(stiction_mismatched):
    """No fault is injected: neither a plausibility check nor FERROR may stop a print."""
    bad = [(r["seed"], r["sample"], r["trip"]) for r in stiction_mismatched if not r["completed"]]
    assert not bad, bad


@pytest.mark.xfail(strict=True, reason="measured: seed 1 within the targets (<= 0.70 / 0.20 mm), seed 2 not "
                                       "(circle 3.44 / 1.34 mm, sphere 4.45 mm): an unpredicted 4.2 ms "
                                       "line and 36 N friction drops, the controller's, not a check's")
def test_stiction_mismatched_slice_completes_within_the_tracking_targets(stiction_mismatched):
    for r in stiction_mismatched:
        assert r["completed"] and r["ee_max_mm"] <= 1.0 and r["ee_rms_mm"] <= 0.3, r


def test_the_identified_case_stand_in_puts_each_seed_s_true_line_delay_in_the_config():
    """--truth line: both ends of the line-delay range at the plant's drawn value (seed 2: 4.21 ms), so the
    loop-delay rules of docs/control.md 2.3 schedule as an identification would; list-valued keys --set."""
    from pneu import config
    from pneu.control import delay
    from pneu.sim.params import SimParams
    cfg = config.default()
    items = robustness.truth_settings(cfg, "stiction-mismatched", 2, "line")
    line = SimParams(cfg, "stiction-mismatched", 2).line_delay_s
    assert line == pytest.approx(4.21e-3, abs=5e-6)
    known = robustness._with(config.default(), items)
    assert known.valves.line_delay_min_s == known.valves.line_delay_max_s == pytest.approx(line)
    # the predictor then covers the true delay (4.18 ms + 4.21 ms -> 8 ticks) and the pressure loop
    # gets the bandwidth that delay allows (60 deg on 8.94 ms: 9.3 Hz, against 8.57 Hz on the 5 ms bound)
    assert delay.predictor_ticks(known, 31) == 8
    assert delay.pressure_loop_hz(known) == pytest.approx(30.0 / (360.0 * (4.73e-3 + line)), rel=2e-3)
    listed = robustness._with(config.default(), ["safety.frozen_breakaway_n=60,70,80"])
    assert listed.safety.frozen_breakaway_n == [60.0, 70.0, 80.0]
    with pytest.raises(SystemExit):
        robustness.truth_settings(cfg, "stiction-mismatched", 2, "friction")


@pytest.mark.parametrize("profile", ["mismatched", "stiction"])
def test_the_perfect_identification_stand_in_takes_the_plants_own_values(profile):
    """bench/robustness.py --truth all: the loop's config carries the plant draw's values (what an exact
    identification would write), the plant itself stays drawn from the config as read."""
    from pneu import config
    from pneu.identify.truth import _conductance_truth
    from pneu.sim.params import SimParams
    cfg = config.default()
    p = SimParams(cfg, profile, 3)
    loop_cfg, extra = robustness.oracle(cfg, profile, 3)
    c_true = [_conductance_truth(p.values, i, d, p) for i in range(3) for d in ("pos", "neg")]
    assert loop_cfg.valves.sonic_conductance_m3_per_s_pa == pytest.approx(sum(c_true) / 6, rel=1e-12)
    assert loop_cfg.valves.line_delay_min_s == loop_cfg.valves.line_delay_max_s == pytest.approx(p.line_delay_s)
    assert loop_cfg.cylinders.dead_volume_a_cm3 == pytest.approx(1e6 * p.values["dead_volume_a_m3"].mean())
    half = 0.5 * (cfg.valves.max_v - cfg.valves.min_v)
    assert extra["null_offset_v"] == pytest.approx(p.values["null_offset"] * half)
    assert extra["dead_band"] == pytest.approx(p.values["dead_band"])
    # the draw differs from the nominal config, so the stand-in changes what the loop runs on
    assert abs(loop_cfg.valves.sonic_conductance_m3_per_s_pa / cfg.valves.sonic_conductance_m3_per_s_pa - 1) > 1e-3
    assert cfg.valves.line_delay_max_s == 0.005  # the config itself is untouched
