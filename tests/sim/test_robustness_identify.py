"""The CI slice of bench/robustness.py --identify (issue 16): one profile, one seed, one sample. The
identification runs headless (the sensors step, then the verification identify always appends), and the
circle runs twice on the same plant draw: the default config and what pneud applies from that file.

Asserted: the identification's values are what the second run's loop and plausibility checks got (the
measured pressure noise in the safety section, the kept groups), both prints produced their numbers, the
per-cell table counts them, and the JSON holds all of it. The tracking numbers themselves are the bench's
(docs/identify.md), not asserted here."""

import importlib.util
import json
import math
from pathlib import Path

import pytest

_SPEC = importlib.util.spec_from_file_location(
    "robustness", Path(__file__).resolve().parents[2] / "bench" / "robustness.py")
robustness = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(robustness)


@pytest.fixture(scope="module")
def out(tmp_path_factory):
    path = tmp_path_factory.mktemp("robustness") / "identify.json"
    rc = robustness.main(["--identify", "--profiles", "mismatched", "--seeds", "2", "--samples", "circle",
                          "--steps", "sensors", "--json", str(path)])
    data = json.loads(path.read_text())
    return rc, data


def test_identify_mode_applies_the_identification_and_measures_both(out):
    rc, data = out
    (ident_entry,) = data["identifications"]
    ident = ident_entry["identified"]
    assert (ident_entry["profile"], ident_entry["seed"]) == ("mismatched", 2)
    assert ident["meta"]["steps"] == ["sensors", "verify"]  # identify's --only keeps the verification
    rows = {r["config"]: r for r in data["rows"]}
    assert set(rows) == {"default", "identified"}
    before, after = rows["default"], rows["identified"]
    assert before["applied"] is None
    # what pneud applies from this file: the largest measured pressure noise in the plausibility bounds
    noise = max(max(row) for row in ident["sensors"]["pressure_noise_bar"])
    assert after["applied"]["overrides"]["safety"]["pressure_noise_bar"] == pytest.approx(max(1e-4, noise))
    assert 0.005 < noise < 0.1  # PLANT.md 5's sensor noise, a real measurement
    # no valve, chamber or friction step ran: nothing for the controller beyond the fault checks' values
    assert after["applied"]["groups"] == [] and ident["verification"]["applied"] == []
    for r in (before, after):
        assert r["completed"], r["trip"]
        assert r["sample"] == "circle" and r["seed"] == 2 and r["ticks"] > 5000
        assert 0.0 < r["ee_rms_mm"] < r["ee_max_mm"] < 2.0 and math.isfinite(r["closest_margin"])
    (cell,) = data["cells"]
    assert cell["seeds"] == [2]
    assert cell["before_max_mm"] == before["ee_max_mm"] and cell["after_rms_mm"] == after["ee_rms_mm"]
    better = after["ee_max_mm"] < before["ee_max_mm"] and after["ee_rms_mm"] < before["ee_rms_mm"]
    assert cell["better_both"] == ([2] if better else [])
    assert cell["trips_before"] == {} and cell["trips_after"] == {}
    assert rc == 0
