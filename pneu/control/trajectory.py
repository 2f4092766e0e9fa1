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
from dataclasses import dataclass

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

    def concat(self, other: "Trajectory", keep_repeat: bool = False) -> "Trajectory":
        """This trajectory followed by ``other``: its first sample dropped if it repeats our last, unless
        ``keep_repeat`` (the samples exactly as pneu.rt.path.PathStreamer streams the two pieces)."""
        if other.n == 0:
            return self
        repeats = self.n and np.abs(other.q_mm[0] - self.q_mm[-1]).max() < 1e-9
        start = 1 if repeats and not keep_repeat else 0
        t0 = self.t_s[-1] + self.period_s if self.n else 0.0
        t_other = t0 + np.arange(other.n - start) * self.period_s
        return Trajectory(
            self.period_s, np.concatenate([self.t_s, t_other]),
            *(np.concatenate([getattr(self, f), getattr(other, f)[start:]])
              for f in ("p_mm", "q_mm", "qd_mm_s", "qdd_mm_s2", "extrude", "layer", "segment")))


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
    speed_mm_s: float
    extrude: bool
    layer: int
    segment: int
    stop_after: bool = False  # exact stop with dwell at the end of this move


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


def _sample_profile(moves: list[_Move], accel: float, kernel: _Kernel, limits: _Limits):
    """Raw (unsmoothed) constant-acceleration profile over the moves, sampled every period.

    Returns positions (N,3) and per-sample extrude/layer/segment, padded with rest at both ends so the
    smoothing starts and ends at rest.
    """
    dt = limits.period_s
    k = len(moves)
    length = np.array([np.linalg.norm(m.end - m.start) for m in moves])
    udir = np.array([(m.end - m.start) / ln for m, ln in zip(moves, length)])
    cap = np.array([m.speed_mm_s for m in moves])
    # junction speeds w[0..k]; w[0] = w[k] = 0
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
    for i in range(1, k):  # forward pass: what acceleration allows
        w[i] = min(limit[i], math.sqrt(w[i - 1] ** 2 + 2.0 * accel * length[i - 1]))
    for i in range(k - 1, 0, -1):  # backward pass: what deceleration allows
        w[i] = min(w[i], math.sqrt(w[i + 1] ** 2 + 2.0 * accel * length[i]))

    dwell_s = kernel.support_s + 4 * dt  # longer than the kernel: the smoothed path reaches the stop point
    # elements: (start point, dir, w_in, v_peak, t_acc, t_cruise, t_dec, duration, tags)
    el_start, el_dir, el_w, el_v, el_ta, el_tc, el_td, el_dur, el_tags = [], [], [], [], [], [], [], [], []

    def add_dwell(point, tags, dur):
        el_start.append(point)
        el_dir.append(np.zeros(3))
        el_w.append(0.0)
        el_v.append(0.0)
        el_ta.append(0.0)
        el_tc.append(0.0)
        el_td.append(0.0)
        el_dur.append(dur)
        el_tags.append(tags)

    first = moves[0]
    add_dwell(first.start, (False, first.layer, -1), dwell_s / 2)  # at rest; the extruder may switch on at
    add_dwell(first.start, (first.extrude, first.layer, first.segment), dwell_s / 2)  # the dwell's middle
    for i, m in enumerate(moves):
        w_in, w_out, ln = w[i], w[i + 1], length[i]
        v_peak = min(cap[i], math.sqrt(accel * ln + 0.5 * (w_in ** 2 + w_out ** 2)))
        v_peak = max(v_peak, w_in, w_out)
        t_acc = (v_peak - w_in) / accel
        t_dec = (v_peak - w_out) / accel
        d_acc = (v_peak ** 2 - w_in ** 2) / (2 * accel)
        d_dec = (v_peak ** 2 - w_out ** 2) / (2 * accel)
        t_cr = max(0.0, ln - d_acc - d_dec) / v_peak if v_peak > 0 else 0.0
        el_start.append(m.start)
        el_dir.append(udir[i])
        el_w.append(w_in)
        el_v.append(v_peak)
        el_ta.append(t_acc)
        el_tc.append(t_cr)
        el_td.append(t_dec)
        el_dur.append(t_acc + t_cr + t_dec)
        el_tags.append((m.extrude, m.layer, m.segment))
        if m.stop_after or i == k - 1:
            nxt = (moves[i + 1].extrude, moves[i + 1].layer, moves[i + 1].segment) if i + 1 < k else (
                False, m.layer, -1)
            add_dwell(m.end, (m.extrude, m.layer, m.segment), dwell_s / 2)  # first half: this move's flags
            add_dwell(m.end, nxt, dwell_s / 2)  # second half: the next move's

    dur = np.array(el_dur)
    t0 = np.concatenate([[0.0], np.cumsum(dur)])
    total = t0[-1]
    n = int(math.ceil(total / dt)) + 1
    t = np.arange(n) * dt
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
    return pos, tags[:, 0].astype(bool), tags[:, 1], tags[:, 2]


def _finish(p_raw, extrude, layer, segment, kernel, limits, kin, joint_space=False) -> Trajectory:
    """Smooth, map to pistons, differentiate."""
    dt = limits.period_s
    smooth = kernel.smooth(p_raw)
    if joint_space:
        q = smooth
        p = kin.forward_pistons(q)
    else:
        p = smooth
        q = kin.inverse_pistons(p)
    qd = np.gradient(q, dt, axis=0)
    qdd = np.gradient(qd, dt, axis=0)
    t = np.arange(q.shape[0]) * dt
    return Trajectory(dt, t, p, q, qd, qdd, extrude, layer, segment)


# ---------------------------------------------------------------------- job -> moves
def _merge_collinear(points: np.ndarray) -> np.ndarray:
    """Drop repeated points and interior points of straight runs (one move per straight run)."""
    keep = [points[0]]
    for pt in points[1:]:
        if np.linalg.norm(pt - keep[-1]) > _MIN_MOVE_MM:
            keep.append(pt)
    pts = np.array(keep)
    if len(pts) <= 2:
        return pts
    out = [pts[0]]
    for i in range(1, len(pts) - 1):
        a = pts[i] - out[-1]
        b = pts[i + 1] - pts[i]
        cos = float(a @ b) / (np.linalg.norm(a) * np.linalg.norm(b))
        if cos < _COLLINEAR_COS:
            out.append(pts[i])
    out.append(pts[-1])
    return np.array(out)


def _joint_speed_cap(kin, a, b, task_cap: float, joint_max: float) -> float:
    """Task speed along a->b so no piston exceeds the joint speed limit: |q'_i| = |J_i u| |p'|."""
    u = (b - a) / np.linalg.norm(b - a)
    pts = a + np.linspace(0.0, 1.0, 5)[:, None] * (b - a)
    gain = np.abs(np.einsum("nij,j->ni", kin.jacobian(pts), u)).max()
    return min(task_cap, joint_max / gain) if gain > 0 else task_cap


def _job_moves(job, limits: _Limits, kin, speed_scale: float, joint_scale: float) -> list[_Move]:
    moves: list[_Move] = []
    seg_index = -1
    prev_end = None
    prev_kind = None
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
            if prev_end is not None and np.linalg.norm(pts[0] - prev_end) > _MIN_MOVE_MM:
                # a gap (between layers): vertical move to the new z, then a horizontal travel
                up = np.array([prev_end[0], prev_end[1], pts[0, 2]])
                for a, b in ((prev_end, up), (up, pts[0])):
                    if np.linalg.norm(b - a) > _MIN_MOVE_MM:
                        cap = _joint_speed_cap(kin, a, b, min(limits.travel_speed_mm_s * speed_scale,
                                                              limits.max_speed_mm_s),
                                               limits.max_joint_speed_mm_s * joint_scale)
                        if moves:
                            moves[-1].stop_after = True
                        moves.append(_Move(a.copy(), b.copy(), cap, False, li, -1, stop_after=True))
                prev_kind = None
            pts = _merge_collinear(pts)
            if moves and prev_kind is not None and prev_kind != extrude:
                moves[-1].stop_after = True  # extruder switches only at an exact stop
            for a, b in zip(pts[:-1], pts[1:]):
                cap = _joint_speed_cap(kin, a, b, feed, limits.max_joint_speed_mm_s * joint_scale)
                moves.append(_Move(a.copy(), b.copy(), cap, extrude, li, seg_index))
            if len(pts) > 1:
                prev_kind = extrude
            prev_end = pts[-1]
    return moves


def _joint_excess(traj: Trajectory, limits: _Limits) -> float:
    """Largest ratio of joint speed or acceleration to its limit."""
    v = np.abs(traj.qd_mm_s).max() / limits.max_joint_speed_mm_s
    a = np.abs(traj.qdd_mm_s2).max() / limits.max_joint_accel_mm_s2
    return max(v, a)


def _fit_joint_limits(moves_at, accel, kernel, limits: _Limits, kin) -> Trajectory | None:
    """Sample the moves ``moves_at(scale)`` (``scale``, 1 and then smaller, slows them) at ``accel`` and
    replan until the joint speeds and accelerations fit: near the edge of the workspace the Jacobian turns
    task limits into larger joint ones, so each of up to 4 tries divides the scale and the acceleration by
    the excess (+5 %). ``None`` when ``moves_at`` gives no move."""
    scale = 1.0
    traj = None
    for _ in range(4):
        moves = moves_at(scale)
        if not moves:
            return None
        p_raw, ext, lay, seg = _sample_profile(moves, accel, kernel, limits)
        traj = _finish(p_raw, ext, lay, seg, kernel, limits, kin)
        excess = _joint_excess(traj, limits)
        if excess <= 1.0:
            break
        scale /= excess * 1.05
        accel /= excess * 1.05
    return traj


def build(job, cfg, kin, speed_scale: float = 1.0, start_q_mm=None) -> Trajectory:
    """The reference for a whole job: [approach from ``start_q_mm``] + [warm-up, :func:`prime`] + job +
    final hold. The approach, warm-up and hold carry layer -1 (not job samples).

    ``speed_scale`` multiplies every feed (still capped by the limits). Raises :class:`JobError` naming the
    layer/segment/point when a point is out of reach.
    """
    from pneu.job import check_against_rig

    if not speed_scale > 0:
        raise JobError(f"speed scale must be positive, got {speed_scale!r}")
    check_against_rig(job, kin, cfg.limits)
    limits = _Limits.from_config(cfg)
    kernel = _Kernel(limits)
    n_hold = max(2, int(round(limits.hold_s / limits.period_s)))
    traj = _fit_joint_limits(lambda scale: _job_moves(job, limits, kin, speed_scale, scale),
                             0.5 * limits.max_accel_mm_s2, kernel, limits, kin)
    if traj is None:  # a job of single points: hold at its first point
        traj = hold(kin.inverse_pistons(job.layers[0].segments[0].points[0]), n_hold, cfg, kin)
    tail = hold(traj.q_mm[-1], n_hold, cfg, kin)
    warm = prime(traj.p_mm[0], cfg, kin)
    if warm is not None:
        traj = warm.concat(traj)
    if start_q_mm is not None:
        head = move_to(start_q_mm, traj.q_mm[0], cfg, kin)
        return head.concat(traj).concat(tail)
    return traj.concat(tail)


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

    def moves_at(scale):
        # exact stops after the lift and before the descent; the ring itself is blended
        return [_Move(a.copy(), b.copy(), _joint_speed_cap(kin, a, b, speed * scale, limits.max_joint_speed_mm_s),
                      False, -1, -1, stop_after=i in (0, len(pts) - 3))
                for i, (a, b) in enumerate(zip(pts[:-1], pts[1:]))]

    return _fit_joint_limits(moves_at, 0.5 * limits.max_accel_mm_s2, kernel, limits, kin)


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
    move = _Move(a, b, speed, False, -1, -1)
    p_raw, ext, lay, seg = _sample_profile([move], accel, kernel, limits)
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
