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


def test_noise_realisations_compare_by_their_medians():
    """--noise-runs K: each (seed, sample, config)'s K prints collapse to their medians, a trip in any of them
    makes the print not completed, and the better/worse count is taken on the medians."""
    def row(config, noise, mx, rms, trip=None):
        return {"hal": "sim", "profile": "mismatched", "seed": 3, "sample": "circle", "config": config,
                "noise": noise, "completed": trip is None, "trip": trip, "ee_max_mm": mx, "ee_rms_mm": rms,
                "applied": None if config == "default" else {"groups": []}}
    rows = [row("default", None, 0.50, 0.20), row("default", 1, 0.40, 0.18), row("default", 2, 0.45, 0.19),
            row("identified", None, 0.46, 0.17), row("identified", 1, 0.41, 0.175), row("identified", 2, 0.43, 0.16)]
    merged = {r["config"]: r for r in robustness.noise_medians(rows)}
    assert merged["default"]["ee_max_mm"] == pytest.approx(0.45) and merged["default"]["ee_rms_mm"] == pytest.approx(0.19)
    assert merged["identified"]["ee_max_mm"] == pytest.approx(0.43)
    assert merged["default"]["ee_max_range_mm"] == [0.40, 0.50] and merged["default"]["noise"] == [None, 1, 2]
    # a single realisation would have said "worse" (0.40 -> 0.41 on realisation 1); the medians say better
    (cell,) = robustness.identify_cells(rows)
    assert cell["better_both"] == [3] and cell["worse_either"] == []
    assert "medians of 3 noise realisations" in robustness.identify_markdown([cell], rows)
    tripped = rows[:-1] + [row("identified", 2, 0.9, 0.3, trip={"kind": "following_error", "message": "x", "t_s": 1.0})]
    (cell,) = robustness.identify_cells(tripped)
    assert cell["better_both"] == [] and cell["trips_after"] == {"following_error": 1}


@pytest.mark.parametrize("args, says", [
    (["--hal", "nosuch.mod:Plant"], "--hal: HAL backend 'nosuch.mod:Plant': cannot import nosuch.mod"),
    (["--profiles", "nominal,stiff"], "--profiles: unknown profile 'stiff'"),
    (["--samples", "circle,cube"], "--samples: unknown sample 'cube'"),
    (["--set", "limits.nokey=1"], "--set limits.nokey=1: config section 'limits' has no key 'nokey'"),
    (["--identify", "--samples", "cube"], "--samples: unknown sample 'cube'"),
    (["--identify", "--identified-from", "/nonexistent/ids.json"], "--identified-from /nonexistent/ids.json: FileNotFoundError"),
    (["--identify", "--identified-from", __file__], "--identified-from " + __file__ + ": JSONDecodeError"),
])
def test_bad_input_is_one_line_and_exit_2_before_anything_runs(args, says, capsys):
    with pytest.raises(SystemExit) as e:
        robustness.main(args + ["--seeds", "1"])
    err = capsys.readouterr().err
    assert e.value.code == 2 and err.count("\n") == 1 and says in err, err
