"""In-process tests of the pneud process shell's parts: protocol, journal, telemetry files, the loop
process's crash path."""

from __future__ import annotations

import json
import os
import struct

import numpy as np
import pytest

from pneu.daemon import protocol
from pneu.daemon import telemetry
from pneu.daemon.jobs import JobQueue
from pneu.rt import shm
from pneu.rt.states import Cmd, Fault, State


@pytest.mark.parametrize("body, code", [
    (b"{", "bad_json"), (b"[1]", "bad_envelope"), (b'{"v":0,"cmd":"status"}', "unsupported_version"),
    (b'{"v":1,"cmd":"jump"}', "unknown_command"), (b'{"v":1,"cmd":"status","args":[]}', "bad_args"),
    (b'{"v":1,"cmd":"override","args":{"factor":1.5}}', "bad_args"),
    (b'{"v":1,"cmd":"override","args":{"factor":true}}', "bad_args"),
    (b'{"v":1,"cmd":"resume_job","args":{"job_id":0}}', "bad_args"),
    (b'{"v":1,"cmd":"move","args":{"y_mm":[1,2,"x"]}}', "bad_args"),
    (b'{"v":1,"cmd":"status","extra":1}', "bad_envelope"),
])
def test_protocol_refusals(body, code):
    with pytest.raises(protocol.ProtocolError) as exc:
        protocol.parse_request(body)
    assert exc.value.code == code


def test_protocol_roundtrip_and_ids():
    rid, cmd, args = protocol.parse_request(protocol.request("override", {"factor": 0.5}, rid=7))
    assert (rid, cmd, args) == (7, "override", {"factor": 0.5})
    with pytest.raises(protocol.ProtocolError) as exc:
        protocol.parse_request(b'{"v":1,"id":"abc","cmd":"nope"}')
    assert exc.value.rid == "abc"
    assert json.loads(protocol.reply_error("abc", "x", "y")) == {"v": 1, "id": "abc", "ok": False,
                                                           "error": {"code": "x", "message": "y"}}


def test_journal_marks_unfinished_jobs_interrupted(tmp_path):
    q = JobQueue(tmp_path)
    a = q.new("a")
    q.update(a, state="running", layer=3, layers=5)
    b = q.new("b")
    q.update(b, state="done")
    raw = json.loads((tmp_path / "journal.json").read_text())
    assert [r["state"] for r in raw["jobs"]] == ["running", "done"]
    assert not list(tmp_path.glob("*.tmp"))  # atomic: no temporaries left behind
    q2 = JobQueue(tmp_path)
    r = q2.get(a.id)
    assert r.state == "interrupted" and r.layer == 3 and "layer 3 of 5" in r.message
    assert q2.get(b.id).state == "done" and q2.new("c").id == 3


def test_telemetry_roundtrip_counts_drops_and_ignores_torn_tail(tmp_path):
    path = tmp_path / "run.tel"
    w = telemetry.TelemetryWriter(path, 1e-3, {"id": 1})
    nf = len(shm.TEL_FIELDS)
    rows = np.zeros((10, nf))
    rows[:, 0] = np.arange(10)
    rows[:, shm.TEL_COLUMN["layer"]] = [0] * 5 + [1] * 5
    w.append(rows)
    rows2 = np.zeros((5, nf))
    rows2[:, 0] = [13, 14, 15, 16, 17]  # 10, 11, 12 were lost
    rows2[:, shm.TEL_COLUMN["layer"]] = 1
    w.append(rows2)
    w.close()
    assert w.drops == 3 and w.rows == 15
    with open(path, "ab") as fh:
        fh.write(struct.pack("<3d", 1, 2, 3))  # a torn row from a crash mid-write
    t = telemetry.read(path)
    assert t.data.shape == (15, nf) and t.drops == 3 and t.header["job"] == {"id": 1}
    assert np.array_equal(t["seq"], np.r_[np.arange(10), np.arange(13, 18)])
    with pytest.raises(ValueError):
        (tmp_path / "x.tel").write_bytes(b"nothing")
        telemetry.read(tmp_path / "x.tel")


def test_plot_run_writes_the_four_thesis_figures(tmp_path, capsys):
    from pneu.cli.main import main as pneuctl
    path = tmp_path / "run.tel"
    w = telemetry.TelemetryWriter(path, 1e-3, {"id": 1, "name": "t"})
    n = 500
    rows = np.zeros((n, len(shm.TEL_FIELDS)))
    rows[:, 0] = np.arange(n)
    rows[:, 1] = np.arange(n) * 1e-3
    for k, ax in enumerate("abc"):
        rows[:, shm.TEL_COLUMN[f"q_ref_{ax}"]] = 243.0 + 10 * np.sin(np.arange(n) * 1e-2 + k)
        rows[:, shm.TEL_COLUMN[f"y_{ax}"]] = rows[:, shm.TEL_COLUMN[f"q_ref_{ax}"]] - 0.1
        rows[:, shm.TEL_COLUMN[f"u_{ax}"]] = 5.0
    w.append(rows)
    w.close()
    assert pneuctl(["plot-run", str(path), "--out", str(tmp_path / "p")]) == 0
    names = sorted(p.name for p in (tmp_path / "p").iterdir())
    assert names == ["fig_6_70_axis_A.png", "fig_6_71_axis_B.png", "fig_6_72_axis_C.png", "fig_6_73_end_effector.png"]
    assert all((tmp_path / "p" / nm).stat().st_size > 10_000 for nm in names)
    assert pneuctl(["plot-run", str(tmp_path / "missing.tel")]) == 2


def _home_on_crashing_rig(cfg, **kw):
    """rt_main in this process on tests/toyrig.py's CrashingRig, told to home (it crashes mid-homing); the
    shared block and the rig it made. The handlers rt_main installs and its frozen collector are undone."""
    import gc
    import signal as sig
    from pneu.daemon.loop_process import rt_main
    from toyrig import CrashingRig

    sh = shm.Shared(1 << 12, 1 << 12)
    sh.args[0] = 0
    sh.ctl[shm.CTL_CMD_CODE] = Cmd.HOME
    sh.ctl[shm.CTL_CMD_SEQ] = 1
    CrashingRig.instances.clear()
    old_int, old_term = sig.getsignal(sig.SIGINT), sig.getsignal(sig.SIGTERM)
    try:
        rt_main(cfg, sh, "toyrig:CrashingRig", {"clock": "virtual"}, True, os.getppid(), "fallback", **kw)
    finally:
        sig.signal(sig.SIGINT, old_int)
        sig.signal(sig.SIGTERM, old_term)
        gc.unfreeze()
        gc.enable()
    return sh, CrashingRig.instances[-1]


def test_loop_crash_path_centres_the_valves(cfg, monkeypatch):
    """rt_main in this process on a HAL that throws a bug mid-homing: outputs safe, HAL closed, cause kept."""
    from toyrig import CrashingRig

    sh, rig = _home_on_crashing_rig(cfg)
    assert rig.writes > CrashingRig.crash_after  # it really was driving (homing) when it crashed
    assert (rig.u == 5.0).all() and rig.extruder is False and rig.state.value == "closed"
    assert sh.status[shm.STATUS_SLOT["state"]] == State.FAULT and sh.status[shm.STATUS_SLOT["fault_code"]] == Fault.INTERNAL
    assert sh.ctl[shm.CTL_RT_RUNNING] == 0


def test_loop_makes_the_hal_from_the_config_as_read(cfg):
    """pneud applies identified values to the controller's configuration; the HAL (a simulated rig draws
    its plant around the config's nominal values) must get the configuration as read, or loading an
    identification would move the simulated plant it was measured on."""
    from pneu import identified
    from pneu.sim.params import SimParams

    ident = {"meta": {}, "chambers": {"dead_volume_a_cm3": [9.0] * 3, "dead_volume_b_cm3": [9.0] * 3,
                                      "dead_volume_a_sigma_cm3": [0.1] * 3, "dead_volume_b_sigma_cm3": [0.1] * 3,
                                      "delay_s": [0.004] * 3}}
    applied = identified.apply(cfg, ident)
    assert applied.cylinders.dead_volume_b_cm3 == 9.0 and cfg.cylinders.dead_volume_b_cm3 == 5.0
    # why it matters: the simulated plant's draws scale with the configuration it is made from
    assert (SimParams(applied, "mismatched", 4).values["dead_volume_b_m3"]
            > 1.7 * SimParams(cfg, "mismatched", 4).values["dead_volume_b_m3"]).all()
    _, rig = _home_on_crashing_rig(applied, hal_cfg=cfg)
    assert rig.cfg is cfg
