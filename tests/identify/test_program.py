"""pneu.rt.program in the daemon's loop: a program's bounds are refused before anything moves, and while it
plays, a piston leaving its window trips the loop with the valves centred; an abort ends it and holds."""

from __future__ import annotations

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
