"""pneu.rt.program in the daemon's loop: a program's bounds are refused before anything moves, and while it
plays, a piston leaving its window trips the loop with the valves centred; an abort ends it and holds."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pneu.errors import ConfigError
from pneu.hal import make_backend
from pneu.identify import programs as P
from pneu.identify.rig import ExperimentFault, HeadlessRig
from pneu.kinematics import DeltaKinematics
from pneu.rt import shm
from pneu.rt.program import ABORTED, DONE, FAULTED, TRAVEL, Program, run_virtual
from pneu.rt.states import Cmd, Fault, State


@pytest.fixture(scope="module")
def cfg():
    from pneu import config
    return config.default()


@pytest.fixture()
def rig(cfg):
    kin = DeltaKinematics.from_config(cfg)
    hal = make_backend("sim", cfg, profile="nominal", seed=3, clock="virtual", start="home")
    r = HeadlessRig(cfg, kin, hal)
    yield r
    r.close()


def _hold(cfg, n, q=250.0):
    return np.full((n, 3), q)


def test_program_refuses_a_window_outside_the_soft_limits(cfg):
    n = 100
    with pytest.raises(ConfigError, match="leaves the soft limits"):
        Program(cfg, "x", _hold(cfg, n), np.zeros((n, 3), bool), np.full((n, 3), 5.0),
                [cfg.limits.soft_min_y_mm - 1.0] * 3, [300.0] * 3, 50.0)


def test_program_refuses_a_reference_faster_than_its_bound_and_names_tick_and_axis(cfg):
    n = 200
    q = _hold(cfg, n)
    q[:, 1] = 250.0 + np.arange(n) * 0.2  # 200 mm/s on axis B
    with pytest.raises(ConfigError, match=r"tick \d+ axis B exceeds the bound 100.0 mm/s"):
        Program(cfg, "fast", q, np.zeros((n, 3), bool), np.full((n, 3), 5.0), [200.0] * 3, [300.0] * 3, 100.0)


def test_program_refuses_more_than_a_minute_and_a_speed_bound_above_the_limits(cfg):
    n = int(61.0 / cfg.control.period_s)
    with pytest.raises(ConfigError, match="allowed 2 ticks to 60 s"):
        Program(cfg, "long", _hold(cfg, n), np.zeros((n, 3), bool), np.full((n, 3), 5.0), [200.0] * 3, [300.0] * 3, 50.0)
    with pytest.raises(ConfigError, match="speed bound"):
        Program(cfg, "v", _hold(cfg, 10), np.zeros((10, 3), bool), np.full((10, 3), 5.0), [200.0] * 3, [300.0] * 3,
                cfg.limits.max_joint_speed_mm_s + 1.0)


def test_open_loop_runaway_trips_program_bound_and_centres_the_valves(rig, cfg):
    """Axis A driven hard open (+4 V) with no stop travel: it leaves its +-3 mm window within a few tens of
    ms; the loop trips PROGRAM_BOUND in that tick, the DAC holds the centre code and the program is FAULTED."""
    hold = rig.pistons_mm()
    prg = P.open_loop_axis(cfg, "runaway", hold, 0, np.full(2000, 0.8), max_speed_mm_s=250.0)
    with pytest.raises(ExperimentFault, match="identification program bound on axis A"):
        rig.run(prg)
    loop = rig.loop
    assert loop.state is State.FAULT
    assert int(loop.sh.status[shm.STATUS_SLOT["fault_code"]]) == Fault.PROGRAM_BOUND
    assert loop.program.rec.result == FAULTED
    assert (rig.hal.applied_codes == rig.hal.cal.centre_code).all()
    moved = abs(rig.pistons_mm()[0] - hold[0])
    assert 3.0 <= moved < 10.0  # tripped on leaving the window, not long after (1 m/s for ~5 ms at most)
    assert loop.program.rec.count < 500


def test_stop_travel_ends_the_program_and_the_loop_holds(rig, cfg):
    hold = rig.pistons_mm()
    prg = P.open_loop_axis(cfg, "nudge", hold, 2, np.full(3000, -0.15), stop_travel_mm=0.5, max_speed_mm_s=250.0)
    rec = rig.run(prg)
    assert rec.result == TRAVEL and rec.count < 3000
    assert rig.loop.state is State.READY and not rig.loop.program.active
    # the loop holds where the piston was when the program ended (it coasts a little from its slip speed)
    last = rec.q_mm[rec.count - 1]
    assert np.abs(rig.loop.hold - last).max() < 0.1
    assert 0.4 < abs(last[2] - hold[2]) <= 0.5  # the last recorded tick is the one before the stop tick
    rec2 = rig.run(P.move(cfg, "hold", rig.loop.hold, rig.loop.hold, 10.0, hold_s=0.3))
    assert rec2.result == DONE
    assert np.abs(rig.pistons_mm() - last).max() < 1.0


def test_abort_through_the_mailbox_ends_the_program_and_holds(rig, cfg):
    hold = rig.pistons_mm()
    prg = P.move(cfg, "long move", hold, hold + np.array([30.0, 30.0, 30.0]), 10.0)
    loop = rig.loop
    rec = loop.start_program(prg)
    for _ in range(200):
        loop.step_virtual()
    shm.post_command(loop.sh, Cmd.ABORT)
    loop.step_virtual()
    assert rec.result == ABORTED and not loop.program.active
    q_abort = rig.pistons_mm()
    for _ in range(300):
        loop.step_virtual()
    assert loop.state is State.READY
    assert np.abs(rig.pistons_mm() - q_abort).max() < 0.5  # held, not carried on to the target
    assert np.abs(rig.pistons_mm() - hold).max() < 5.0
    with pytest.raises(RuntimeError, match="starts from READY"):
        loop.state = State.SAFE
        run_virtual(loop, prg)


def test_an_axis_back_from_open_loop_blends_its_reference_from_where_it_is(cfg):
    """A pulse pushed axis A 4 mm (inside its window); when it closes its loop again the reference starts
    at the measured position and reaches the table's hold in BLEND_S with zero end speed, never a 4 mm
    step (the following-error watch allows 3 mm at standstill)."""
    from pneu.hal.base import Feedback
    from pneu.rt.program import BLEND_S, ProgramPlayer
    n = 400
    open_loop = np.zeros((n, 3), dtype=bool)
    open_loop[50:110, 0] = True
    prg = Program(cfg, "pulse", _hold(cfg, n), open_loop, np.full((n, 3), cfg.valves.centre_v),
                  np.full(3, 244.0), np.full(3, 256.0), 250.0)
    player = ProgramPlayer(cfg)
    fb = Feedback()
    fb.pistons_mm[:] = 250.0
    player.start(prg, fb)
    q, qd, qdd = np.zeros(3), np.zeros(3), np.zeros(3)
    refs, speeds = [], []
    u = np.full(3, cfg.valves.centre_v)
    for k in range(n):
        if 50 <= k < 110:
            fb.pistons_mm[0] = 250.0 + 4.0 * (k - 49) / 60.0  # pushed to 254 mm by the pulse
        assert player.reference(fb, q, qd, qdd) == 0
        refs.append(q[0])
        speeds.append(qd[0])
        player.drive(fb, u, k * cfg.control.period_s)
    refs, speeds = np.array(refs), np.array(speeds)
    nb = int(round(BLEND_S / cfg.control.period_s))
    assert refs[110] == pytest.approx(254.0)               # starts where the piston is
    assert np.all(np.diff(refs[110:110 + nb + 1]) <= 1e-12)  # goes monotonically back
    assert refs[110 + nb] == pytest.approx(250.0) and refs[-1] == 250.0
    assert abs(speeds[110]) < 1e-9 and abs(speeds[110 + nb - 1]) < 0.2
    # the blended speed is the quintic's: peak 1.875 x 4 mm / BLEND_S
    assert np.abs(speeds[110:110 + nb]).max() == pytest.approx(1.875 * 4.0 / BLEND_S, rel=0.02)
    # and matches the reference's own change per tick
    np.testing.assert_allclose(np.diff(refs[110:110 + nb]) / cfg.control.period_s, speeds[110:110 + nb - 1]
                               + 0.5 * np.diff(speeds[110:110 + nb]), atol=2.0)


def test_noise_sigma_ignores_a_slow_hunting_oscillation():
    """estimators.noise_sigma on white noise (0.0066 bar) plus a 20 Hz, 0.05 bar hunting oscillation and the
    12-bit floor: third differences recover sigma within 2 of their standard errors; first differences
    report it ~+11 % high (the oscillation's first difference has gain 2 sin(pi 20 Hz 1 ms) = 0.13)."""
    import math
    from pneu.identify.estimators import noise_sigma
    rng = np.random.default_rng(7)
    t = np.arange(1400) * 1e-3
    lsb = 10.0 / 4096.0
    sigma = 0.0066
    x = 4.0 + 0.05 * np.sin(2 * math.pi * 20.0 * t) + rng.normal(0.0, sigma, t.size)
    xq = np.round(x / lsb) * lsb
    est, rel = noise_sigma(xq, lsb)
    assert 0.02 < rel < 0.04  # 0.5 sqrt(2 x 2.31 / 1397) = 0.029
    assert abs(est / sigma - 1.0) < 2.0 * rel
    first, _ = noise_sigma(xq, lsb, order=1)
    assert first > 1.08 * est


def _release_program(cfg, n=300):
    """Axes A and B open loop on ticks 50-109 (A at 3.0 V, B at 6.5 V) and A again on 200-229; C holds.
    Release on travel: 0.05 mm + 0.01 mm/N (a 1e5 N/m bristle) of the pulse's pressure force change."""
    open_loop = np.zeros((n, 3), dtype=bool)
    open_loop[50:110, 0:2] = True
    open_loop[200:230, 0] = True
    valve_v = np.full((n, 3), cfg.valves.centre_v)
    valve_v[50:110, 0], valve_v[50:110, 1], valve_v[200:230, 0] = 3.0, 6.5, 3.0
    return Program(cfg, "release", _hold(cfg, n), open_loop, valve_v, np.full(3, 244.0), np.full(3, 256.0), 250.0,
                   release_slack_mm=0.05, release_mm_per_n=0.01)


def test_a_pulse_whose_piston_travels_is_centred_in_the_tick_its_seal_lets_go_and_the_others_continue(cfg):
    """Axis A's pulse: its pressure force changes by -0.5 N per tick and the piston presliding follows it at
    the bound's own compliance (0.01 mm/N) for 20 ticks, then slides 0.03 mm per tick more. Its travel
    passes 0.05 mm + 0.01 mm/N x |dF| in exactly one tick (computed here from the same samples): from that
    tick A's command is the centre and its rows carry the released bit, to the end of the pulse only; axis
    B's pulse (pressures changing, piston held) keeps its 6.5 V throughout, and A's next pulse plays its
    3.0 V again from its own start, to its end: the piston travels 0.058 mm in it, past the slack, but no
    further than the 2 mm/s it had when the pulse began carries it."""
    from pneu.hal.base import Feedback
    from pneu.rt.program import ProgramPlayer
    prg = _release_program(cfg)
    area_m2 = math.pi * (cfg.cylinders.bore_mm * 1e-3) ** 2 / 4.0
    player = ProgramPlayer(cfg)
    fb = Feedback()
    fb.pistons_mm[:] = 250.0
    fb.pressures_bar[:] = [[3.0, 3.0], [3.0, 3.0], [3.0, 3.0]]
    player.start(prg, fb)
    q, qd, qdd = np.zeros(3), np.zeros(3), np.zeros(3)
    u_written, expected_release = [], None
    for k in range(prg.n):
        if 50 <= k < 110:
            j = k - 50
            force_n = -0.5 * j                               # A's pressure force change since the pulse began
            fb.pressures_bar[0] = [3.0 + 0.5 * force_n / (area_m2 * 1e5), 3.0 - 0.5 * force_n / (area_m2 * 1e5)]
            slide = 0.03 * max(0, j - 20)
            fb.pistons_mm[0] = 250.0 + 0.01 * force_n - slide   # presliding at the bound's compliance, then slip
            fb.pressures_bar[1] = [3.0 + 0.02 * j, 3.0 - 0.02 * j]  # B: 2 bar of difference, piston held
            travel = abs(fb.pistons_mm[0] - 250.0)
            if expected_release is None and travel > 0.05 + 0.01 * abs(force_n):
                expected_release = k
        elif k == 110:
            fb.pressures_bar[:] = 3.0
        elif 190 <= k < 230:  # A coasts at the 2 mm/s the hold left it with: 0.058 mm over its second pulse
            fb.pistons_mm[0] = fb.pistons_mm[0] + 0.002
        assert player.reference(fb, q, qd, qdd) == 0
        u = np.full(3, 4.0)  # what the controller would write on the closed-loop axes
        player.drive(fb, u, k * cfg.control.period_s)
        u_written.append(u.copy())
    u_written = np.array(u_written)
    rec = player.rec
    assert rec.result == DONE and player.releases == 1
    assert expected_release == 50 + 20 + 2  # 0.03 mm per tick of slip passes the 0.05 mm slack in the 2nd tick
    released = rec.arrays()["released"]
    assert np.flatnonzero(released[:, 0]).tolist() == list(range(expected_release, 110))
    assert not released[:, 1:].any()
    np.testing.assert_array_equal(u_written[50:expected_release, 0], 3.0)
    np.testing.assert_array_equal(u_written[expected_release:110, 0], cfg.valves.centre_v)
    np.testing.assert_array_equal(u_written[50:110, 1], 6.5)
    np.testing.assert_array_equal(u_written[200:230, 0], 3.0)     # the next pulse plays again
    np.testing.assert_array_equal(u_written[110:200, 0], 4.0)     # the hold between them is the controller's
    np.testing.assert_array_equal(rec.u_v[:rec.count], u_written)  # recorded as written


def test_the_release_bounds_are_checked_and_reach_pneud_through_the_shared_header(cfg):
    from pneu.rt.program import HDR, HDR_N, SharedProgram, write_shared
    n = 100
    args = (cfg, "x", _hold(cfg, n), np.zeros((n, 3), bool), np.full((n, 3), 5.0), [240.0] * 3, [260.0] * 3, 50.0)
    for bad in ({"release_slack_mm": 0.0}, {"release_slack_mm": 0.1, "release_mm_per_n": -1.0},
                {"release_slack_mm": 0.1, "release_mm_per_n": math.inf}):
        with pytest.raises(ConfigError, match="release on travel"):
            Program(*args, **bad)
    prg = _release_program(cfg)
    table, hdr = np.zeros((prg.n, 15)), np.zeros(HDR_N)
    write_shared(prg, table, hdr)
    shared = SharedProgram(cfg, table, hdr)
    assert (shared.release_slack_mm, shared.release_mm_per_n) == (0.05, 0.01)
    assert hdr[HDR["release_slack"]] == 0.05
    plain = Program(*args)                        # no release: an infinite slack, never cut
    write_shared(plain, table, hdr)
    assert SharedProgram(cfg, table, hdr).release_slack_mm == math.inf
