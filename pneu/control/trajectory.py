"""Time-parameterized references: job -> smooth p(t) and piston q(t), q'(t), q''(t) at the control rate.

The thesis fed the controller point-to-point steps and the pneumatics never settled between close points
(ch. 7). Here a job becomes one continuous reference:

1. Flatten the job into straight moves: collinear runs inside a segment are merged into one move; between
   layers a vertical move up to the next layer's z and a horizontal travel to its first point are inserted.
2. Plan a speed profile over the moves (forward/backward pass, constant acceleration ``a1``): each move has
   a speed cap (its feed, the task speed limit, and the joint speed limit through the Jacobian rows); each
   junction has a corner speed derived from the smoothing kernel below so the corner cut stays under
   ``limits.corner_tolerance_mm``, or an exact stop with a dwell (kind changes, layer changes, reversals).
3. Sample that profile at ``control.period_s`` and smooth it with two cascaded moving averages of width
   ``T = max_accel / max_jerk``. Smoothing a straight-line motion leaves it on the line, so the only
   geometric error is at blended corners, and it is bounded in closed form (``_corner_speed``). The two boxes
   turn acceleration steps into ramps (jerk <= a1 / T) and corner velocity kinks into bounded jerk.
4. p -> q by inverse kinematics (Eq. 4.6, piston coordinates), derivatives by central differences of the
   smooth samples (the profile is C2 after two boxes, so the difference error is ~dt^2 * jerk / 6).

Extrusion: every print/travel boundary is an exact stop whose dwell is longer than the kernel, and the
extruder flag switches at the dwell's middle, when the smoothed reference sits exactly on the boundary
point. The flag is therefore on exactly while the reference moves along print segments.

Time scaling (pause, resume, feed override) is the loop's: it advances a fractional sample index at a rate
r(t) and samples the streamed path with pneu.rt.kernels.sample_path: q(s), q'(s) r, q''(s) r^2 + q'(s) r'.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from pneu.errors import JobError

_MIN_CORNER_SPEED_MM_S = 0.5  # below this a blended corner is pointless: stop exactly instead
_COLLINEAR_COS = 1.0 - 1e-10  # direction cosines above this are the same line (merge)
_MIN_MOVE_MM = 1e-7


@dataclass
class Trajectory:
    """A sampled reference. Index k is time ``t_s[k] = t0 + k * period_s``.

    p_mm (N,3) task-space reference; q_mm, qd_mm_s, qdd_mm_s2 (N,3) piston-space references
    (y = d - stroke_origin, as ``Feedback.pistons_mm``); extrude (N,) bool; layer (N,) int (job layer
    index, -1 for the approach and the final hold); segment (N,) int (job segment index counted over
    the whole job in order, -1 for inserted moves: approach, inter-layer moves, dwells' outer halves, hold).
    """

    period_s: float
    t_s: np.ndarray
    p_mm: np.ndarray
    q_mm: np.ndarray
    qd_mm_s: np.ndarray
    qdd_mm_s2: np.ndarray
    extrude: np.ndarray
    layer: np.ndarray
    segment: np.ndarray

    @property
    def n(self) -> int:
        return int(self.t_s.shape[0])

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0]) if self.n else 0.0

    @property
    def last_index(self) -> float:
        return float(self.n - 1)

    def path_length_mm(self, print_only: bool = False) -> float:
        step = np.linalg.norm(np.diff(self.p_mm, axis=0), axis=1)
        if print_only:
            step = step[self.extrude[1:] & self.extrude[:-1]]
        return float(step.sum())

    def slice(self, start: int, stop: int | None = None) -> "Trajectory":
        """Samples ``start:stop``, keeping their times."""
        s = slice(start, stop)
        return Trajectory(self.period_s, *(getattr(self, f)[s] for f in (
            "t_s", "p_mm", "q_mm", "qd_mm_s", "qdd_mm_s2", "extrude", "layer", "segment")))


# ---------------------------------------------------------------------- limits read once
@dataclass(frozen=True)
class _Limits:
    period_s: float
    max_speed_mm_s: float
    max_accel_mm_s2: float
    max_jerk_mm_s3: float
    max_joint_speed_mm_s: float
    max_joint_accel_mm_s2: float
    corner_tolerance_mm: float
    print_speed_mm_s: float
    travel_speed_mm_s: float
    hold_s: float

    @classmethod
    def from_config(cls, cfg) -> "_Limits":
        lim = cfg.limits
        return cls(cfg.control.period_s, lim.max_speed_mm_s, lim.max_accel_mm_s2, lim.max_jerk_mm_s3,
                   lim.max_joint_speed_mm_s, lim.max_joint_accel_mm_s2, lim.corner_tolerance_mm,
                   lim.print_speed_mm_s, lim.travel_speed_mm_s, cfg.control.hold_s)


class _Kernel:
    """Two cascaded moving averages of n samples each: the smoothing applied to every profile."""

    def __init__(self, limits: _Limits):
        dt = limits.period_s
        width_s = limits.max_accel_mm_s2 / limits.max_jerk_mm_s3
        n = max(1, int(round(width_s / dt)))
        if n % 2 == 0:
            n += 1  # odd boxes are symmetric about a sample: the smoothed path has no time shift
        box = np.full(n, 1.0 / n)
        self.weights = np.convolve(box, box)
        self.half = (self.weights.size - 1) // 2
        self.box_s = n * dt
        lag = (np.arange(self.weights.size) - self.half) * dt
        right = lag > 0
        # K1 = int_0^inf t k(t) dt and K2 = int_0^inf t^2 k(t) dt: the corner-cut coefficients
        self.k1_s = float((self.weights[right] * lag[right]).sum())
        self.k2_s2 = float((self.weights[right] * lag[right] ** 2).sum())
        self.support_s = self.weights.size * dt

    def smooth(self, x: np.ndarray) -> np.ndarray:
        """Convolve every column, holding the end values (profiles start and end at rest)."""
        pad = np.concatenate([np.repeat(x[:1], self.half, axis=0), x, np.repeat(x[-1:], self.half, axis=0)])
        out = np.empty_like(x)
        for c in range(x.shape[1]):
            out[:, c] = np.convolve(pad[:, c], self.weights, mode="valid")
        return out


@dataclass
class _Move:
    start: np.ndarray
    end: np.ndarray
    feed_mm_s: float  # the task-space speed cap (feed, travel or limit), before the joint-speed cap
    gain: float       # max |J_i u| along the move: piston speed per unit task speed
    extrude: bool
    layer: int
    segment: int
    stop_after: bool = False  # exact stop with dwell at the end of this move

    def cap(self, joint_max_mm_s: float) -> float:
        """Task speed along the move so no piston exceeds ``joint_max_mm_s``: |q'_i| = |J_i u| |p'|."""
        return min(self.feed_mm_s, joint_max_mm_s / self.gain) if self.gain > 0 else self.feed_mm_s

    def tags(self) -> tuple:
        return (self.extrude, self.layer, self.segment)


# Between two exact stops a job is planned, sampled and smoothed as one group (below); a blended run
# longer than this many moves gets an exact stop, so one group's samples stay bounded whatever the job's
# size (a stop every 4096 moves: at ~1 mm moves one dwell of ~0.1 s per 4 m of path).
MAX_GROUP_MOVES = 4096


# ---------------------------------------------------------------------- profile planning
def _corner_speed(u_in, u_out, len_in_mm, len_out_mm, kernel: _Kernel, accel: float, limits: _Limits) -> float:
    """Largest junction speed whose smoothed corner stays inside the tolerance, accel and jerk limits.

    Around a junction at speed w the raw path is V + s(t) u_out for t > 0 and V + s(t) u_in for t < 0
    with |s(t)| <= w|t| + a t^2 / 2. The symmetric kernel k maps the junction to
    V + (u_out - u_in) * int_0^inf k(t) s(t) dt, so the cut is at most |u_out - u_in| (w K1 + a K2 / 2).
    The velocity kink of size w |u_out - u_in| becomes, after the first box of width T, an acceleration
    of kink / T and, after the second, a jerk of kink / T^2; each may use half the configured limit (the
    along-path profile uses the other half).
    """
    g = float(np.linalg.norm(u_out - u_in))
    if g < 1e-12:
        return math.inf
    w_dev = (limits.corner_tolerance_mm / g - 0.5 * accel * kernel.k2_s2) / kernel.k1_s
    w_acc = 0.5 * limits.max_accel_mm_s2 * kernel.box_s / g
    w_jerk = 0.5 * limits.max_jerk_mm_s3 * kernel.box_s ** 2 / g
    # Many small kinks inside one kernel width (a finely sampled curve) add up to curvature
    # kappa ~ |u_out - u_in| / mean chord: centripetal acceleration w^2 kappa and jerk w^3 kappa^2.
    kappa = g / (0.5 * (len_in_mm + len_out_mm))
    w_curv_acc = math.sqrt(0.5 * limits.max_accel_mm_s2 / kappa)
    w_curv_jerk = (0.5 * limits.max_jerk_mm_s3 / kappa ** 2) ** (1.0 / 3.0)
    return min(w_dev, w_acc, w_jerk, w_curv_acc, w_curv_jerk)


@dataclass
class _Edge:
    """Where a group starts: its start time and first sample, and the dwell half it begins with (the
    second half of the stop that ended the group before it), or ``None`` for the first group of a path,
    which begins at rest with both halves at its first point."""
    t_s: float = 0.0
    k: int = 0
    point: np.ndarray | None = None


def _junction_speeds(moves: list[_Move], udir, length, cap, accel, kernel, limits) -> np.ndarray:
    """Junction speeds w[0..k] (w[0] = w[k] = 0): corner limits, then the forward pass (what acceleration
    allows) and the backward pass (what deceleration allows). A corner too slow to blend becomes an exact
    stop (``stop_after`` on the move before it)."""
    k = len(moves)
    w = np.zeros(k + 1)
    limit = np.zeros(k + 1)
    for i in range(1, k):
        if moves[i - 1].stop_after:
            limit[i] = 0.0
        else:
            c = _corner_speed(udir[i - 1], udir[i], length[i - 1], length[i], kernel, accel, limits)
            limit[i] = min(c, cap[i - 1], cap[i])
            if limit[i] < _MIN_CORNER_SPEED_MM_S:
                limit[i] = 0.0
                moves[i - 1].stop_after = True
    for i in range(1, k):
        w[i] = min(limit[i], math.sqrt(w[i - 1] ** 2 + 2.0 * accel * length[i - 1]))
    for i in range(k - 1, 0, -1):
        w[i] = min(w[i], math.sqrt(w[i + 1] ** 2 + 2.0 * accel * length[i]))
    return w


def _sample_profile(moves: list[_Move], accel: float, kernel: _Kernel, limits: _Limits, joint_max_mm_s: float,
                    edge: _Edge | None = None, last: bool = True):
    """Raw (unsmoothed) constant-acceleration profile over one group of moves, sampled on the path's
    global grid t = k * period.

    Every exact stop is a dwell in two halves at the stop point: the first with the flags of the move
    before it, the second with those of the move after it. A group begins with the second half of the
    stop before it (``edge``; the first group with both halves at its first point) and, unless ``last``,
    ends with the first half of its own last stop; the last group ends with both halves. Cutting the path
    in the middle of a dwell, where the raw path rests for longer than the smoothing kernel's half width
    on both sides, makes each group's smoothing and differences exactly those of the whole path.

    Returns positions (N,3), extrude/layer/segment, the group's end (time, first sample after it, the
    stop point) and the sample count of the whole path if ``last``.
    """
    dt = limits.period_s
    edge = edge or _Edge()
    k = len(moves)
    length = np.array([np.linalg.norm(m.end - m.start) for m in moves])
    udir = np.array([(m.end - m.start) / ln for m, ln in zip(moves, length)])
    cap = np.array([m.cap(joint_max_mm_s) for m in moves])
    w = _junction_speeds(moves, udir, length, cap, accel, kernel, limits)

    dwell_s = kernel.support_s + 4 * dt  # longer than the kernel: the smoothed path reaches the stop point
    el_start, el_dir, el_w, el_v, el_ta, el_tc, el_td, el_dur, el_tags = [], [], [], [], [], [], [], [], []

    def add(point, direction, w_in, v_peak, t_acc, t_cr, t_dec, dur, tags):
        el_start.append(point)
        el_dir.append(direction)
        el_w.append(w_in)
        el_v.append(v_peak)
        el_ta.append(t_acc)
        el_tc.append(t_cr)
        el_td.append(t_dec)
        el_dur.append(dur)
        el_tags.append(tags)

    def add_dwell(point, tags):
        add(point, np.zeros(3), 0.0, 0.0, 0.0, 0.0, 0.0, dwell_s / 2, tags)

    first = moves[0]
    if edge.point is None:
        add_dwell(first.start, (False, first.layer, -1))  # at rest; the extruder may switch on at
    add_dwell(first.start if edge.point is None else edge.point, first.tags())  # the dwell's middle
    for i, m in enumerate(moves):
        w_in, w_out, ln = w[i], w[i + 1], length[i]
        v_peak = min(cap[i], math.sqrt(accel * ln + 0.5 * (w_in ** 2 + w_out ** 2)))
        v_peak = max(v_peak, w_in, w_out)
        t_acc = (v_peak - w_in) / accel
        t_dec = (v_peak - w_out) / accel
        d_acc = (v_peak ** 2 - w_in ** 2) / (2 * accel)
        d_dec = (v_peak ** 2 - w_out ** 2) / (2 * accel)
        t_cr = max(0.0, ln - d_acc - d_dec) / v_peak if v_peak > 0 else 0.0
        add(m.start, udir[i], w_in, v_peak, t_acc, t_cr, t_dec, t_acc + t_cr + t_dec, m.tags())
        if i == k - 1:
            add_dwell(m.end, m.tags())  # first half: this move's flags
            if last:
                add_dwell(m.end, (False, m.layer, -1))
        elif m.stop_after:
            add_dwell(m.end, m.tags())
            add_dwell(m.end, moves[i + 1].tags())  # second half: the next move's

    dur = np.array(el_dur)
    t0 = np.cumsum(np.concatenate([[edge.t_s], dur]))  # the whole path's element start times, in order
    t_end = float(t0[-1])
    if last:
        k_end = int(math.ceil(t_end / dt)) + 1
    else:
        k_end = _first_sample_at(t_end, dt)
    t = np.arange(edge.k, k_end) * dt
    e = np.clip(np.searchsorted(t0, t, side="right") - 1, 0, len(dur) - 1)
    tau = np.clip(t - t0[e], 0.0, dur[e])
    wv, vp = np.array(el_w)[e], np.array(el_v)[e]
    ta, tc, td = np.array(el_ta)[e], np.array(el_tc)[e], np.array(el_td)[e]
    s_acc = wv * np.minimum(tau, ta) + 0.5 * accel * np.minimum(tau, ta) ** 2
    s_cr = vp * np.clip(tau - ta, 0.0, tc)
    t3 = np.clip(tau - ta - tc, 0.0, td)
    s_dec = vp * t3 - 0.5 * accel * t3 ** 2
    s = s_acc + s_cr + s_dec
    pos = np.array(el_start)[e] + s[:, None] * np.array(el_dir)[e]
    tags = np.array([(int(a), b, c) for a, b, c in el_tags])[e]
    nxt = _Edge(t_end, k_end, moves[-1].end)
    return pos, tags[:, 0].astype(bool), tags[:, 1], tags[:, 2], nxt


def _first_sample_at(t_s: float, dt: float) -> int:
    """The first k with k * dt >= t_s, in the floating point the sampling uses."""
    k = int(math.ceil(t_s / dt))
    while k > 0 and (k - 1) * dt >= t_s:
        k -= 1
    while k * dt < t_s:
        k += 1
    return k


_EDGE_ROWS = 2  # rows of rest beyond a group edge that the second differences need


def _finish(p_raw, extrude, layer, segment, kernel, limits, kin, joint_space=False, k0: int = 0,
            open_start: bool = False, open_end: bool = False) -> Trajectory:
    """Smooth, map to pistons, differentiate. ``open_start`` / ``open_end``: the group continues the path
    there, at rest in a dwell (see :func:`_sample_profile`), so the difference stencils extend into it with
    the edge value (which is what the neighbouring group holds there) instead of one-sided differences."""
    dt = limits.period_s
    smooth = kernel.smooth(p_raw)
    if joint_space:
        q = smooth
        p = kin.forward_pistons(q)
    else:
        p = smooth
        q = kin.inverse_pistons(p)
    lo = _EDGE_ROWS if open_start else 0
    hi = _EDGE_ROWS if open_end else 0
    if lo or hi:
        qx = np.concatenate([np.repeat(q[:1], lo, axis=0), q, np.repeat(q[-1:], hi, axis=0)])
    else:
        qx = q
    qd = np.gradient(qx, dt, axis=0)
    qdd = np.gradient(qd, dt, axis=0)[lo:lo + q.shape[0]]
    qd = qd[lo:lo + q.shape[0]]
    t = (k0 + np.arange(q.shape[0])) * dt
    return Trajectory(dt, t, p, q, qd, qdd, extrude, layer, segment)


# ---------------------------------------------------------------------- job -> moves
def _merge_collinear(points: np.ndarray) -> np.ndarray:
    """Drop repeated points and interior points of straight runs (one move per straight run)."""
    # math.sqrt(d.dot(d)) is np.linalg.norm of a 1-D vector, without its per-call overhead
    keep = [points[0]]
    for pt in points[1:]:
        d = pt - keep[-1]
        if math.sqrt(d.dot(d)) > _MIN_MOVE_MM:
            keep.append(pt)
    pts = np.array(keep)
    if len(pts) <= 2:
        return pts
    out = [pts[0]]
    for i in range(1, len(pts) - 1):
        a = pts[i] - out[-1]
        b = pts[i + 1] - pts[i]
        cos = float(a @ b) / (math.sqrt(a.dot(a)) * math.sqrt(b.dot(b)))
        if cos < _COLLINEAR_COS:
            out.append(pts[i])
    out.append(pts[-1])
    return np.array(out)


def _joint_gains(kin, pts) -> np.ndarray:
    """max_i |J_i u| at five points along each move of the polyline ``pts`` (u its direction): piston
    speed per unit task speed, for all moves in one Jacobian evaluation."""
    a, b = pts[:-1], pts[1:]
    u = np.array([(bb - aa) / np.linalg.norm(bb - aa) for aa, bb in zip(a, b)]).reshape(-1, 3)
    probes = (a[:, None, :] + np.linspace(0.0, 1.0, 5)[None, :, None] * (b - a)[:, None, :]).reshape(-1, 3)
    jac = kin.jacobian(probes).reshape(len(a), 5, 3, 3)
    return np.abs(np.einsum("mnij,mj->mni", jac, u)).max(axis=(1, 2))


def _move(kin, a, b, feed_mm_s, extrude, layer, segment, stop_after=False) -> _Move:
    gain = float(_joint_gains(kin, np.array([a, b]))[0])
    return _Move(a.copy(), b.copy(), feed_mm_s, gain, extrude, layer, segment, stop_after)


def _job_groups(job, limits: _Limits, kin, speed_scale: float):
    """The job's moves in groups, each ending in an exact stop (a layer change, a print/travel switch, or
    :data:`MAX_GROUP_MOVES` moves since the last stop); a group is yielded once the move after it exists.

    Collinear runs inside a segment are one move; between layers a vertical move up to the next layer's z
    and a horizontal travel to its first point are inserted, each ending in an exact stop. The extruder
    switches only at an exact stop.
    """
    moves: list[_Move] = []
    seg_index = -1
    prev_end = None
    prev_kind = None
    travel = min(limits.travel_speed_mm_s * speed_scale, limits.max_speed_mm_s)
    for li, layer in enumerate(job.layers):
        for seg in layer.segments:
            seg_index += 1
            pts = np.asarray(seg.points, dtype=float)
            extrude = seg.kind == "print"
            if seg.feed_mm_s is not None:
                feed = seg.feed_mm_s
            else:
                feed = limits.print_speed_mm_s if extrude else limits.travel_speed_mm_s
            feed = min(feed * speed_scale, limits.max_speed_mm_s)
            new: list[_Move] = []
            if prev_end is not None and np.linalg.norm(pts[0] - prev_end) > _MIN_MOVE_MM:
                # a gap (between layers): vertical move to the new z, then a horizontal travel
                up = np.array([prev_end[0], prev_end[1], pts[0, 2]])
                for a, b in ((prev_end, up), (up, pts[0])):
                    if np.linalg.norm(b - a) > _MIN_MOVE_MM:
                        if moves:
                            moves[-1].stop_after = True
                        new.append(_move(kin, a, b, travel, False, li, -1, stop_after=True))
                prev_kind = None
            pts = _merge_collinear(pts)
            if moves and prev_kind is not None and prev_kind != extrude:
                moves[-1].stop_after = True  # the extruder switches only at an exact stop
            if len(pts) > 1:
                gains = _joint_gains(kin, pts)
                # rows of the merged polyline, a fresh array no one writes to: views, not copies
                new.extend(_Move(a, b, feed, float(g), extrude, li, seg_index)
                           for a, b, g in zip(pts[:-1], pts[1:], gains.tolist()))
            for m in new:
                if moves and moves[-1].stop_after:  # a group is complete once the move after it exists
                    yield moves
                    moves = []
                moves.append(m)
                if len(moves) >= MAX_GROUP_MOVES and not m.stop_after:
                    m.stop_after = True  # bounds one group's samples whatever the job's size
            if len(pts) > 1:
                prev_kind = extrude
            prev_end = pts[-1]
    if moves:
        yield moves


def _joint_excess(traj: Trajectory, limits: _Limits) -> float:
    """Largest ratio of joint speed or acceleration to its limit."""
    v = np.abs(traj.qd_mm_s).max() / limits.max_joint_speed_mm_s
    a = np.abs(traj.qdd_mm_s2).max() / limits.max_joint_accel_mm_s2
    return max(v, a)


def _fit_joint_limits(moves_at, accel, kernel, limits: _Limits, kin, edge: _Edge | None = None,
                      last: bool = True):
    """Sample the moves of ``moves_at(scale) -> (moves, joint speed limit)`` (``scale``, 1 and then
    smaller, slows them) at ``accel`` and replan until the joint speeds and accelerations fit: near the
    edge of the workspace the Jacobian turns task limits into larger joint ones, so each of up to 4 tries
    divides the scale and the acceleration by the excess (+5 %). One group at a time (its ends are at
    rest, so slowing it leaves the others as they are). Returns the trajectory and the edge after it,
    ``(None, None)`` when ``moves_at`` gives no move."""
    scale = 1.0
    traj = nxt = None
    for _ in range(4):
        moves, joint_max = moves_at(scale)
        if not moves:
            return None, None
        p_raw, ext, lay, seg, nxt = _sample_profile(moves, accel, kernel, limits, joint_max, edge, last)
        traj = _finish(p_raw, ext, lay, seg, kernel, limits, kin, k0=edge.k if edge else 0,
                       open_start=edge is not None and edge.point is not None, open_end=not last)
        excess = _joint_excess(traj, limits)
        if excess <= 1.0:
            break
        scale /= excess * 1.05
        accel /= excess * 1.05
    return traj, nxt


def _lookahead(it):
    """(item, is_last) for each item of ``it``."""
    it = iter(it)
    try:
        cur = next(it)
    except StopIteration:
        return
    for nxt in it:
        yield cur, False
        cur = nxt
    yield cur, True


def _fresh(moves: list[_Move]) -> list[_Move]:
    """Copies whose stop flags a try may change (corner stops depend on the acceleration tried)."""
    return [replace(m) for m in moves]


class JobPath:
    """A job's reference, produced in pieces: [approach from ``start_q_mm``] + [warm-up, :func:`prime`] +
    the job, one group of moves between exact stops at a time + final hold. The approach, warm-up and hold
    carry layer -1 (not job samples). The pieces played back to back are the path: :func:`build` is their
    concatenation, and the preparation process streams them with bounded memory (docs/control.md).

    ``speed_scale`` multiplies every feed (still capped by the limits). The job is checked against the rig
    here, before any piece: a :class:`JobError` names the layer/segment/point out of reach.
    """

    def __init__(self, job, cfg, kin, speed_scale: float = 1.0, start_q_mm=None):
        from pneu.job import check_against_rig

        if not speed_scale > 0:
            raise JobError(f"speed scale must be positive, got {speed_scale!r}")
        check_against_rig(job, kin, cfg.limits)
        self.job, self.cfg, self.kin = job, cfg, kin
        self.speed_scale = float(speed_scale)
        self.start_q_mm = None if start_q_mm is None else np.asarray(start_q_mm, dtype=float)
        self.limits = _Limits.from_config(cfg)
        self.kernel = _Kernel(self.limits)
        self.samples = 0  # yielded so far

    def _groups(self):
        """The job's groups as trajectories, each with the path's global sample numbering."""
        limits, kernel, kin = self.limits, self.kernel, self.kin
        accel = 0.5 * limits.max_accel_mm_s2
        joint = limits.max_joint_speed_mm_s
        edge = None
        for moves, last in _lookahead(_job_groups(self.job, limits, kin, self.speed_scale)):
            traj, edge = _fit_joint_limits(lambda scale, moves=moves: (_fresh(moves), joint * scale), accel,
                                           kernel, limits, kin, edge, last)
            yield traj

    def pieces(self):
        """The path's pieces in playing order, each to be played whole after the one before."""
        cfg, kin = self.cfg, self.kin
        n_hold = max(2, int(round(self.limits.hold_s / self.limits.period_s)))
        groups = self._groups()
        first = next(groups, None)
        if first is None:  # a job of single points: hold at its first point
            first = hold(kin.inverse_pistons(self.job.layers[0].segments[0].points[0]), n_hold, cfg, kin)
        warm = prime(first.p_mm[0], cfg, kin)
        lead = [warm] if warm is not None else []
        if self.start_q_mm is not None:
            lead.insert(0, move_to(self.start_q_mm, (warm or first).q_mm[0], cfg, kin))
        prev = None
        for piece in lead:
            piece = _after(prev, piece)
            yield self._count(piece)
            prev = piece
        last = _after(prev, first)
        yield self._count(last)
        for traj in groups:
            yield self._count(traj)
            last = traj
        yield self._count(_after(last, hold(last.q_mm[-1], n_hold, cfg, kin)))

    def _count(self, piece: Trajectory) -> Trajectory:
        self.samples += piece.n
        return piece


def _after(prev: Trajectory | None, piece: Trajectory) -> Trajectory:
    """``piece`` without its first sample when that repeats the last of ``prev`` (a rest point where one
    piece ends and the next begins is played once)."""
    if prev is not None and prev.n and np.abs(piece.q_mm[0] - prev.q_mm[-1]).max() < 1e-9:
        return piece.slice(1)
    return piece


def concatenate(pieces) -> Trajectory:
    """The pieces played back to back as one trajectory (time from 0)."""
    pieces = [p for p in pieces if p.n]
    dt = pieces[0].period_s
    fields = ("p_mm", "q_mm", "qd_mm_s", "qdd_mm_s2", "extrude", "layer", "segment")
    cat = [np.concatenate([getattr(p, f) for p in pieces]) for f in fields]
    return Trajectory(dt, np.arange(cat[0].shape[0]) * dt, *cat)


def build(job, cfg, kin, speed_scale: float = 1.0, start_q_mm=None) -> Trajectory:
    """The reference for a whole job in one array: :class:`JobPath`'s pieces concatenated."""
    return concatenate(JobPath(job, cfg, kin, speed_scale, start_q_mm).pieces())


def prime(p0_mm, cfg, kin) -> Trajectory | None:
    """The warm-up before a job: lift, ``control.prime_loops`` horizontal circles, back down to ``p0_mm``.

    Every piston runs through both directions several times with the extruder off, so the controller's
    adapted friction scale and its position integral (which takes up the pressure sensors' offsets and the
    valves' null offsets, PLANT.md 5 / 1.3) have settled before the first job sample: measured, this
    removes the mismatched profile's peaks in the first ~1.3 s of a job (docs/control.md 5). The circle
    (radius ``prime_radius_mm``, ``prime_lift_mm`` above p0, at ``prime_speed_mm_s``) shrinks if it would
    leave the reachable space or the soft limits; ``None`` when priming is off or nothing fits.
    """
    c = cfg.control
    if c.prime_loops <= 0:
        return None
    limits = _Limits.from_config(cfg)
    kernel = _Kernel(limits)
    p0 = np.asarray(p0_mm, dtype=float)
    lift = np.array([0.0, 0.0, c.prime_lift_mm])
    angles = np.linspace(0.0, 2.0 * math.pi * c.prime_loops, 36 * c.prime_loops + 1)
    radius = c.prime_radius_mm
    while radius >= 1.0:
        # the circle starts and ends at the lifted point: centre offset by -radius in x
        ring = p0 + lift + radius * np.stack([np.cos(angles) - 1.0, np.sin(angles), 0.0 * angles], axis=1)
        pts = np.vstack([p0, ring, p0])
        q = kin.inverse_pistons(pts) if kin.reachable(pts).all() else None
        if q is not None and q.min() >= cfg.limits.soft_min_y_mm and q.max() <= cfg.limits.soft_max_y_mm:
            break
        radius *= 0.5
    else:
        return None
    speed = min(c.prime_speed_mm_s, limits.travel_speed_mm_s)

    gains = _joint_gains(kin, pts).tolist()

    def moves_at(scale):
        # exact stops after the lift and before the descent; the ring itself is blended
        return [_Move(a.copy(), b.copy(), speed * scale, g, False, -1, -1, stop_after=i in (0, len(pts) - 3))
                for i, (a, b, g) in enumerate(zip(pts[:-1], pts[1:], gains))], limits.max_joint_speed_mm_s

    return _fit_joint_limits(moves_at, 0.5 * limits.max_accel_mm_s2, kernel, limits, kin)[0]


def move_to(q_from_mm, q_to_mm, cfg, kin) -> Trajectory:
    """A jerk-limited straight move in piston space (homing, park, approach); starts and ends at rest.

    Straight in q so every intermediate pose stays inside the stroke box; the task-space path is FK of it.
    Speed and acceleration are the joint limits' halves (an approach need not be fast).
    """
    limits = _Limits.from_config(cfg)
    kernel = _Kernel(limits)
    a = np.asarray(q_from_mm, dtype=float).copy()
    b = np.asarray(q_to_mm, dtype=float).copy()
    if np.linalg.norm(b - a) <= _MIN_MOVE_MM:
        return hold(b, 2, cfg, kin)
    # task speed per unit piston speed along this line: |J^-1 u| (the path is curved in task space)
    u = (b - a) / np.linalg.norm(b - a)
    qs = a + np.linspace(0.0, 1.0, 9)[:, None] * (b - a)
    ps = kin.forward_pistons(qs)
    gain = float(np.linalg.norm(np.linalg.solve(kin.jacobian(ps), np.broadcast_to(u, (9, 3))[..., None]),
                                axis=1).max())
    speed = min(0.5 * limits.max_joint_speed_mm_s, limits.travel_speed_mm_s / gain)
    accel = min(0.25 * limits.max_joint_accel_mm_s2, 0.25 * limits.max_accel_mm_s2 / gain)
    move = _Move(a, b, speed, 0.0, False, -1, -1)  # gain 0: the speed is already a joint-space one
    p_raw, ext, lay, seg, _ = _sample_profile([move], accel, kernel, limits, math.inf)
    return _finish(p_raw, ext, lay, seg, kernel, limits, kin, joint_space=True)


def hold(q_mm, n: int, cfg=None, kin=None) -> Trajectory:
    """Stand still at q for n samples (extruder off)."""
    from pneu import config as _config
    from pneu.kinematics import DeltaKinematics

    cfg = cfg or _config.default()
    kin = kin or DeltaKinematics.from_config(cfg)
    dt = cfg.control.period_s
    n = max(1, int(n))
    q = np.repeat(np.asarray(q_mm, dtype=float)[None, :], n, axis=0)
    p = np.repeat(kin.forward_pistons(q[0])[None, :], n, axis=0)
    z = np.zeros((n, 3))
    return Trajectory(dt, np.arange(n) * dt, p, q, z, z.copy(), np.zeros(n, bool), np.full(n, -1), np.full(n, -1))
