"""In-process tests of the daemon's parts: RT shim, protocol, safety trips, homing, time scaling, journal,
telemetry files. The loop is stepped by hand on the toy rig (virtual time), so every number is exact."""

from __future__ import annotations

import json
import os
import socket
import struct

import numpy as np
import pytest

from pneu.daemon import protocol as P
from pneu.daemon import rt
from pneu.daemon import shm as S
from pneu.daemon import telemetry
from pneu.daemon.fallback import FallbackController
from pneu.daemon.jobs import JobQueue
from pneu.daemon.loop import RtLoop
from pneu.daemon.moves import SmoothMove
from pneu.daemon.safety import SafetyMonitor
from pneu.daemon.states import Cmd, Fault, State, fault_message
from pneu.hal.base import Feedback
from toyrig import ToyRig


# ---------------------------------------------------------------------- rt shim
def test_absolute_sleep_wakes_after_deadline():
    lates = []
    for _ in range(20):
        deadline = rt.monotonic_ns() + 2_000_000
        rt.sleep_until_ns(deadline)
        lates.append(rt.monotonic_ns() - deadline)
    assert min(lates) >= 0  # never early
    # absolute, not relative: a deadline an hour in the past returns at once, where a relative sleep of the
    # difference would sleep an hour (the bound is 60 s so that no load on the machine can reach it)
    t0 = rt.monotonic_ns()
    rt.sleep_until_ns(t0 - 3_600_000_000_000)
    assert rt.monotonic_ns() - t0 < 60_000_000_000


def test_spin_wait_never_early_and_sleeps_most_of_the_wait():
    """wait_until_ns: never returns before the deadline; the spin covers only its last spin_ns (the
    process sleeps the rest: CPU time well below the wall time of the wait)."""
    import resource
    lates = []
    cpu0 = resource.getrusage(resource.RUSAGE_SELF)
    t0 = rt.monotonic_ns()
    for _ in range(20):
        deadline = rt.monotonic_ns() + 5_000_000
        rt.wait_until_ns(deadline, 300_000)
        lates.append(rt.monotonic_ns() - deadline)
    wall_s = (rt.monotonic_ns() - t0) * 1e-9
    cpu1 = resource.getrusage(resource.RUSAGE_SELF)
    cpu_s = (cpu1.ru_utime + cpu1.ru_stime) - (cpu0.ru_utime + cpu0.ru_stime)
    assert min(lates) >= 0
    # 0.3 of 5 ms spun: ~6 % of the wall time; a busy wait would be ~100 %, and load only lowers the CPU
    # share of the wall time (time spent descheduled is wall, not CPU), so it cannot make this flake
    assert cpu_s < 0.5 * wall_s
    t0 = rt.monotonic_ns()
    rt.wait_until_ns(t0 - 3_600_000_000_000, 300_000)  # an hour in the past: returns, does not sleep an hour
    assert rt.monotonic_ns() - t0 < 60_000_000_000


def test_avoid_cpu_keeps_the_process_off_the_loop_cpu():
    import multiprocessing as mp
    import os
    cpus = sorted(os.sched_getaffinity(0))
    ctx = mp.get_context("fork")
    q = ctx.Queue()

    def child():
        ok, msg = rt.avoid_cpu(cpus[-1])
        q.put((ok, sorted(os.sched_getaffinity(0)), msg))

    p = ctx.Process(target=child)
    p.start()
    ok, mask, msg = q.get(timeout=10)
    p.join(10)
    if len(cpus) == 1:
        assert not ok and mask == cpus  # nowhere else to go: it says so and stays
    else:
        assert ok and cpus[-1] not in mask and set(mask) == set(cpus[:-1]), msg


def test_sd_notify_datagram(tmp_path, monkeypatch):
    path = str(tmp_path / "notify")
    srv = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    srv.bind(path)
    monkeypatch.setenv("NOTIFY_SOCKET", path)
    assert rt.sd_notify("READY=1\nSTATUS=x")
    assert srv.recv(100) == b"READY=1\nSTATUS=x"
    srv.close()
    monkeypatch.delenv("NOTIFY_SOCKET")
    assert rt.sd_notify("WATCHDOG=1") is False
    monkeypatch.setenv("WATCHDOG_USEC", "4000000")
    monkeypatch.setenv("WATCHDOG_PID", str(os.getpid()))
    assert rt.watchdog_interval_s() == 2.0
    monkeypatch.setenv("WATCHDOG_PID", "1")
    assert rt.watchdog_interval_s() is None


# ---------------------------------------------------------------------- protocol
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
    with pytest.raises(P.ProtocolError) as exc:
        P.parse_request(body)
    assert exc.value.code == code


def test_protocol_roundtrip_and_ids():
    rid, cmd, args = P.parse_request(P.request("override", {"factor": 0.5}, rid=7))
    assert (rid, cmd, args) == (7, "override", {"factor": 0.5})
    with pytest.raises(P.ProtocolError) as exc:
        P.parse_request(b'{"v":1,"id":"abc","cmd":"nope"}')
    assert exc.value.rid == "abc"
    assert json.loads(P.reply_error("abc", "x", "y")) == {"v": 1, "id": "abc", "ok": False,
                                                           "error": {"code": "x", "message": "y"}}


# ---------------------------------------------------------------------- safety
def _fb(y, p=3.0, counts=None):
    fb = Feedback()
    fb.pistons_mm[:] = y
    fb.pressures_bar[:] = p
    fb.counts[:] = counts if counts is not None else np.round(np.asarray(y) * 1000)
    return fb


def test_following_error_limit_grows_with_speed(cfg):
    s = SafetyMonitor(cfg)
    y = np.array([200.0, 200.0, 200.0])
    qd = np.array([0.0, 100.0, 0.0])
    limit_b = cfg.limits.following_error_min_mm + cfg.limits.following_error_per_mm_s * 100.0  # 3 + 5 = 8 mm
    ok = y + np.array([2.99, limit_b - 0.01, 0.0])
    assert s.tracking(y, ok, qd) == 0
    bad = y + np.array([0.0, limit_b + 0.01, 0.0])
    assert s.tracking(y, bad, qd) == Fault.FOLLOWING_ERROR
    assert s.axis == 1 and s.value == pytest.approx(limit_b + 0.01) and s.limit == pytest.approx(limit_b)
    assert "axis B: 8.01 mm > limit 8.00 mm" in fault_message(Fault.FOLLOWING_ERROR, s.axis, s.value, s.limit)
    assert s.tracking(y, y + np.array([0.0, 0.0, 3.01]), qd) == Fault.FOLLOWING_ERROR and s.axis == 2


def test_soft_limits_pressure_and_encoder_plausibility(cfg):
    s = SafetyMonitor(cfg)
    y = np.array([100.0, 496.0, 100.0])
    assert s.tracking(y, y, np.zeros(3)) == Fault.SOFT_LIMIT and s.axis == 1 and s.limit == 495.0
    assert s.tracking(y, y, np.zeros(3), soft_limits=False) == 0
    centre = np.full(3, 5.0)
    assert s.sensors(_fb([100, 100, 100]), centre, 1e-3) == 0
    fb = _fb([100, 100, 100])
    fb.pressures_bar[2, 1] = 9.9  # SDE1 saturating: more than a 6 bar supply can give
    assert s.sensors(fb, centre, 1e-3) == Fault.PRESSURE and s.axis == 2 and s.value == pytest.approx(9.9)
    s.reset()
    assert s.sensors(_fb([100, 100, 100]), centre, 1e-3) == 0
    assert s.sensors(_fb([100, 102.5, 100]), centre, 1e-3) == Fault.ENCODER_JUMP and s.axis == 1
    s.reset()
    drive = np.array([5.0, 5.0, 9.0])  # C driven 4 V off centre
    fb = _fb([100, 100, 100])
    ticks = 0
    while s.sensors(fb, drive, 1e-3) == 0:
        ticks += 1
        assert ticks < 1000
    # no count change on C for frozen_time_s (150 ms) with the valve 4 V open
    assert s.axis == 2 and ticks == int(round(cfg.daemon.frozen_time_s / 1e-3))


def test_safety_check_order_nan_low_reading_and_late_tick_jump(cfg):
    """The combined per-tick check (one kernel call): a NaN reading is named before a low one, a low one
    before a high one; the encoder-jump limit is a speed (a 3-period gap allows three times the step);
    following error only when ``track``."""
    s = SafetyMonitor(cfg)
    centre = np.full(3, 5.0)
    z = np.zeros(3)
    fb = _fb([100, 100, 100])
    fb.pressures_bar[0, 0] = -3.0
    fb.pressures_bar[1, 1] = np.nan
    assert s.check(fb, centre, 1e-3, fb.pistons_mm, z, True) == Fault.PRESSURE and s.axis == 1
    fb.pressures_bar[1, 1] = 9.0
    assert s.check(fb, centre, 1e-3, fb.pistons_mm, z, True) == Fault.PRESSURE
    assert s.axis == 0 and s.value == -3.0 and s.limit == cfg.daemon.pressure_min_bar
    s.reset()
    assert s.check(_fb([100, 100, 100]), centre, 1e-3, z + 100, z, True) == 0
    step = 2.5 * cfg.daemon.encoder_jump_mm
    assert s.check(_fb([100, 100 + step, 100]), centre, 3e-3, z + 100, z, False) == 0  # 3 periods: allowed
    ref_far = np.array([100.0, 100 + step, 100 + cfg.limits.following_error_min_mm + 0.5])
    fb = _fb([100, 100 + step, 100])
    assert s.check(fb, centre, 1e-3, ref_far, z, False) == 0  # not tracking: no FERROR
    assert s.check(fb, centre, 1e-3, ref_far, z, True) == Fault.FOLLOWING_ERROR and s.axis == 2


# ---------------------------------------------------------------------- moves
def test_smooth_move_is_rest_to_rest_at_the_requested_peak_speed():
    m = SmoothMove()
    T = m.start([100.0, 200.0, 300.0], [160.0, 200.0, 270.0], peak_speed_mm_s=60.0)
    assert T == pytest.approx(1.875 * 60.0 / 60.0)
    q, qd, qdd = np.zeros(3), np.zeros(3), np.zeros(3)
    vmax = 0.0
    while m.sample(1e-3, q, qd, qdd):
        vmax = max(vmax, np.abs(qd).max())
    assert np.allclose(q, [160.0, 200.0, 270.0]) and np.allclose(qd, 0.0) and np.allclose(qdd, 0.0)
    assert vmax == pytest.approx(60.0, rel=1e-3)


# ---------------------------------------------------------------------- the loop, stepped by hand
class Stepper:
    def __init__(self, cfg, kin, rig):
        self.sh = S.Shared(1 << 15, 1 << 15)
        self.rig = rig
        rig.start()
        self.loop = RtLoop(cfg, kin, self.sh, rig, FallbackController(cfg), True)

    def cmd(self, c, *args):
        self.sh.args[:len(args)] = args
        self.sh.ctl[S.CTL_CMD_CODE] = c
        self.sh.ctl[S.CTL_CMD_SEQ] += 1
        self.step()
        return int(self.sh.ctl[S.CTL_CMD_RESULT])

    def step(self, n=1):
        for _ in range(n):
            self.loop.t_s += 1e-3
            self.loop.step(1e-3, 0)

    def until(self, pred, limit=200_000):
        for i in range(limit):
            if pred():
                return i
            self.step()
        raise AssertionError("condition not reached")


def test_homing_finds_the_encoder_zeros_from_a_random_offset(cfg, kin):
    rig = ToyRig(cfg, seed=11)
    st = Stepper(cfg, kin, rig)
    assert st.cmd(Cmd.ENABLE) == 2  # Refusal.NOT_HOMED: no closed loop before homing
    assert st.cmd(Cmd.HOME) == 0 and st.loop.state is State.HOMING
    st.until(lambda: st.loop.state is not State.HOMING)
    assert st.loop.state is State.READY and st.loop.homed
    # y = 0 is the upper stop: the zero counts are exactly the rig's hidden offsets (+- 1 count)
    assert np.abs(rig.zero_counts - rig.offset_counts).max() <= 1
    assert np.allclose(st.loop.homing.measured_stroke_mm, 500.0, atol=0.01)
    st.until(lambda: not st.loop.move.active)
    st.step(500)
    assert np.abs(rig.feedback.pistons_mm - st.loop.park_q).max() < 0.5  # parked above the bed centre
    assert np.abs(rig.y - st.loop.park_q).max() < 0.5


def test_homing_refuses_a_stall_that_is_not_an_end_stop(cfg, kin):
    rig = ToyRig(cfg, seed=2)
    orig = rig._advance

    def jammed(dt):  # axis B jams at y = 470 on its way down: a stall, but not the lower stop
        orig(dt)
        if rig.y[1] > 470.0:
            rig.y[1] = 470.0
            rig.v[1] = 0.0
    rig._advance = jammed
    st = Stepper(cfg, kin, rig)
    st.cmd(Cmd.HOME)
    st.until(lambda: st.loop.state is not State.HOMING)
    status = st.sh.status_dict()
    assert st.loop.state is State.FAULT and not st.loop.homed
    assert status["fault_code"] == Fault.HOMING and status["fault_axis"] == 1
    msg = fault_message(int(status["fault_code"]), 1, status["fault_value"], status["fault_limit"])
    assert msg == "homing: axis B stroke measured 470.00 mm between its stops, not the configured stroke"
    assert (rig.u == 5.0).all()  # safe in the same tick
    assert st.cmd(Cmd.START, 1) == 1  # WRONG_STATE: latched until reset
    assert st.cmd(Cmd.RESET) == 0 and st.loop.state is State.SAFE


def _load_path(st, q0, n=6000, speed=30.0):
    """A straight piston-space path of n samples from q0 (axis A moving), written into the shared ring."""
    t = np.arange(n) * 1e-3
    T = t[-1]
    s = t / T
    pos = s ** 3 * (10 - 15 * s + 6 * s * s)
    vel = 30 * s * s * (1 - s) ** 2 / T
    dist = speed * T / 1.875
    sh = st.sh
    sh.traj[:n] = 0.0
    sh.traj[:n, 0:3] = q0
    sh.traj[:n, 0] = q0[0] + dist * pos
    sh.traj[:n, 3] = dist * vel
    sh.traj[:n, 9] = 1.0
    sh.traj[:n, 10] = 0.0
    sh.ctl[S.CTL_TRAJ_TOTAL] = n
    sh.ctl[S.CTL_TRAJ_WRITTEN] = n
    sh.ctl[S.CTL_TRAJ_ID] = 1
    return sh.traj[:n, 0].copy()


def test_pause_decelerates_along_the_path_and_resume_continues(cfg, kin):
    rig = ToyRig(cfg, seed=4)
    st = Stepper(cfg, kin, rig)
    st.cmd(Cmd.HOME)
    st.until(lambda: st.loop.state is State.READY and not st.loop.move.active)
    q0 = st.loop.q_ref.copy()
    path = _load_path(st, q0)
    assert st.cmd(Cmd.START, 1) == 0 and st.loop.state is State.PRINTING
    st.step(2000)
    assert st.cmd(Cmd.PAUSE) == 0 and st.loop.state is State.PAUSED
    idx, rates, ref = [], [], []
    for _ in range(600):
        st.step()
        idx.append(st.loop.index)
        rates.append(st.loop.rate)
        ref.append(st.loop.q_ref[0])
    rates = np.array(rates)
    # the rate ramps 1 -> 0 smoothly in pause_ramp_s, monotonically; the index stops, never reverses
    assert rates[-1] == 0.0 and np.all(np.diff(rates) <= 1e-12)
    ramp_ticks = int(np.argmax(rates == 0.0))
    assert abs(ramp_ticks - cfg.daemon.pause_ramp_s * 1000) <= 2
    assert np.all(np.diff(idx) >= 0) and idx[-1] == idx[-100]
    # the held reference is a point of the path, at the (fractional) index reached
    k = int(idx[-1])
    assert path[k] <= ref[-1] <= path[k + 1] + 1e-12
    assert st.loop.extrude is False
    assert st.cmd(Cmd.RESUME) == 0
    st.sh.traj[3000:, 10] = 1.0  # a layer change at sample 3000: tags switch at it, never interpolated
    layers = []
    while st.loop.state is not State.READY:
        st.step()
        layers.append(st.loop.layer)
    assert set(layers) == {0.0, 1.0} and np.all(np.diff(layers) >= 0)
    assert st.sh.ctl[S.CTL_DONE_RESULT] == 1 and st.sh.ctl[S.CTL_DONE_ID] == 1
    assert st.loop.q_ref[0] == pytest.approx(path[-1])


def test_abort_stops_extrusion_at_once_and_holds(cfg, kin):
    rig = ToyRig(cfg, seed=5)
    st = Stepper(cfg, kin, rig)
    st.cmd(Cmd.HOME)
    st.until(lambda: st.loop.state is State.READY and not st.loop.move.active)
    _load_path(st, st.loop.q_ref.copy())
    st.cmd(Cmd.START, 1)
    st.step(1500)
    assert rig.extruder is True
    st.cmd(Cmd.ABORT)
    assert rig.extruder is False  # the aborting tick already switched it off
    st.until(lambda: st.loop.state is State.READY, 2000)
    assert st.sh.ctl[S.CTL_DONE_RESULT] == 2
    held = st.loop.q_ref.copy()
    st.step(300)
    assert np.array_equal(st.loop.q_ref, held)


def test_start_refused_away_from_the_path_start(cfg, kin):
    rig = ToyRig(cfg, seed=6)
    st = Stepper(cfg, kin, rig)
    st.cmd(Cmd.HOME)
    st.until(lambda: st.loop.state is State.READY and not st.loop.move.active)
    _load_path(st, st.loop.q_ref + np.array([0.0, 5.0, 0.0]))
    assert st.cmd(Cmd.START, 1) == 4  # NOT_AT_START: the API must prepend an approach move
    assert st.loop.state is State.READY


def test_injected_faults_trip_within_ticks_and_centre_valves(cfg, kin):
    rig = ToyRig(cfg, seed=7)
    st = Stepper(cfg, kin, rig)
    st.cmd(Cmd.HOME)
    st.until(lambda: st.loop.state is State.READY and not st.loop.move.active)
    rig.jump_mm = 3.0
    st.step()
    assert st.loop.state is State.FAULT and st.sh.status_dict()["fault_code"] == Fault.ENCODER_JUMP
    assert (rig.u == 5.0).all() and not st.loop.homed  # a jumped encoder voids the zero
    rig.jump_mm = 0.0
    st.cmd(Cmd.RESET)
    rig.pressure_override = -0.9  # open-circuit sensor reads below any possible gauge pressure
    st.step()
    assert st.loop.state is State.FAULT and st.sh.status_dict()["fault_code"] == Fault.PRESSURE


# ---------------------------------------------------------------------- journal and telemetry files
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
    nf = len(S.TEL_FIELDS)
    rows = np.zeros((10, nf))
    rows[:, 0] = np.arange(10)
    rows[:, S.T["layer"]] = [0] * 5 + [1] * 5
    w.append(rows)
    rows2 = np.zeros((5, nf))
    rows2[:, 0] = [13, 14, 15, 16, 17]  # 10, 11, 12 were lost
    rows2[:, S.T["layer"]] = 1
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


def test_percentiles_from_histogram():
    h = np.zeros(S.HIST_BINS, dtype=np.int64)
    h[10] = 990
    h[200] = 9
    h[S.HIST_BINS - 1] = 1
    p = S.percentiles_us(h)
    assert p == {"p50": 11.0, "p99": 11.0, "p99.9": 201.0}  # 999 of 1000 samples are <= 200 us
    assert S.percentiles_us(np.zeros(S.HIST_BINS, dtype=np.int64))["p50"] is None


def test_plot_run_writes_the_four_thesis_figures(tmp_path, capsys):
    from pneu.cli.main import main as pneuctl
    path = tmp_path / "run.tel"
    w = telemetry.TelemetryWriter(path, 1e-3, {"id": 1, "name": "t"})
    n = 500
    rows = np.zeros((n, len(S.TEL_FIELDS)))
    rows[:, 0] = np.arange(n)
    rows[:, 1] = np.arange(n) * 1e-3
    for k, ax in enumerate("abc"):
        rows[:, S.T[f"q_ref_{ax}"]] = 243.0 + 10 * np.sin(np.arange(n) * 1e-2 + k)
        rows[:, S.T[f"y_{ax}"]] = rows[:, S.T[f"q_ref_{ax}"]] - 0.1
        rows[:, S.T[f"u_{ax}"]] = 5.0
    w.append(rows)
    w.close()
    assert pneuctl(["plot-run", str(path), "--out", str(tmp_path / "p")]) == 0
    names = sorted(p.name for p in (tmp_path / "p").iterdir())
    assert names == ["fig_6_70_axis_A.png", "fig_6_71_axis_B.png", "fig_6_72_axis_C.png", "fig_6_73_end_effector.png"]
    assert all((tmp_path / "p" / nm).stat().st_size > 10_000 for nm in names)
    assert pneuctl(["plot-run", str(tmp_path / "missing.tel")]) == 2


def test_loop_crash_path_centres_the_valves(cfg, monkeypatch):
    """rt_main in this process on a HAL that throws a bug mid-homing: outputs safe, HAL closed, cause kept."""
    import gc
    import signal as sig
    from pneu.daemon.loop import rt_main
    from toyrig import CrashingRig

    sh = S.Shared(1 << 12, 1 << 12)
    sh.args[0] = 0
    sh.ctl[S.CTL_CMD_CODE] = Cmd.HOME
    sh.ctl[S.CTL_CMD_SEQ] = 1
    CrashingRig.instances.clear()
    old_int, old_term = sig.getsignal(sig.SIGINT), sig.getsignal(sig.SIGTERM)
    try:
        rt_main(cfg, sh, "toyrig:CrashingRig", {"clock": "virtual"}, True, os.getppid(), "fallback")
    finally:
        sig.signal(sig.SIGINT, old_int)
        sig.signal(sig.SIGTERM, old_term)
        gc.unfreeze()
        gc.enable()
    rig = CrashingRig.instances[-1]
    assert rig.writes > CrashingRig.crash_after  # it really was driving (homing) when it crashed
    assert (rig.u == 5.0).all() and rig.extruder is False and rig.state.value == "closed"
    assert sh.status[S.S["state"]] == State.FAULT and sh.status[S.S["fault_code"]] == Fault.INTERNAL
    assert sh.ctl[S.CTL_RT_RUNNING] == 0


def test_fault_messages_of_the_chamber_model_rules_say_bar_not_mm():
    """The envelope rules of pneu.daemon.plausibility report pressure evidence: a stuck spool with a
    negative limit (bar), a lost supply with the chamber named; the older rules keep their texts."""
    m = fault_message(Fault.VALVE_STUCK, 1, 0.62, -0.08)
    assert "axis B" in m and "0.620 bar" in m and "limit 0.080 bar" in m and " mm" not in m
    assert "2.05 mm" in fault_message(Fault.VALVE_STUCK, 2, 2.05, 2.0)
    m = fault_message(Fault.SUPPLY_LOST, 2, 0.125, 1.0)
    assert "chamber P2 of axis C fell 0.125 bar" in m
    assert "fell 0.090 bar within a few ticks, to 4.10 bar" in fault_message(Fault.SUPPLY_LOST, -1, 4.1, -0.09)
    assert "below 3.90 bar" in fault_message(Fault.SUPPLY_LOST, -1, 3.8, 3.9)


def test_plausibility_worst_margins_are_the_path_maxima_in_the_status_block(cfg, kin):
    """The loop's checker keeps each check's worst margin of the path in the status block (zeroed when
    the path starts): exactly the maximum of its per-tick ``margins`` over the path's ticks."""
    import pneu.daemon.loop as loop_mod
    from pneu.daemon import plausibility
    from pneu.daemon.headless import run_headless
    from pneu.daemon.states import MARGIN_NAMES
    from pneu.planning import samples
    from pneu.sim.backend import SimHal

    seen = []
    made = []

    class Recording(plausibility.Plausibility):
        def __init__(self, c):
            super().__init__(c)
            made.append(self)

        def check(self, *a):
            code = super().check(*a)
            seen.append(self.margins.copy())
            return code

    orig = loop_mod.Plausibility
    loop_mod.Plausibility = Recording
    try:
        hal = SimHal(cfg, profile="hard", seed=2, clock="virtual", start="home")
        res = run_headless(samples.load("circle", cfg), hal, cfg, kin)
    finally:
        loop_mod.Plausibility = orig
    assert not res.faults
    worst = made[-1].worst
    assert worst.shape == (len(MARGIN_NAMES),)
    assert np.array_equal(worst, np.max(seen, axis=0))  # the checks run on the path's ticks only
    assert 0.2 < worst.max() < 1.0  # a hard-profile print comes near several thresholds, trips none
