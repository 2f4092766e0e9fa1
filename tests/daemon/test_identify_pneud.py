"""Identification programs through a running pneud on the simulated rig (virtual clock): the `program`
API command's refusals, a closed-loop and an open-loop program played by the daemon's loop with their
recordings, abort mid-program, and `pneuctl identify` (no --sim) writing identified.yaml through it."""

from __future__ import annotations

import time

import numpy as np
import pytest

from pneu import config
from pneu.daemon.client import DaemonError
from pneu.identify import programs as P
from pneu.identify import steps
from pneu.identify.rig import DaemonRig, ExperimentFault, ProgramAborted
from pneu.rt import program as P_RT
from pneu.rt.program import REC_COLUMNS
from pneu.kinematics import DeltaKinematics


@pytest.fixture(scope="module")
def cfg():
    return config.default()


@pytest.fixture(scope="module")
def kin(cfg):
    return DeltaKinematics.from_config(cfg)


def _sim(pneud):
    d = pneud(["--hal", "sim", "--clock", "virtual", "--start", "home", "--profile", "mismatched", "--seed", "2"])
    d.home()
    return d


def _send(d, prg, **over):
    table = np.column_stack([prg.q_ref_mm, prg.open_loop.astype(float), prg.valve_v])
    args = {"name": prg.name, "window_lo_mm": prg.window_lo_mm.tolist(), "window_hi_mm": prg.window_hi_mm.tolist(),
            "max_speed_mm_s": prg.max_speed_mm_s, "needs_supply": prg.needs_supply, **over}
    return d.client.call("program", args, [np.ascontiguousarray(table, dtype="<f8").tobytes()])


def test_programs_play_in_pneud_with_their_bounds(pneud, cfg, kin, tmp_path):
    d = _sim(pneud)
    rig = DaemonRig(d.client, cfg, kin, supply_confirmed=True, poll_s=0.01)
    q0 = rig.pistons_mm()
    # closed loop: a 20 mm smooth move of all three pistons and back, recorded every tick
    there = q0 + 20.0
    prg = P.move(cfg, "test move", q0, there, 40.0, hold_s=0.3)
    rec = rig.run(prg).arrays()
    assert rec["t_s"].shape[0] == prg.n
    np.testing.assert_allclose(np.diff(rec["t_s"]), cfg.control.period_s, rtol=1e-6)
    err = rec["q_mm"] - prg.q_ref_mm
    assert np.abs(err).max() < 2.0 and np.abs(rec["q_mm"][-1] - there).max() < 0.5
    assert (rec["p_bar"] > -1.0).all() and (rec["u_v"] >= cfg.valves.min_v).all()
    # the same program again from where it ended: its first references are 20 mm away -> refused, no motion
    before = rig.pistons_mm()
    with pytest.raises(DaemonError, match="first references are not where the rig holds"):
        rig.run(prg)
    assert np.abs(rig.pistons_mm() - before).max() < 0.05
    # a valve-opening program without the supply confirmed: refused before anything moves
    hold = rig.pistons_mm()
    # +-12 % of half range: beyond any valve's dead band plus null offset (PLANT.md 1.3: <= 5 % + 2 %)
    pulses, starts = steps.pulse_program(cfg, "test pulses", hold, [[0.12, np.nan, np.nan], [-0.12, np.nan, np.nan]])
    with pytest.raises(DaemonError, match="confirm the air supply") as exc:
        _send(d, pulses)
    assert exc.value.code == "supply_not_confirmed"
    # a table that breaks a bound is refused naming the tick and axis (pneud validates, not the client)
    bad = P.move(cfg, "test move", hold, hold, 10.0, hold_s=0.2)
    table = np.column_stack([bad.q_ref_mm, bad.open_loop.astype(float), bad.valve_v])
    table[5, 0] = cfg.limits.soft_max_y_mm + 50.0
    with pytest.raises(DaemonError, match=r"tick 5 axis A is outside its window") as exc:
        d.client.call("program", {"name": "bad", "window_lo_mm": bad.window_lo_mm.tolist(),
                                  "window_hi_mm": bad.window_hi_mm.tolist(), "max_speed_mm_s": 50.0,
                                  "needs_supply": False}, [table.astype("<f8").tobytes()])
    assert exc.value.code == "bad_args"
    # open loop with the supply confirmed: valve A pulses, the recording shows the commanded volts and a
    # chamber-pressure response of the right sign
    rec = rig.run(pulses).arrays()
    half = 0.5 * (cfg.valves.max_v - cfg.valves.min_v)
    k0 = starts[0]
    assert rec["u_v"][k0 + 5, 0] == pytest.approx(cfg.valves.centre_v + 0.12 * half)
    dp1 = rec["p_bar"][k0 + 55, 0, 0] - rec["p_bar"][k0, 0, 0]
    dp2 = rec["p_bar"][starts[1] + 55, 0, 0] - rec["p_bar"][starts[1], 0, 0]
    assert dp1 * dp2 < 0.0 and min(abs(dp1), abs(dp2)) > 0.02  # one sign fills chamber A, the other empties it
    assert d.call("status")["state"] == "READY"
    # the release on travel reaches pneud's loop: with a 1 um slack and no compliance, valve A's pulse is cut
    # (centred) in the tick its piston has moved 2 um, and the rows say so; the program plays to its end
    slot = np.full((60, 3), np.nan)
    slot[:, 0] = 0.12
    cut, starts = steps.sequence_program(cfg, "test release", rig.pistons_mm(), [slot], release=(0.001, 0.0))
    rec = rig.run(cut).arrays()
    k0 = starts[0]
    released = np.flatnonzero(rec["released"][:, 0])
    assert rec["t_s"].shape[0] == cut.n and released.size and not rec["released"][:, 1:].any()
    k_cut = released[0]
    assert k0 < k_cut and released.tolist() == list(range(k_cut, k0 + 60))
    travel = np.abs(rec["q_mm"][:, 0] - rec["q_mm"][k0, 0])
    # the bound also lets the piston coast at the speed it had when the pulse began (a count moved in the
    # hold's last 10 ticks is 0.1 mm/s): the player's rule, from the recorded rows
    w = P_RT.SPEED_WINDOW_TICKS
    v0 = (rec["q_mm"][k0, 0] - rec["q_mm"][k0 - w, 0]) / (w * cfg.control.period_s)
    bound = 0.001 + abs(v0) * (np.arange(rec["q_mm"].shape[0]) - k0) * cfg.control.period_s
    assert travel[k_cut] > bound[k_cut] and travel[k_cut - 1] <= bound[k_cut - 1] + 1e-12
    np.testing.assert_array_equal(rec["u_v"][k_cut:k0 + 60, 0], cfg.valves.centre_v)
    assert rec["u_v"][k_cut - 1, 0] == pytest.approx(cfg.valves.centre_v + 0.12 * half)


def test_abort_stops_a_program_and_the_loop_holds(pneud, cfg, kin):
    d = _sim(pneud)
    q0 = np.asarray(d.call("status")["pistons_mm"])
    prg = P.move(cfg, "long hold", q0, q0, 10.0, hold_s=30.0)
    started = _send(d, prg)
    assert started["n"] == prg.n
    time.sleep(0.3)
    with pytest.raises(DaemonError, match="another program is playing"):
        _send(d, prg)
    d.call("abort")
    st = d.wait(lambda s: True, 5.0)
    t_end = time.monotonic() + 10.0
    while d.call("program_status")["active"] and time.monotonic() < t_end:
        time.sleep(0.02)
    info, frames = d.client.call_frames("program_record")
    assert info["result"] == "aborted" and 0 < info["rows"] < prg.n
    assert info["columns"] == REC_COLUMNS and len(frames[0]) == info["rows"] * REC_COLUMNS * 8
    assert d.call("status")["state"] == "READY" and st["homed"]
    # and the client side turns it into a stop of the identification
    rig = DaemonRig(d.client, cfg, kin, supply_confirmed=False, poll_s=0.01)
    q0 = rig.pistons_mm()
    long = P.move(cfg, "long hold", q0, q0, 10.0, hold_s=20.0)
    import threading
    from pneu.daemon.client import Client
    other = Client(d.endpoint, 5.0)  # `pneuctl abort` from another terminal: its own socket (REQ is not thread-safe)
    threading.Timer(0.5, lambda: other.call("abort")).start()
    with pytest.raises(ProgramAborted):
        rig.run(long)


def test_pneuctl_identify_through_pneud(pneud, tmp_path, capsys):
    """`pneuctl identify` without --sim: the steps' programs through pneud; the file lands in its state dir."""
    from pneu.cli.main import main
    d = _sim(pneud)
    rc = main(["identify", "--only", "sensors,valves", "--supply-on", "--endpoint", d.endpoint])
    out = capsys.readouterr()
    assert rc == 0, out.err
    assert "[1/3] sensors" in out.out and "[3/3] verify" in out.out
    from pneu import identified
    data = identified.load(d.state_dir / "identified.yaml")
    assert data["meta"]["hal"].startswith("pneud at ipc://")
    assert set(data) == {"meta", "sensors", "valves", "verification"}
    # the verification ran in pneud's loop: the nominal path twice, then the trusted valve values
    trials = data["verification"]["trials"]
    assert [t["groups"] for t in trials[:2]] == [[], []] and all(0.0 < t["rms_mm"] < 1.0 for t in trials)
    assert "pneud: controller values: nominal" in d.log_text() or "controller values: nominal" in d.log_text()
    # seed 2's valves (mismatched): the nulls within the issue's 0.01, as headless
    from pneu.sim.params import SimParams
    truth = SimParams(config.default(), "mismatched", 2).values
    assert np.abs(np.asarray(data["valves"]["null_offset"]) - truth["null_offset"]).max() < 0.01
    # the supply not confirmed: one line, exit 2, nothing moved (beyond the closed-loop hold's own wander
    # around the identified dead band, measured first: ~0.1 mm peak to peak on this rig)
    import time
    held = []
    for _ in range(10):
        held.append(d.call("status")["pistons_mm"])
        time.sleep(0.05)
    held = np.asarray(held)
    wander = float((held.max(axis=0) - held.min(axis=0)).max())
    assert main(["identify", "--only", "valves", "--endpoint", d.endpoint]) == 2
    assert "--supply-on" in capsys.readouterr().err
    after = np.asarray(d.call("status")["pistons_mm"])
    assert (np.maximum(after - held.max(axis=0), held.min(axis=0) - after)).max() < 0.05 + wander
