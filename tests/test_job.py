import json
import math

import numpy as np
import pytest

from pneu import job as jobmod
from pneu.errors import JobError


def _doc(**over):
    doc = {
        "format": "pneu-job", "version": 1, "units": "mm", "name": "t", "grid": {"cell_mm": 10.0},
        "layers": [
            {"z": -300.0, "segments": [
                {"kind": "print", "points": [[0, 0, -300], [10, 0, -300], [10, 10, -300]]},
                {"kind": "travel", "points": [[10, 10, -300], [30, 10, -300]]},
                {"kind": "print", "points": [[30, 10, -300], [30, 20, -300]]},
            ]},
            {"z": -270.0, "segments": [
                {"kind": "travel", "points": [[30, 20, -300], [30, 20, -270]]},
                {"kind": "print", "points": [[30, 20, -270], [20, 20, -270]], "feed_mm_s": 30.0},
            ]},
        ],
    }
    doc.update(over)
    return doc


def test_round_trip_and_stats(tmp_path):
    job = jobmod.from_dict(_doc())
    assert job.point_count == 11 and job.cell_mm == 10.0
    p = tmp_path / "job.json"
    jobmod.save(job, p)
    back = jobmod.load(p)
    assert [len(l.segments) for l in back.layers] == [3, 2]
    assert back.layers[1].segments[1].feed_mm_s == 30.0
    stats = json.loads(p.read_text())["stats"]
    assert stats["print_length_mm"] == pytest.approx(20 + 10 + 10)
    assert stats["travel_length_mm"] == pytest.approx(20 + 30)
    assert stats["travel_moves"] == 2 and stats["print_segments"] == 3
    assert stats["per_layer"][0]["travel_moves"] == 1


def _err(doc):
    with pytest.raises(JobError) as e:
        jobmod.from_dict(doc, "job.json")
    return str(e.value)


def test_envelope_errors():
    assert "format" in _err(_doc(format="gcode"))
    assert "version" in _err(_doc(version=2))
    assert "units" in _err(_doc(units="inch"))
    assert "unknown key 'extra'" in _err(_doc(extra=1))
    assert "layers" in _err(_doc(layers=[]))


def test_point_errors_name_layer_segment_point():
    d = _doc()
    d["layers"][0]["segments"][0]["points"][1] = [10, float("nan"), -300]
    assert "layer 1 segment 1 point 2: coordinates must be finite" in _err(d)
    d = _doc()
    d["layers"][1]["segments"][1]["points"][1] = [20, "x", -270]
    assert "layer 2 segment 2 point 2" in _err(d)
    d = _doc()
    d["layers"][0]["segments"][2]["kind"] = "extrude"
    assert "layer 1 segment 3: kind must be" in _err(d)


def test_chaining_adjacency_order():
    d = _doc()
    d["layers"][0]["segments"][2]["points"][0] = [31, 10, -300]
    assert "layer 1 segment 3 point 1: segment does not start where the previous one ended" in _err(d)
    d = _doc()
    d["layers"][0]["segments"][0]["points"][2] = [20, 10, -300]
    d["layers"][0]["segments"][1]["points"][0] = [20, 10, -300]
    assert "layer 1 segment 1 point 3: print step is not between 4-adjacent cells" in _err(d)
    d = _doc()
    d["layers"][1]["z"] = -310.0
    assert "layer 2: layers must go bottom-up" in _err(d)
    d = _doc()
    d["layers"][0]["segments"][0]["points"][1] = [10, 0, -299]
    assert "layer 1 segment 1 point 2: print point z" in _err(d)


def test_size_limit_and_bad_json(tmp_path):
    assert "more than the configured maximum of 5 points" in str(
        pytest.raises(JobError, jobmod.from_dict, _doc(), "j", 5).value)
    p = tmp_path / "bad.json"
    p.write_text('{"format": "pneu-job",\n "version": 1,,}')
    with pytest.raises(JobError, match=r"not valid JSON: .* line 2"):
        jobmod.load(p)
    with pytest.raises(JobError, match="no such file"):
        jobmod.load(tmp_path / "missing.json")


def test_check_against_rig(kin, cfg):
    job = jobmod.from_dict(_doc())
    jobmod.check_against_rig(job, kin, cfg.limits)
    d = _doc()
    d["layers"][1]["segments"][1]["points"][1] = [20, 20, -900]
    d["grid"] = None
    with pytest.raises(JobError, match=r"layer 2 segment 2 point 2: \(20, 20, -900\) mm is out of reach"):
        jobmod.check_against_rig(jobmod.from_dict(d), kin, cfg.limits)
    d = _doc()
    d["layers"][1]["segments"][1]["feed_mm_s"] = 1e4
    with pytest.raises(JobError, match=r"layer 2 segment 2: feed 10000 mm/s exceeds"):
        jobmod.check_against_rig(jobmod.from_dict(d), kin, cfg.limits)


def test_atomic_save_leaves_no_temp(tmp_path):
    job = jobmod.from_dict(_doc())
    jobmod.save(job, tmp_path / "a.json")
    assert sorted(x.name for x in tmp_path.iterdir()) == ["a.json"]
    assert math.isclose(np.asarray(jobmod.load(tmp_path / "a.json").all_points()).sum(),
                        job.all_points().sum())
