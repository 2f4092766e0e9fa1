"""Trajectory generation: limits, corner deviation, extrusion mask, inter-layer moves, time scaling."""

import numpy as np
import pytest

from pneu.control import trajectory
from pneu.errors import JobError
from pneu.job import Job, Layer, Segment
from pneu.planning import lines


def _grid_job(z0=-300.0, cell=5.0, layers=2):
    """A small planner-like job: per layer a serpentine of 4-adjacent steps, a travel, and a print back."""
    out = []
    for li in range(layers):
        z = z0 + li * 2.0
        pts = []
        for row in range(4):
            xs = np.arange(0, 6) * cell if row % 2 == 0 else np.arange(5, -1, -1) * cell
            for x in xs:
                pts.append((x - 12.5, row * cell - 7.5, z))
        pts = np.array(pts)
        travel = np.array([pts[-1], pts[-1] + (0, 10.0, 0)])
        back = np.array([travel[-1], travel[-1] + (cell, 0, 0), travel[-1] + (cell, cell, 0)])
        out.append(Layer(z, [Segment("print", pts), Segment("travel", travel), Segment("print", back)]))
    return Job("grid", out, cell_mm=cell)


def _polyline_distance(points, polylines):
    """Distance from each point to the nearest segment of any polyline."""
    best = np.full(len(points), np.inf)
    for pl in polylines:
        a, b = pl[:-1], pl[1:]
        ab = b - a
        ll = np.maximum((ab ** 2).sum(axis=1), 1e-18)
        for lo in range(0, len(points), 4000):
            p = points[lo:lo + 4000, None, :]
            t = np.clip(((p - a[None]) * ab[None]).sum(axis=2) / ll[None], 0.0, 1.0)
            d = np.linalg.norm(p - (a[None] + t[..., None] * ab[None]), axis=2).min(axis=1)
            best[lo:lo + 4000] = np.minimum(best[lo:lo + 4000], d)
    return best


def _derivatives(x, dt):
    v = np.diff(x, axis=0) / dt
    a = np.diff(v, axis=0) / dt
    j = np.diff(a, axis=0) / dt
    return v, a, j


@pytest.fixture(scope="module")
def cfg_job_only(cfg):
    """The job's own geometry, without the warm-up circles in front (those are tested on their own)."""
    return cfg.with_overrides({"control": {"prime_loops": 0}})


@pytest.fixture(scope="module")
def grid_traj(cfg_job_only, kin):
    return trajectory.build(_grid_job(), cfg_job_only, kin)


@pytest.fixture(scope="module")
def circle_traj(cfg_job_only, kin):
    return trajectory.build(lines.circle(cfg_job_only.bed.z_mm), cfg_job_only, kin)


def test_warm_up_circles_before_the_job(cfg, kin):
    c, lim, dt = cfg.control, cfg.limits, cfg.control.period_s
    job = lines.circle(cfg.bed.z_mm)
    p0 = job.layers[0].segments[0].points[0]
    warm = trajectory.prime(p0, cfg, kin)
    # starts and ends at rest exactly on the job's first point, extruder off, not a job sample
    assert np.abs(warm.p_mm[[0, -1]] - p0).max() < 1e-9
    assert np.abs(warm.qd_mm_s[[0, -1]]).max() < 1e-9
    assert not warm.extrude.any() and (warm.layer == -1).all() and (warm.segment == -1).all()
    # never below the first point (the bed), and the ring is lifted_mm above it
    assert warm.p_mm[:, 2].min() >= p0[2] - 1e-9
    assert warm.p_mm[:, 2].max() == pytest.approx(p0[2] + c.prime_lift_mm, abs=1e-9)
    ring = np.abs(warm.p_mm[:, 2] - (p0[2] + c.prime_lift_mm)) < 1e-9
    centre = p0[:2] - (c.prime_radius_mm, 0.0)
    radial = np.linalg.norm(warm.p_mm[ring, :2] - centre, axis=1)
    # chords of a 36-gon blended at its corners: inside the circle by at most the sagitta + tolerance
    sagitta = c.prime_radius_mm * (1 - np.cos(np.pi / 36))
    assert radial.max() <= c.prime_radius_mm + 1e-6
    assert radial.min() >= c.prime_radius_mm - sagitta - lim.corner_tolerance_mm - 1e-6
    # every piston runs both ways, within the speed and acceleration limits
    v, a, _ = _derivatives(warm.q_mm, dt)
    assert (warm.qd_mm_s.max(axis=0) > 20.0).all() and (warm.qd_mm_s.min(axis=0) < -20.0).all()
    assert np.abs(v).max() <= lim.max_joint_speed_mm_s * 1.01 and np.abs(a).max() <= lim.max_joint_accel_mm_s2 * 1.02
    # build() puts it in front of the job: the first job sample follows the warm-up's last
    traj = trajectory.build(job, cfg, kin)
    first_job = int(np.flatnonzero(traj.layer >= 0)[0])
    assert first_job >= warm.n - 1 and np.abs(traj.q_mm[:warm.n] - warm.q_mm).max() < 1e-9
    # off: nothing in front of the job
    assert trajectory.prime(p0, cfg.with_overrides({"control": {"prime_loops": 0}}), kin) is None


@pytest.mark.parametrize("name", ["grid_traj", "circle_traj"])
def test_task_and_joint_limits_hold_by_numerical_differentiation(name, request, cfg):
    traj = request.getfixturevalue(name)
    lim, dt = cfg.limits, cfg.control.period_s
    v, a, j = _derivatives(traj.p_mm, dt)
    assert np.linalg.norm(v, axis=1).max() <= lim.max_speed_mm_s * 1.01
    assert np.linalg.norm(a, axis=1).max() <= lim.max_accel_mm_s2 * 1.02
    assert np.linalg.norm(j, axis=1).max() <= lim.max_jerk_mm_s3 * 1.05
    qv, qa, _ = _derivatives(traj.q_mm, dt)
    assert np.abs(qv).max() <= lim.max_joint_speed_mm_s * 1.01
    assert np.abs(qa).max() <= lim.max_joint_accel_mm_s2 * 1.02
    # the stored derivatives are the derivatives of the stored positions
    assert np.abs(traj.qd_mm_s[1:-1] - (traj.q_mm[2:] - traj.q_mm[:-2]) / (2 * dt)).max() < 1e-6
    # starts and ends at rest
    assert np.abs(traj.qd_mm_s[[0, -1]]).max() < 1e-9 and np.abs(traj.qdd_mm_s2[[0, -1]]).max() < 1e-6


def test_corner_deviation_is_bounded(grid_traj, cfg):
    job = _grid_job()
    polylines = [s.points for layer in job.layers for s in layer.segments]
    # the inserted inter-layer moves: up from the end of layer 1, then over to the start of layer 2
    end, start = job.layers[0].segments[-1].points[-1], job.layers[1].segments[0].points[0]
    up = np.array([end[0], end[1], start[2]])
    polylines.append(np.array([end, up, start]))
    dev = _polyline_distance(grid_traj.p_mm, polylines)
    assert dev.max() <= cfg.limits.corner_tolerance_mm + 1e-9
    # and the corners are really blended (not all exact stops): some samples cut a corner measurably
    assert dev.max() > 0.2 * cfg.limits.corner_tolerance_mm


def test_extruder_on_exactly_during_print_segments(grid_traj, cfg):
    job = _grid_job()
    prints = [s.points for layer in job.layers for s in layer.segments if s.kind == "print"]
    travels = [s.points for layer in job.layers for s in layer.segments if s.kind == "travel"]
    on = grid_traj.extrude
    assert on.any() and not on.all()
    # every extruding sample lies on a print segment
    assert _polyline_distance(grid_traj.p_mm[on], prints).max() <= cfg.limits.corner_tolerance_mm + 1e-9
    # every moving sample off a print segment is not extruding
    moving = np.linalg.norm(grid_traj.qd_mm_s, axis=1) > 1e-6
    off_print = _polyline_distance(grid_traj.p_mm, prints) > cfg.limits.corner_tolerance_mm + 1e-6
    assert not (on & moving & off_print).any()
    # and every moving sample off the print segments is on a travel move (the job's travel segments and the
    # inserted inter-layer move: up from the end of layer 1, then over to the start of layer 2)
    end, start = job.layers[0].segments[-1].points[-1], job.layers[1].segments[0].points[0]
    layer_change = np.array([end, [end[0], end[1], start[2]], start])
    travelling = ~on & moving & off_print
    assert travelling.sum() > 100
    assert _polyline_distance(grid_traj.p_mm[travelling], travels + [layer_change]).max() \
        <= cfg.limits.corner_tolerance_mm + 1e-9
    # the extruder switches only at rest, exactly at a segment boundary point
    switch = np.flatnonzero(np.diff(on.astype(int)) != 0)
    assert len(switch) == 2 * 2 * 2  # 2 layers x 2 print segments, each switched on and off
    ends = np.array([p for pl in prints for p in (pl[0], pl[-1])])
    for k in switch:
        assert np.linalg.norm(grid_traj.qd_mm_s[k]) < 1e-9
        assert np.linalg.norm(ends - grid_traj.p_mm[k], axis=1).min() < 1e-9
    # the print length traversed with the extruder on is the job's print length
    step = np.linalg.norm(np.diff(grid_traj.p_mm, axis=0), axis=1)
    printed = step[on[1:] & on[:-1]].sum()
    expected = sum(np.linalg.norm(np.diff(pl, axis=0), axis=1).sum() for pl in prints)
    assert printed == pytest.approx(expected, rel=0.01)


def test_inter_layer_move_is_vertical_first(grid_traj):
    job = _grid_job()
    end, start = job.layers[0].segments[-1].points[-1], job.layers[1].segments[0].points[0]
    k = np.flatnonzero((grid_traj.layer == 1) & (grid_traj.segment == -1))
    assert k.size > 0
    p = grid_traj.p_mm[k]
    rising = p[:, 2] < start[2] - 1e-6
    # while below the new layer's z the platform stays above the last point of the old layer
    assert np.abs(p[rising, :2] - end[:2]).max() < 1e-6
    assert np.abs(p[~rising, 2] - start[2]).max() < 1e-6
    assert not grid_traj.extrude[k].any()


def test_collinear_runs_merge_into_one_move():
    run = np.stack([np.arange(10.0), np.zeros(10), np.full(10, -300.0)], axis=1)
    assert trajectory._merge_collinear(run).tolist() == [[0.0, 0.0, -300.0], [9.0, 0.0, -300.0]]
    ell = np.concatenate([run, np.stack([np.full(5, 9.0), np.arange(1.0, 6.0), np.full(5, -300.0)], axis=1)])
    assert trajectory._merge_collinear(ell).tolist() == [[0.0, 0.0, -300.0], [9.0, 0.0, -300.0], [9.0, 5.0, -300.0]]
    dup = np.array([[0.0, 0, -300], [0.0, 0, -300], [1.0, 0, -300]])
    assert len(trajectory._merge_collinear(dup)) == 2


def test_circle_takes_under_five_seconds_and_holds_at_the_end(circle_traj, cfg):
    job = circle_traj.layer >= 0
    assert (job.sum() - 1) * cfg.control.period_s < 5.0
    n_hold = int(round(cfg.control.hold_s / cfg.control.period_s))
    assert np.abs(circle_traj.q_mm[-n_hold:] - circle_traj.q_mm[-1]).max() == 0.0
    assert not circle_traj.extrude[-n_hold:].any()


def test_approach_from_start_pose(cfg, kin):
    start = kin.inverse_pistons(np.array([20.0, -10.0, -260.0]))
    traj = trajectory.build(lines.circle(cfg.bed.z_mm), cfg, kin, start_q_mm=start)
    assert np.abs(traj.q_mm[0] - start).max() < 1e-9
    head = traj.layer < 0
    assert head[0] and not traj.extrude[head].any()
    first_job = np.flatnonzero(traj.layer >= 0)[0]
    assert np.abs(traj.p_mm[first_job] - lines.circle(cfg.bed.z_mm).layers[0].segments[0].points[0]).max() < 1e-6


def test_move_to_is_jerk_limited_and_exact(cfg, kin):
    a = kin.inverse_pistons(np.array([0.0, 0.0, -260.0]))
    b = kin.inverse_pistons(np.array([40.0, 30.0, -320.0]))
    traj = trajectory.move_to(a, b, cfg, kin)
    assert np.abs(traj.q_mm[0] - a).max() < 1e-9 and np.abs(traj.q_mm[-1] - b).max() < 1e-9
    dt = cfg.control.period_s
    v, acc, _ = _derivatives(traj.q_mm, dt)
    assert np.abs(v).max() <= cfg.limits.max_joint_speed_mm_s
    assert np.abs(acc).max() <= cfg.limits.max_joint_accel_mm_s2
    pv, _, pj = _derivatives(traj.p_mm, dt)
    assert np.linalg.norm(pv, axis=1).max() <= cfg.limits.travel_speed_mm_s * 1.01
    assert np.linalg.norm(pj, axis=1).max() <= cfg.limits.max_jerk_mm_s3


def test_hold_is_still(cfg, kin):
    q = kin.inverse_pistons(np.array([0.0, 0.0, -300.0]))
    h = trajectory.hold(q, 7, cfg, kin)
    assert h.n == 7 and np.abs(h.q_mm - q).max() == 0.0 and not h.qd_mm_s.any() and not h.extrude.any()


def test_unreachable_point_names_layer_segment_point(cfg, kin):
    job = Job("bad", [Layer(-300.0, [Segment("print", np.array([[0.0, 0, -300], [900.0, 0, -300]]))])])
    with pytest.raises(JobError, match="layer 1 segment 1 point 2"):
        trajectory.build(job, cfg, kin)
    with pytest.raises(JobError, match="speed scale"):
        trajectory.build(_grid_job(), cfg, kin, speed_scale=0.0)


def test_feed_override_by_segment_and_scale(cfg_job_only, kin):
    cfg = cfg_job_only
    pts = np.array([[-40.0, 0, -300], [40.0, 0, -300]])
    slow = Job("slow", [Layer(-300.0, [Segment("print", pts, feed_mm_s=20.0)])])
    traj = trajectory.build(slow, cfg, kin)
    speed = np.linalg.norm(np.diff(traj.p_mm, axis=0), axis=1) / cfg.control.period_s
    assert speed.max() == pytest.approx(20.0, rel=1e-3)
    fast = trajectory.build(slow, cfg, kin, speed_scale=2.0)
    assert (np.linalg.norm(np.diff(fast.p_mm, axis=0), axis=1) / cfg.control.period_s).max() == pytest.approx(
        40.0, rel=1e-3)


# ---------------------------------------------------------------------- streamed = whole-job build
def _whole_job_build(job, cfg, kin, start_q_mm=None):
    """The path built as one array: every move of the job in a single group, sampled on one time grid,
    smoothed and differenced as a whole (what a job's build was before it streamed), then the same
    warm-up, approach and hold as :class:`trajectory.JobPath`."""
    T = trajectory
    limits = T._Limits.from_config(cfg)
    kernel = T._Kernel(limits)
    moves = [m for group in T._job_groups(job, limits, kin, 1.0) for m in group]
    job_traj, _ = T._fit_joint_limits(lambda s: (T._fresh(moves), limits.max_joint_speed_mm_s * s),
                                      0.5 * limits.max_accel_mm_s2, kernel, limits, kin)
    n_hold = max(2, int(round(limits.hold_s / limits.period_s)))
    pieces = [T.prime(job_traj.p_mm[0], cfg, kin), job_traj]
    if start_q_mm is not None:
        pieces.insert(0, T.move_to(start_q_mm, pieces[0].q_mm[0], cfg, kin))
    pieces.append(T.hold(job_traj.q_mm[-1], n_hold, cfg, kin))
    out = [pieces[0]]
    for p in pieces[1:]:
        out.append(T._after(out[-1], p))
    return T.concatenate(out)


@pytest.mark.parametrize("name", ["circle", "sphere", "cuboid", "polyhedron", "complex"])
def test_the_streamed_pieces_are_the_whole_job_build_bit_for_bit(cfg, kin, name):
    """Cut in the middle of each dwell, the groups' samples, smoothing and differences are exactly those
    of the whole path: the stated bound between streamed and whole-job references is zero."""
    from pneu.planning import samples
    job = samples.load(name, cfg)
    start = np.array([240.0, 250.0, 260.0])
    path = trajectory.JobPath(job, cfg, kin, start_q_mm=start)
    pieces = list(path.pieces())
    whole = _whole_job_build(job, cfg, kin, start)
    streamed = trajectory.concatenate(pieces)
    assert len(pieces) > 3 and path.samples == whole.n == streamed.n
    for f in ("p_mm", "q_mm", "qd_mm_s", "qdd_mm_s2", "extrude", "layer", "segment"):
        assert np.array_equal(getattr(streamed, f), getattr(whole, f)), f


def test_a_long_blended_run_is_cut_into_bounded_groups_at_rest(cfg_job_only, kin):
    """A finely sampled circle (every point a corner, no exact stop) of 3x MAX_GROUP_MOVES moves: the
    pieces stay bounded, and each cut is an exact stop (the reference at rest there)."""
    n = 3 * trajectory.MAX_GROUP_MOVES + 10
    a = np.linspace(0.0, 4.0 * np.pi, n + 1)
    pts = np.stack([20.0 * np.cos(a), 20.0 * np.sin(a), np.full(n + 1, -300.0)], 1)
    job = Job("circles", [Layer(-300.0, [Segment("print", pts)])])
    path = trajectory.JobPath(job, cfg_job_only, kin)
    pieces = list(path.pieces())
    groups = [p for p in pieces if (p.layer >= 0).any()]
    assert len(groups) == 4  # three cuts
    biggest = max(g.n for g in groups)
    assert biggest < 0.4 * sum(g.n for g in groups)
    for g in groups[:-1]:  # each group ends in the first half of a dwell: at rest
        assert np.abs(g.qd_mm_s[-1]).max() < 1e-9 and np.abs(g.qdd_mm_s2[-1]).max() < 0.1  # mm/s^2, limit ~1e3
