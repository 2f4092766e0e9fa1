"""Bad jobs sent to a homed, READY pneud (issue 8 item 4): each is refused by validation before anything
is queued or moves, with the offending layer / segment / point named."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
import yaml

from pneu import config
from pneu.daemon.client import DaemonError
from pneu.planning import samples

SIM = ["--hal", "sim", "--clock", "virtual", "--start", "home", "--seed", "5"]
MAX_POINTS = 10_000


def _circle():
    return samples.load("circle", config.default()).to_dict()


def _cases():
    base = _circle()
    out = []
    d = copy.deepcopy(base)
    d["layers"][0]["segments"][1]["points"][7][0] = float("nan")
    out.append(("nan", json.dumps(d).encode(), "layer 1 segment 2 point 8: coordinates must be finite"))
    d = copy.deepcopy(base)
    d["layers"][0]["segments"][1]["points"][2][1] = float("inf")
    out.append(("inf", json.dumps(d).encode(), "layer 1 segment 2 point 3: coordinates must be finite"))
    d = copy.deepcopy(base)
    d["layers"][0]["segments"][1]["points"][11] = [400.0, 0.0, d["layers"][0]["z"]]
    out.append(("unreachable", json.dumps(d).encode(), "layer 1 segment 2 point 12"))
    d = copy.deepcopy(base)
    d["layers"][0]["segments"][1]["feed_mm_s"] = 900.0
    out.append(("too_fast", json.dumps(d).encode(), "layer 1 segment 2: feed 900 mm/s exceeds limits.max_speed_mm_s"))
    d = copy.deepcopy(base)
    d["version"] = 99
    out.append(("version", json.dumps(d).encode(), "version"))
    z = base["layers"][0]["z"]
    pts = ",".join([f"[1.0,2.0,{z}]"] * 1_000_000)
    huge = ('{"format":"pneu-job","version":1,"units":"mm","name":"huge","layers":[{"z":%s,"segments":[{"kind":"print","points":[%s]}]}]}'
            % (z, pts)).encode()
    out.append(("million_points", huge, f"layer 1 segment 1: more than the configured maximum of {MAX_POINTS} points"))
    return out


def test_bad_jobs_refused_before_motion_and_named(pneud, tmp_path):
    data = yaml.safe_load(open(config.default_path()))
    data["limits"]["max_job_points"] = MAX_POINTS
    cfg_path = tmp_path / "rig.yaml"
    cfg_path.write_text(yaml.safe_dump(data))
    d = pneud(["--config", str(cfg_path)] + SIM)
    d.home()
    st0 = d.call("status")
    for name, body, where in _cases():
        with pytest.raises(DaemonError) as exc:
            d.call("submit", {"name": name}, frames=[body], timeout_s=60)
        assert exc.value.code == "job_invalid", (name, exc.value)
        assert where in str(exc.value), (name, str(exc.value))
        st = d.call("status")
        assert st["state"] == "READY" and st["job"] is None and st["queue"]["waiting"] == 0, name
        # no motion: the reference is still the park hold, and the pistons hold there (closed loop)
        # (to 1 um: a status reply may pair the block's "not moving" with the row of the tick before, in the
        # last sub-micrometre of the park move's quintic tail)
        assert np.abs(np.subtract(st["reference_mm"], st0["reference_mm"])).max() <= 1e-3, name
        assert np.abs(np.array(st["pistons_mm"]) - st0["reference_mm"]).max() < 1.0, name
    recs = d.call("jobs")["jobs"]
    assert [r["state"] for r in recs] == ["failed"] * 6
    assert all(r["telemetry"] in (None, "") for r in recs)  # never started: no telemetry file
    assert d.call("ping")["pong"] is True


def test_print_refuses_a_bad_job_before_homing(pneud, tmp_path):
    """`pneuctl print bad.json` on a rig that is not homed: pneud's validation refuses the job (exit 2, the
    point named) before any motion, and homing is motion: no homing line, homing never started, the
    pistons where they were."""
    import subprocess
    import sys

    d = pneud(["--hal", "sim", "--clock", "virtual", "--start", "random", "--seed", "7"])
    st0 = d.call("status")
    assert not st0["homed"] and st0["state"] == "SAFE"
    bad = _circle()
    bad["layers"][0]["segments"][1]["points"][11] = [400.0, 0.0, bad["layers"][0]["z"]]
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(bad))
    out = subprocess.run([sys.executable, "-m", "pneu.cli.main", "print", str(path), "--endpoint", d.endpoint],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "layer 1 segment 2 point 12" in lines[0], out.stderr
    assert "homing" not in out.stderr and "Traceback" not in out.stderr
    st = d.call("status")
    assert not st["homed"] and st["state"] == "SAFE" and st["homing"]["step"] < 0, st["homing"]
    # valves centred the whole time: the pistons only settle (sealed chambers), they do not travel
    assert np.abs(np.subtract(st["pistons_mm"], st0["pistons_mm"])).max() < 0.5
    recs = d.call("jobs")["jobs"]
    assert [r["state"] for r in recs] == ["failed"]
