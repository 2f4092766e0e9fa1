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


# ---------------------------------------------------------------------- the fast writer
def _reference_text(job) -> str:
    """What the job file held when it was written with json.dumps of the nested lists."""
    layers = [{"z": float(layer.z), "segments": [
        dict({"kind": s.kind, "points": np.round(s.points, 9).tolist()},
             **({} if s.feed_mm_s is None else {"feed_mm_s": float(s.feed_mm_s)})) for s in layer.segments]}
        for layer in job.layers]
    per_layer = []
    for layer in job.layers:  # the statistics as Segment.length_mm sums them, one segment at a time
        pr = [s for s in layer.segments if s.kind == "print"]
        tr = [s for s in layer.segments if s.kind == "travel"]
        per_layer.append({"z": layer.z, "print_segments": len(pr), "print_length_mm": round(sum(s.length_mm for s in pr), 6),
                          "travel_moves": len(tr), "travel_length_mm": round(sum(s.length_mm for s in tr), 6)})
    stats = dict(job.stats)
    stats.update({"layers": len(job.layers), "print_segments": sum(x["print_segments"] for x in per_layer),
                  "print_length_mm": round(sum(x["print_length_mm"] for x in per_layer), 6),
                  "travel_moves": sum(x["travel_moves"] for x in per_layer),
                  "travel_length_mm": round(sum(x["travel_length_mm"] for x in per_layer), 6), "per_layer": per_layer})
    return json.dumps({"format": "pneu-job", "version": 1, "units": "mm", "name": job.name,
                       "grid": {"cell_mm": job.cell_mm} if job.cell_mm else None, "layers": layers, "stats": stats},
                      separators=(",", ":"))


def _odd_job():
    """Values json prints in every way: -0.0, 1e-10 (rounds to 0), 9-digit rounding, 1e+20, repeated
    and distinct values, a one-point segment, a feed, ints and float32 (written by json itself)."""
    rng = np.random.default_rng(3)
    a = np.array([[-0.0, 0.1 + 0.2, -300.0], [1e-10, 123456.7891234567, -300.0], [1e20, -2.5e-7, -300.0]])
    b = np.round(rng.uniform(-80, 80, (500, 3)), 3)
    b[:, 2] = -299.5
    b[0] = a[-1]
    c = np.repeat(b[-1:], 1, axis=0)
    layers = [jobmod.Layer(-300.0, [jobmod.Segment("print", a), jobmod.Segment("travel", b, 12.5),
                                    jobmod.Segment("print", c)]),
              jobmod.Layer(-299.0, [jobmod.Segment("travel", np.array([[1, 2, 3], [4, 5, 6]])),
                                    jobmod.Segment("print", np.array([[4, 5, 6]], dtype=np.float32))])]
    return jobmod.Job("odd \u00e9 \"name\"", layers, None, {"note": [1, 2.5, None]})


def _jobs():
    from pneu import config
    from pneu.gcode import reader
    from pneu.planning import inputs, samples
    from pathlib import Path
    cfg = config.default()
    out = {"odd": _odd_job()}
    for name in ("cuboid", "polyhedron", "complex", "circle", "sphere"):
        out[name] = inputs.load_job(f"sample:{name}", cfg)
    data = Path(__file__).parent / "gcode" / "data"
    out["plate_prusa.gcode"] = reader.read(str(data / "plate_prusa.gcode"), cfg)
    out["plate stl"] = inputs.load_job(str(data / "plate_20x20x2.stl"), cfg, layer_mm=0.3, cell_mm=0.45)
    return out


def test_writer_text_is_json_dumps_of_the_nested_lists(tmp_path):
    for name, job in _jobs().items():
        want = _reference_text(job)
        assert jobmod.dumps(job) == want, name
        assert json.dumps(job.to_dict(), separators=(",", ":")) == want, name
        jobmod.save(job, tmp_path / "j.json")
        assert (tmp_path / "j.json").read_text() == want, name


def test_writer_falls_back_to_json_for_non_finite_values():
    job = _odd_job()
    job.layers[0].segments[0].points[1, 0] = np.nan  # not a valid job, but dumps must still match json
    assert jobmod.dumps(job) == _reference_text(job)
    assert "NaN" in jobmod.dumps(job)


def test_failed_write_keeps_the_old_file(tmp_path):
    p = tmp_path / "job.json"
    p.write_text("old")
    job = _odd_job()
    stats = job.compute_stats()
    job.layers.append("not a layer")  # the writer fails on the third layer, after two were written
    with pytest.raises(AttributeError):
        jobmod.save(job, p, stats=stats)
    assert p.read_text() == "old" and [f.name for f in tmp_path.iterdir()] == ["job.json"]
