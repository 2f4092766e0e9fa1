"""The CI slice of bench/robustness.py (issue 15): circle and sphere x {stiction, stiction-mismatched} x
seeds 1-2, fault-free, through the daemon's loop headless (default config, scheme "best").

What it asserts, per run: the print completes (no trip: no fault is injected, so any trip is a false
trip), the end-effector error stays within the issue's targets for the stiction profiles (max <= 1.0 mm,
RMS <= 0.3 mm), and no plausibility check came within reach of its threshold (closest margin < 1).

Measured on the checks of pneu/daemon/plausibility.py as they are (issue 15 branch wt15): all 8 runs trip
``encoder_frozen`` through the open-valve rule (no count change on safety.frozen_open_ticks = 14 ticks with
the valve more than safety.frozen_open_v = 2 V off centre), 17-69 ms into the path: a piston held by its
static friction while the controller builds the pressure difference that breaks it away (docs/
security-derivations.md, "Frozen encoder"). So the test is an expected failure, strict: it turns into a
failure the day the checks stop false-tripping, and the xfail must then go.
"""

import importlib.util
from pathlib import Path

import pytest

_SPEC = importlib.util.spec_from_file_location(
    "robustness", Path(__file__).resolve().parents[2] / "bench" / "robustness.py")
robustness = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(robustness)

SLICE = [("sim", profile, seed, sample) for profile in ("stiction", "stiction-mismatched") for seed in (1, 2)
         for sample in ("circle", "sphere")]


@pytest.mark.xfail(strict=True, reason="measured: 8/8 runs false-trip encoder_frozen (open-valve rule, 14 ticks "
                                       "> 2 V, no count) 17-69 ms into the path on a piston held by stiction")
def test_stiction_slice_completes_without_false_trips_and_within_the_tracking_targets():
    rows = [robustness.run_one(case) for case in SLICE]
    bad = [(r["profile"], r["seed"], r["sample"], r["trip"]) for r in rows if not r["completed"]]
    assert not bad, bad
    for r in rows:
        assert r["ee_max_mm"] <= 1.0 and r["ee_rms_mm"] <= 0.3, r
        assert r["closest_margin"] < 1.0, r
