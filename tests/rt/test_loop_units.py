"""In-process tests of what runs every tick: the RT shim, safety checks, homing, time scaling along the
path, faults, plausibility margins. The loop is stepped by hand on the toy rig (virtual time), so every
number is exact."""

from __future__ import annotations

import os
import socket

import numpy as np
import pytest

from pneu.control.fallback import FallbackController
from pneu.hal.base import Feedback
from pneu.rt import linux
from pneu.rt import shm
from pneu.rt.loop import RtLoop
from pneu.rt.safety import SafetyMonitor
from pneu.rt.states import Cmd, Fault, State, fault_message
from toyrig import ToyRig


def test_absolute_sleep_wakes_after_deadline():
    lates = []
    for _ in range(20):
        deadline = linux.monotonic_ns() + 2_000_000
        linux.sleep_until_ns(deadline)
        lates.append(linux.monotonic_ns() - deadline)
    assert min(lates) >= 0  # never early
    # absolute, not relative: a deadline an hour in the past returns at once, where a relative sleep of the
    # difference would sleep an hour (the bound is 60 s so that no load on the machine can reach it)
    t0 = linux.monotonic_ns()
    linux.sleep_until_ns(t0 - 3_600_000_000_000)
    assert linux.monotonic_ns() - t0 < 60_000_000_000


def test_spin_wait_never_early_and_sleeps_most_of_the_wait():
    """wait_until_ns: never returns before the deadline; the spin covers only its last spin_ns (the
    process sleeps the rest: CPU time well below the wall time of the wait)."""
    import resource
    lates = []
    cpu0 = resource.getrusage(resource.RUSAGE_SELF)
    t0 = linux.monotonic_ns()
    for _ in range(20):
        deadline = linux.monotonic_ns() + 5_000_000
        linux.wait_until_ns(deadline, 300_000)
        lates.append(linux.monotonic_ns() - deadline)
    wall_s = (linux.monotonic_ns() - t0) * 1e-9
    cpu1 = resource.getrusage(resource.RUSAGE_SELF)
    cpu_s = (cpu1.ru_utime + cpu1.ru_stime) - (cpu0.ru_utime + cpu0.ru_stime)
    assert min(lates) >= 0
    # 0.3 of 5 ms spun: ~6 % of the wall time; a busy wait would be ~100 %, and load only lowers the CPU
    # share of the wall time (time spent descheduled is wall, not CPU), so it cannot make this flake
    assert cpu_s < 0.5 * wall_s
    t0 = linux.monotonic_ns()
    linux.wait_until_ns(t0 - 3_600_000_000_000, 300_000)  # an hour in the past: returns, does not sleep an hour
    assert linux.monotonic_ns() - t0 < 60_000_000_000


def test_avoid_cpu_keeps_the_process_off_the_loop_cpu():
    import multiprocessing as mp
    import os
    cpus = sorted(os.sched_getaffinity(0))
    ctx = mp.get_context("fork")
    q = ctx.Queue()

    def child():
        ok, msg = linux.avoid_cpu(cpus[-1])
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
    assert linux.sd_notify("READY=1\nSTATUS=x")
    assert srv.recv(100) == b"READY=1\nSTATUS=x"
    srv.close()
    monkeypatch.delenv("NOTIFY_SOCKET")
    assert linux.sd_notify("WATCHDOG=1") is False
    monkeypatch.setenv("WATCHDOG_USEC", "4000000")
    monkeypatch.setenv("WATCHDOG_PID", str(os.getpid()))
    assert linux.watchdog_interval_s() == 2.0
    monkeypatch.setenv("WATCHDOG_PID", "1")
    assert linux.watchdog_interval_s() is None


def _fb(y, p=3.0, counts=None):
    fb = Feedback()
    fb.pistons_mm[:] = y
    fb.pressures_bar[:] = p
    fb.counts[:] = counts if counts is not None else np.round(np.asarray(y) * 1000)
    return fb


def test_following_error_limit_grows_with_speed(cfg):
    cfg = cfg.with_overrides({"limits": {"following_error_min_mm": 3.0}})  # a number: used as configured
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
    assert s.sensors(_fb([100, 100, 100]), 1e-3) == 0
    fb = _fb([100, 100, 100])
    fb.pressures_bar[2, 1] = 9.9  # SDE1 saturating: more than a 6 bar supply can give
    assert s.sensors(fb, 1e-3) == Fault.PRESSURE and s.axis == 2 and s.value == pytest.approx(9.9)
    s.reset()
    assert s.sensors(_fb([100, 100, 100]), 1e-3) == 0
    assert s.sensors(_fb([100, 102.5, 100]), 1e-3) == Fault.ENCODER_JUMP and s.axis == 1
    s.reset()
    fb = _fb([100, 100, 100])
    # a counter standing still is not this monitor's business: the frozen-encoder rules are the
    # plausibility checks' alone (one rule set, pneu.rt.plausibility), whatever the valves do
    assert all(s.sensors(fb, 1e-3) == 0 for _ in range(1000))


def test_safety_check_order_nan_low_reading_and_late_tick_jump(cfg):
    """The combined per-tick check (one kernel call): a NaN reading is named before a low one, a low one
    before a high one; the encoder-jump limit is a speed (a 3-period gap allows three times the step);
    following error only when ``track``."""
    s = SafetyMonitor(cfg)
    z = np.zeros(3)
    fb = _fb([100, 100, 100])
    fb.pressures_bar[0, 0] = -3.0
    fb.pressures_bar[1, 1] = np.nan
    assert s.check(fb, 1e-3, fb.pistons_mm, z, True) == Fault.PRESSURE and s.axis == 1
    fb.pressures_bar[1, 1] = 9.0
    assert s.check(fb, 1e-3, fb.pistons_mm, z, True) == Fault.PRESSURE
    assert s.axis == 0 and s.value == -3.0 and s.limit == cfg.safety.pressure_min_bar
    s.reset()
    assert s.check(_fb([100, 100, 100]), 1e-3, z + 100, z, True) == 0
    step = 2.5 * cfg.safety.encoder_jump_mm
    assert s.check(_fb([100, 100 + step, 100]), 3e-3, z + 100, z, False) == 0  # 3 periods: allowed
    ref_far = np.array([100.0, 100 + step, 100 + s.fe_min_mm + 0.5])
    fb = _fb([100, 100 + step, 100])
    assert s.check(fb, 1e-3, ref_far, z, False) == 0  # not tracking: no FERROR
    assert s.check(fb, 1e-3, ref_far, z, True) == Fault.FOLLOWING_ERROR and s.axis == 2


def test_encoder_jump_bound_spans_the_samples_own_timestamps(cfg):
    """A process held up between waking and reading gets feedback 4 ms after the previous sample on a
    1 ms wake-to-wake dt: the counter ran on meanwhile, so the bound is 2 m/s times the samples' interval,
    while a sample 1 ms after the previous one keeps the one-period bound."""
    s = SafetyMonitor(cfg)
    z = np.zeros(3)
    jump = cfg.safety.encoder_jump_mm
    fb = _fb([100, 100, 100])
    fb.t_s = 10.000
    assert s.check(fb, 1e-3, z + 100, z, False) == 0
    fb = _fb([100, 100 + 3.5 * jump, 100])
    fb.t_s = 10.004
    assert s.check(fb, 1e-3, z + 100, z, False) == 0
    fb = _fb([100, 100 + 5.0 * jump, 100])  # 1.5 jumps in the next 1 ms: a step no piston makes
    fb.t_s = 10.005
    assert s.check(fb, 1e-3, z + 100, z, False) == Fault.ENCODER_JUMP
    assert s.axis == 1 and s.value == pytest.approx(1.5 * jump) and s.limit == pytest.approx(jump)



class Stepper:
    def __init__(self, cfg, kin, rig):
        self.sh = shm.Shared(1 << 15, 1 << 15)
        self.rig = rig
        rig.start()
        self.loop = RtLoop(cfg, kin, self.sh, rig, FallbackController(cfg), True)

    def cmd(self, c, *args):
        self.sh.args[:len(args)] = args
        self.sh.ctl[shm.CTL_CMD_CODE] = c
        self.sh.ctl[shm.CTL_CMD_SEQ] += 1
        self.step()
        return int(self.sh.ctl[shm.CTL_CMD_RESULT])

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


def _homed(cfg, kin, seed: int):
    """A toy rig and its stepped loop, homed and parked (READY, no move left)."""
    rig = ToyRig(cfg, seed=seed)
    st = Stepper(cfg, kin, rig)
    st.cmd(Cmd.HOME)
    st.until(lambda: st.loop.state is State.READY and not st.loop.move.active)
    return rig, st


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
    sh.ctl[shm.CTL_TRAJ_TOTAL] = n
    sh.ctl[shm.CTL_TRAJ_WRITTEN] = n
    sh.ctl[shm.CTL_TRAJ_ID] = 1
    return sh.traj[:n, 0].copy()


def test_pause_decelerates_along_the_path_and_resume_continues(cfg, kin):
    rig, st = _homed(cfg, kin, seed=4)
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
    assert abs(ramp_ticks - cfg.motion.pause_ramp_s * 1000) <= 2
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
    assert st.sh.ctl[shm.CTL_DONE_RESULT] == 1 and st.sh.ctl[shm.CTL_DONE_ID] == 1
    assert st.loop.q_ref[0] == pytest.approx(path[-1])


def test_abort_stops_extrusion_at_once_and_holds(cfg, kin):
    rig, st = _homed(cfg, kin, seed=5)
    _load_path(st, st.loop.q_ref.copy())
    st.cmd(Cmd.START, 1)
    st.step(1500)
    assert rig.extruder is True
    st.cmd(Cmd.ABORT)
    assert rig.extruder is False  # the aborting tick already switched it off
    st.until(lambda: st.loop.state is State.READY, 2000)
    assert st.sh.ctl[shm.CTL_DONE_RESULT] == 2
    held = st.loop.q_ref.copy()
    st.step(300)
    assert np.array_equal(st.loop.q_ref, held)


def test_start_refused_away_from_the_path_start(cfg, kin):
    rig, st = _homed(cfg, kin, seed=6)
    _load_path(st, st.loop.q_ref + np.array([0.0, 5.0, 0.0]))
    assert st.cmd(Cmd.START, 1) == 4  # NOT_AT_START: the API must prepend an approach move
    assert st.loop.state is State.READY


def test_injected_faults_trip_within_ticks_and_centre_valves(cfg, kin):
    rig, st = _homed(cfg, kin, seed=7)
    rig.jump_mm = 3.0
    st.step()
    assert st.loop.state is State.FAULT and st.sh.status_dict()["fault_code"] == Fault.ENCODER_JUMP
    assert (rig.u == 5.0).all() and not st.loop.homed  # a jumped encoder voids the zero
    rig.jump_mm = 0.0
    st.cmd(Cmd.RESET)
    rig.pressure_override = -0.9  # open-circuit sensor reads below any possible gauge pressure
    st.step()
    assert st.loop.state is State.FAULT and st.sh.status_dict()["fault_code"] == Fault.PRESSURE


def test_percentiles_from_histogram():
    h = np.zeros(shm.HIST_BINS, dtype=np.int64)
    h[10] = 990
    h[200] = 9
    h[shm.HIST_BINS - 1] = 1
    p = shm.percentiles_us(h)
    assert p == {"p50": 11.0, "p99": 11.0, "p99.9": 201.0}  # 999 of 1000 samples are <= 200 us
    assert shm.percentiles_us(np.zeros(shm.HIST_BINS, dtype=np.int64))["p50"] is None


def test_fault_messages_name_the_rule_that_tripped():
    """Where one fault code has several rules, the evidence names the rule (FaultRule) and the chamber:
    the envelope rules and the saturated-command backstop of pneu.rt.plausibility report pressure evidence in bar."""
    from pneu.rt.states import FaultRule
    m = fault_message(Fault.VALVE_STUCK, 1, 0.62, 0.08, FaultRule.CHAMBER_MODEL)
    assert "axis B" in m and "0.620 bar" in m and "limit 0.080 bar" in m and " mm" not in m
    m = fault_message(Fault.VALVE_STUCK, 2, 0.412, 0.315, FaultRule.SATURATED_COMMAND)
    assert "axis C" in m and "fell 0.412 bar" in m and "limit 0.315 bar" in m and " mm" not in m
    m = fault_message(Fault.SUPPLY_LOST, 2, 0.125, 0.08, FaultRule.CHAMBER_MODEL, chamber=1)
    assert "chamber P2 of axis C fell 0.125 bar" in m
    assert "fell 0.090 bar within a few ticks, to 4.10 bar" in fault_message(Fault.SUPPLY_LOST, -1, 4.1, 0.09,
                                                                             FaultRule.MEAN_DROP)
    assert "below 3.90 bar" in fault_message(Fault.SUPPLY_LOST, -1, 3.8, 3.9, FaultRule.MEAN_FALL)
    m = fault_message(Fault.SUPPLY_LOST, -1, 0.11, 0.09, FaultRule.COMMON_MODE)
    assert "two or more axes fell 0.110 bar short (summed, limit 0.090 bar)" in m
    assert "(P1)" in fault_message(Fault.PRESSURE_STUCK, 0, 10, 10, chamber=0)


def test_plausibility_worst_margins_are_the_path_maxima_in_the_status_block(cfg, kin):
    """The loop's checker keeps each check's worst margin of the path in the status block (zeroed when
    the path starts): exactly the maximum of its per-tick ``margins`` over the path's ticks."""
    import pneu.rt.loop as loop_mod
    from pneu.rt import plausibility
    from pneu.rt.headless import run_headless
    from pneu.rt.states import MARGIN_NAMES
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


def test_pause_and_resume_ramps_scale_the_sampled_path_by_the_smoothstep_rate(cfg, kin):
    """Through a pause and a resume, every tick's reference is sample_path at the advanced index: q' r
    and q'' r^2 + q' r' with r the smoothstep from 1 to 0 (and back) over motion.pause_ramp_s per unit of
    rate. The path's q'' column is 0 here, so q''_ref is q' r' alone."""
    rig, st = _homed(cfg, kin, seed=4)
    path = _load_path(st, st.loop.q_ref.copy())
    qd_path = st.sh.traj[:6000, 3].copy()
    assert st.cmd(Cmd.START, 1) == 0
    st.step(1999)
    assert st.loop.index == 2000.0  # rate 1: one sample per tick
    ramp_s, dt = cfg.motion.pause_ramp_s, 1e-3
    ticks = int(round(ramp_s / dt))

    def check(j, r_from, r_to):
        s = min(j * dt / ramp_s, 1.0)
        rate = r_from + (r_to - r_from) * s * s * (3 - 2 * s)
        rate_dot = (r_to - r_from) * 6 * s * (1 - s) / ramp_s if s < 1.0 else 0.0
        loop = st.loop
        k = int(loop.index)
        f = loop.index - k
        qd = qd_path[k] + (qd_path[k + 1] - qd_path[k]) * f
        assert loop.rate == pytest.approx(rate, abs=1e-12) and loop.rate_dot == pytest.approx(rate_dot, abs=1e-9)
        assert loop.q_ref[0] == pytest.approx(path[k] + (path[k + 1] - path[k]) * f, abs=1e-9)
        assert loop.qd_ref[0] == pytest.approx(qd * rate, abs=1e-9)
        assert loop.qdd_ref[0] == pytest.approx(qd * rate_dot, abs=1e-9)

    start = st.loop.index
    st.cmd(Cmd.PAUSE)  # the pausing tick is ramp tick 1
    check(1, 1.0, 0.0)
    for j in range(2, ticks + 1):
        st.step()
        check(j, 1.0, 0.0)
    assert st.loop.rate == 0.0 and st.loop.qd_ref[0] == 0.0
    # the index advanced by the sum of the ramp's rates, j = 1..N: N - sum(3 s^2 - 2 s^3) = N / 2 - 1 / 2
    assert st.loop.index - start == pytest.approx(ticks / 2 - 0.5, abs=1e-9)
    held = st.loop.index
    st.step(50)
    assert st.loop.index == held
    st.cmd(Cmd.RESUME)
    check(1, 0.0, 1.0)
    for j in range(2, ticks // 2 + 1):
        st.step()
        check(j, 0.0, 1.0)
    assert st.loop.rate == pytest.approx(0.5, abs=1e-12)  # the midpoint of the resume ramp
    assert st.loop.rate_dot == pytest.approx(1.5 / ramp_s, abs=1e-9)


def test_a_path_ring_that_runs_dry_trips_underrun_with_valves_centred(cfg, kin):
    rig, st = _homed(cfg, kin, seed=8)
    _load_path(st, st.loop.q_ref.copy())
    st.sh.ctl[shm.CTL_TRAJ_WRITTEN] = 100  # the streamer fell behind: 100 of 6000 samples in the ring
    assert st.cmd(Cmd.START, 1) == 0
    st.step(97)
    assert st.loop.state is State.PRINTING and st.loop.index == 98.0 and rig.extruder
    st.step()  # index 99: the sample after it (100) is not written
    s = st.sh.status_dict()
    assert st.loop.state is State.FAULT and s["fault_code"] == Fault.UNDERRUN
    assert (s["fault_value"], s["fault_limit"]) == (99.0, 100.0)
    assert fault_message(int(s["fault_code"]), int(s["fault_axis"]), s["fault_value"], s["fault_limit"]) == \
        "trajectory underrun at sample 99 (prepared 100)"
    assert (rig.u == cfg.valves.centre_v).all() and rig.extruder is False
    assert (st.loop.u == cfg.valves.centre_v).all()
    assert st.sh.ctl[shm.CTL_DONE_ID] == 1 and st.sh.ctl[shm.CTL_DONE_RESULT] == 3  # PathResult.FAULTED
    assert st.loop.homed  # an underrun is the API's fault, not the encoders': the zero stays trusted


def test_an_emergency_stop_right_after_homing_is_not_undone_by_the_park_move(cfg, kin):
    """Homing finds the zero in one tick and starts the park move in the next; an ESTOP taken in that
    next tick comes first. The transitions table (ESTOP -> READY is not in it) keeps the stop latched."""
    from pneu.rt.states import TRANSITIONS
    assert State.READY not in TRANSITIONS[State.ESTOP] and State.FAULT in TRANSITIONS[State.PAUSED]
    rig = ToyRig(cfg, seed=12)
    st = Stepper(cfg, kin, rig)
    st.cmd(Cmd.HOME)
    st.until(lambda: st.loop.post_home)
    assert st.cmd(Cmd.ESTOP) == 0
    assert st.loop.state is State.ESTOP and not st.loop.move.active and not st.loop.post_home
    st.step(50)
    assert st.loop.state is State.ESTOP and (rig.u == cfg.valves.centre_v).all()


def test_following_error_allowance_from_rig_quantities(cfg):
    """limits.following_error_min_mm ``auto``: the most a fault-free piston held by its seal lags while the
    loop builds its breakaway (docs/security-derivations.md, "Following error"). The default rig's 80 N
    breakaway (PLANT.md 2.2, issue 15's ranges) behind the model's lightest axis (1.77 kg) needs 10.6 mm;
    an identified 30 N breakaway takes (80 - 30) N x 1.52 / (1.77 kg x K_P) = 4.3 mm off it, and a number
    in the config is used as it is."""
    from pneu.rt.safety import _lightest_axis_inertia_kg, following_error_min_mm, held_piston_error_mm

    assert cfg.limits.following_error_min_mm == "auto"
    m_kg = _lightest_axis_inertia_kg(cfg)
    assert 1.70 < m_kg < 1.85  # slider 0.81 kg + the platform's share at the best-conditioned pose
    fe = held_piston_error_mm(cfg)
    assert fe == pytest.approx(10.56, abs=0.05)
    assert SafetyMonitor(cfg).fe_min_mm == pytest.approx(fe)
    held = cfg.with_overrides({"safety": {"frozen_breakaway_n": [30.0, 30.0, 30.0]}})
    c = cfg.control
    horizon_s = 4 * c.period_s  # the predictor's shortest loop delay at the default line range
    softening = 1 + c.outer_kp_per_s2 * horizon_s ** 2 / 2 + c.outer_kd_per_s * horizon_s
    assert softening == pytest.approx(1.52)
    assert fe - following_error_min_mm(held) == pytest.approx(1e3 * 50.0 * softening / (m_kg * c.outer_kp_per_s2))
    assert following_error_min_mm(cfg.with_overrides({"limits": {"following_error_min_mm": 4.5}})) == 4.5
    # a held piston cannot keep its error once the force exceeds any seal: FERROR names it past the bound
    s = SafetyMonitor(cfg)
    y, z = np.full(3, 200.0), np.zeros(3)
    assert s.tracking(y, y + np.array([0.0, fe - 0.01, 0.0]), z) == 0
    assert s.tracking(y, y + np.array([0.0, fe + 0.01, 0.0]), z) == Fault.FOLLOWING_ERROR and s.axis == 1


def test_following_error_allowance_config_key(tmp_path):
    """``auto`` or a positive number; anything else is one line naming the key."""
    from pneu import config
    from pneu.errors import ConfigError

    text = config.default_path().read_text()
    for bad, why in (("fast", "expected a number or 'auto', got str 'fast'"), ("-1.0", "must be > 0")):
        p = tmp_path / "rig.yaml"
        p.write_text(text.replace("following_error_min_mm: auto", f"following_error_min_mm: {bad}"))
        with pytest.raises(ConfigError, match="limits.following_error_min_mm") as e:
            config.load(p)
        assert why in str(e.value)


def test_watchdog_gap_on_the_real_cards_is_the_bound_physics_gives(cfg, kin):
    """docs/security-derivations.md, "Watchdog": a stalled loop leaves the last command on the valves, and
    the piston may drift through the stall only as far as FERROR's standstill allowance. Tracking at the
    print speed and the joint acceleration limit: 51.8 ms. A saturated command from rest on the lightest
    axis (1.77 kg), the force rising at the valve's full-open rate, 25.9 N/ms at a soft limit (the small
    chamber): 16.3 ms. The loop holds a physical backend (the cards found in sysfs) to it; a simulated or
    emulated rig keeps the configured 0.1 s, which the shared VM's descheduling needs."""
    from pneu.drivers.pcihal import EmulatedPciHal, PciHal
    from pneu.rt.safety import watchdog_gap_bound_s

    bound_s, terms = watchdog_gap_bound_s(cfg)
    assert terms["tracking_s"] == pytest.approx(0.0518, abs=5e-4)
    assert terms["force_rate_n_per_ms"] == pytest.approx(25.9, abs=0.2)
    assert bound_s == terms["saturated_s"] == pytest.approx(0.0163, abs=3e-4)
    # the drift of the saturated case reaches the allowance at the bound: F' T^3 / (6 M) = e
    from pneu.rt.safety import _lightest_axis_inertia_kg
    drift_mm = 1e3 * terms["force_rate_n_per_ms"] * 1e3 * bound_s ** 3 / (6.0 * _lightest_axis_inertia_kg(cfg))
    assert drift_mm == pytest.approx(terms["allowance_mm"])
    # a tighter allowance (a measured breakaway, or a configured one) tightens the gap
    assert watchdog_gap_bound_s(cfg.with_overrides({"limits": {"following_error_min_mm": 3.0}}))[0] < 0.011
    assert PciHal(cfg).physical and not PciHal(cfg, emulator_file="x").physical
    assert not EmulatedPciHal(cfg).physical and not ToyRig(cfg, kin).physical

    sim = Stepper(cfg, kin, ToyRig(cfg, kin))
    assert sim.loop.max_gap_ns == int(cfg.daemon.watchdog_max_gap_s * 1e9)
    real = ToyRig(cfg, kin)
    real.physical = True  # stands in for the cards: the loop asks the backend only this
    loop = Stepper(cfg, kin, real).loop
    assert loop.max_gap_ns == int(bound_s * 1e9)
    # the same 20 ms stall on a moving rig: a trip on the cards, none on the simulated rig
    for lp, tripped in ((loop, True), (sim.loop, False)):
        lp.state, lp.tick = State.READY, 10  # holding under closed loop: the watchdog watches
        lp._account_lateness(0, 20_000_000)
        assert (lp.state is State.FAULT) == tripped
