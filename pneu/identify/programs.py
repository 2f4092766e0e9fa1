"""Program builders for the experiments (pneu.rt.program.Program tables): smooth closed-loop moves,
constant-speed passes, holds, and open-loop valve ramps and steps on one axis while the others hold.

Every builder derives its window from the references it produces (plus the following-error allowance)
and clips it to the soft limits, so a program can only be built if it stays inside them
(pneu.rt.program checks again). Speeds are bounded by ``limits.max_joint_speed_mm_s`` there.
"""

from __future__ import annotations

import functools

import numpy as np

from pneu.config import valve_sign
from pneu.rt.program import Program
from pneu.rt.safety import following_error_min_mm


def command_volts(cfg, fraction):
    """Valve volts for the identification's command fraction of the half range, positive toward filling
    chamber A whatever the wiring (valves.positive_v_fills_chamber, config.valve_sign): the convention
    every step's commands, fitted edges and null offsets are in."""
    half = 0.5 * (cfg.valves.max_v - cfg.valves.min_v)
    return cfg.valves.centre_v + valve_sign(cfg) * half * np.asarray(fraction, dtype=float)


def command_fraction(cfg, u_v):
    """The inverse of :func:`command_volts`: valve volts as the identification's command fraction."""
    half = 0.5 * (cfg.valves.max_v - cfg.valves.min_v)
    return valve_sign(cfg) * (np.asarray(u_v, dtype=float) - cfg.valves.centre_v) / half

WINDOW_SLACK_MM = 1.0      # closed-loop window around the references: the following-error allowance plus this
OPEN_WINDOW_MM = 3.0       # how far an open-loop axis may go from its start before the program trips


def window_margin_mm(cfg) -> float:
    """How far a closed-loop piston may be from its references before a program trips: FERROR's standstill
    allowance (pneu.rt.safety.following_error_min_mm, the most a fault-free held piston lags) plus
    WINDOW_SLACK_MM, so the window never trips where the following-error watch would not."""
    return following_error_min_mm(cfg) + WINDOW_SLACK_MM


def _window(cfg, q_ref):
    lim = cfg.limits
    margin = window_margin_mm(cfg)
    lo = np.maximum(q_ref.min(axis=0) - margin, lim.soft_min_y_mm)
    hi = np.minimum(q_ref.max(axis=0) + margin, lim.soft_max_y_mm)
    return lo, hi


def _program(cfg, name, q_ref, open_loop=None, valve_v=None, max_speed_mm_s=None, **kw):
    n = q_ref.shape[0]
    if open_loop is None:
        open_loop = np.zeros((n, 3), dtype=bool)
    if valve_v is None:
        valve_v = np.full((n, 3), cfg.valves.centre_v)
    lo, hi = _window(cfg, q_ref)
    if max_speed_mm_s is None:
        # closed loop: the following-error watch bounds where a piston may be, the joint speed limit how fast
        # (a controller overshooting a slow reference is not a runaway; the hard profile's first moves reach
        # ~2.4x their reference speed)
        max_speed_mm_s = cfg.limits.max_joint_speed_mm_s
    return Program(cfg, name, q_ref, open_loop, valve_v, lo, hi, max_speed_mm_s, **kw)


def smooth_profile(n: int) -> np.ndarray:
    """Quintic smoothstep 0 -> 1 over n samples (zero speed and acceleration at both ends)."""
    s = np.linspace(0.0, 1.0, n)
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


def move(cfg, name, q_from, q_to, speed_mm_s: float, hold_s: float = 0.3) -> Program:
    """A smooth move of all three pistons to ``q_to`` at a peak speed of at most ``speed_mm_s`` (quintic:
    peak = 1.875 x distance / duration), then a hold."""
    dt = cfg.control.period_s
    q_from, q_to = np.asarray(q_from, dtype=float), np.asarray(q_to, dtype=float)
    dist = float(np.abs(q_to - q_from).max())
    t_move = max(0.05, 1.875 * dist / speed_mm_s)
    n_move = int(np.ceil(t_move / dt)) + 1
    s = smooth_profile(n_move)[:, None]
    q = np.vstack([q_from + s * (q_to - q_from), np.repeat(q_to[None], max(2, int(hold_s / dt)), axis=0)])
    return _program(cfg, name, q)


def constant_speed_pass(cfg, name, q_start, stroke_mm, speed_mm_s: float, accel_mm_s2: float,
                        hold_s: float = 0.2):
    """All pistons from ``q_start`` by ``stroke_mm`` (signed) with a smooth speed ramp, a cruise at
    ``speed_mm_s`` and a smooth stop; returns (program, cruise mask per tick)."""
    dt = cfg.control.period_s
    t_ramp = max(0.05, 1.5 * speed_mm_s / accel_mm_s2)  # smoothstep speed ramp: peak accel 1.5 v / t_ramp
    n_ramp = int(np.ceil(t_ramp / dt))
    ramp = smooth_profile(n_ramp)
    ramp_dist = float(np.sum(ramp) * dt * speed_mm_s)
    cruise_dist = abs(stroke_mm) - 2.0 * ramp_dist
    if cruise_dist <= 0.0:
        raise ValueError(f"{name}: stroke {stroke_mm} mm too short for {speed_mm_s} mm/s")
    n_cruise = int(cruise_dist / (speed_mm_s * dt))
    v = np.concatenate([ramp, np.ones(n_cruise), ramp[::-1], np.zeros(max(2, int(hold_s / dt)))]) * speed_mm_s
    sign = 1.0 if stroke_mm > 0 else -1.0
    travel = sign * np.concatenate([[0.0], np.cumsum(v[:-1]) * dt])
    q = np.asarray(q_start, dtype=float)[None, :] + travel[:, None]
    cruise = np.zeros(v.shape[0], dtype=bool)
    cruise[n_ramp:n_ramp + n_cruise] = True
    return _program(cfg, name, q), cruise


def open_loop_axis(cfg, name, q_hold, axis: int, spool_cmd, needs_supply: bool = False,
                   stop_travel_mm: float = np.inf, max_speed_mm_s: float = 50.0) -> Program:
    """Axis ``axis`` open loop on the command fraction ``spool_cmd`` (per tick, (u - centre)/half range),
    the other two holding ``q_hold`` in closed loop. The open axis may not leave +-OPEN_WINDOW_MM."""
    val = cfg.valves
    n = len(spool_cmd)
    q = np.repeat(np.asarray(q_hold, dtype=float)[None], n, axis=0)
    open_loop = np.zeros((n, 3), dtype=bool)
    open_loop[:, axis] = True
    valve_v = np.full((n, 3), val.centre_v)
    valve_v[:, axis] = command_volts(cfg, spool_cmd)
    lim = cfg.limits
    lo, hi = _window(cfg, q)
    lo[axis] = max(q_hold[axis] - OPEN_WINDOW_MM, lim.soft_min_y_mm)
    hi[axis] = min(q_hold[axis] + OPEN_WINDOW_MM, lim.soft_max_y_mm)
    return Program(cfg, name, q, open_loop, valve_v, lo, hi, max_speed_mm_s, stop_axis=axis,
                   stop_travel_mm=stop_travel_mm, needs_supply=needs_supply)


def all_open(cfg, name, q_hold, seconds: float) -> Program:
    """Every valve centred (open loop), for the sensors at rest; each piston within +-OPEN_WINDOW_MM."""
    n = int(round(seconds / cfg.control.period_s))
    q = np.repeat(np.asarray(q_hold, dtype=float)[None], n, axis=0)
    lim = cfg.limits
    lo = np.maximum(q[0] - OPEN_WINDOW_MM, lim.soft_min_y_mm)
    hi = np.minimum(q[0] + OPEN_WINDOW_MM, lim.soft_max_y_mm)
    return Program(cfg, name, q, np.ones((n, 3), dtype=bool), np.full((n, 3), cfg.valves.centre_v), lo, hi, 20.0)


@functools.lru_cache(maxsize=32)
def _pose_cached(kin, axis: int, target_mm: float, others_mm: float):
    return _pose_search(kin, axis, target_mm, others_mm)


def pose_with_piston(kin, axis: int, target_mm: float, others_mm: float = 300.0):
    """A platform position (mm) whose inverse kinematics puts piston ``axis`` at ``target_mm`` and keeps
    the other two near ``others_mm``; returns (platform, pistons). Searched once per geometry."""
    p, q = _pose_cached(kin, int(axis), float(target_mm), float(others_mm))
    return p.copy(), q.copy()


def _search_pose(kin, piston_cost):
    """The platform position (mm) that minimises ``piston_cost(pistons)``: the best point of a 50 mm grid
    over the workspace, refined by Nelder-Mead (an unreachable position costs 1e12). Returns (platform,
    pistons or None)."""
    from scipy.optimize import minimize

    def pistons(p):
        try:
            return np.asarray(kin.inverse_pistons(np.asarray(p, dtype=float)), dtype=float)
        except Exception:
            return None

    def cost(p):
        q = pistons(p)
        return 1e12 if q is None else piston_cost(q)

    best = None
    for x in np.arange(-400.0, 401.0, 50.0):
        for y in np.arange(-400.0, 401.0, 50.0):
            for z in np.arange(-150.0, -751.0, -50.0):
                c = cost((x, y, z))
                if best is None or c < best[0]:
                    best = (c, (x, y, z))
    res = minimize(cost, best[1], method="Nelder-Mead", options={"xatol": 1e-3, "fatol": 1e-6, "maxiter": 4000})
    return np.asarray(res.x, dtype=float), pistons(res.x)


def _pose_search(kin, axis: int, target_mm: float, others_mm: float = 300.0):
    """A platform position (mm) whose inverse kinematics puts piston ``axis`` at ``target_mm`` and keeps
    the other two near ``others_mm`` (a pose near one end of one stroke is only reachable with the other
    pistons far from it: the rods would otherwise pass the toggle position). Returns (platform, pistons)."""
    def cost(q):
        rest = [q[j] - others_mm for j in range(3) if j != axis]
        return (q[axis] - target_mm) ** 2 + 1e-3 * float(np.dot(rest, rest))

    p, q = _search_pose(kin, cost)
    if q is None or abs(q[axis] - target_mm) > 0.5:
        raise ValueError(f"no reachable pose with piston {'ABC'[axis]} at {target_mm} mm")
    return p, q


@functools.lru_cache(maxsize=32)
def _poses_cached(kin, targets: tuple):
    return _poses_search(kin, dict(targets))


def pose_with_pistons(kin, targets: dict):
    """A platform position (mm) whose inverse kinematics puts each piston of ``targets`` (axis -> mm) where
    it says; returns (platform, pistons). Searched once per geometry and targets."""
    p, q = _poses_cached(kin, tuple(sorted((int(k), float(v)) for k, v in targets.items())))
    return p.copy(), q.copy()


def _poses_search(kin, targets: dict):
    p, q = _search_pose(kin, lambda q: float(sum((q[i] - v) ** 2 for i, v in targets.items())))
    if q is None or max(abs(q[i] - v) for i, v in targets.items()) > 0.5:
        raise ValueError(f"no reachable pose with pistons at {targets} mm")
    return p, q


MOVE_RAMP_S = 0.3   # speed ramps of a pose move (raised cosine: peak acceleration pi/2 x speed / ramp, 314 mm/s^2 at 60 mm/s)
MOVE_NORM_P = 6     # pistons' speeds combined by a 6-norm: >= the fastest one, smooth where the fastest changes


def task_move(cfg, kin, name, p_from_mm, p_to_mm, speed_mm_s: float, hold_s: float = 0.4) -> Program:
    """A straight platform move with the piston references from the inverse kinematics (every sample an
    assembled pose), timed so that no piston's reference exceeds ``speed_mm_s``: the line is traversed at
    a constant rate of the pistons' combined (6-norm) travel, reached and left by raised-cosine ramps. A
    quintic in task time would reach that speed only at its middle (its mean speed is 53 % of its peak);
    this one cruises at it, so a pose move takes about half the time at the same peak piston speed."""
    dt = cfg.control.period_s
    p0, p1 = np.asarray(p_from_mm, dtype=float), np.asarray(p_to_mm, dtype=float)
    s_f = np.linspace(0.0, 1.0, 2001)
    q_f = np.array([kin.inverse_pistons(p) for p in p0 + s_f[:, None] * (p1 - p0)], dtype=float)
    step = np.sum(np.abs(np.diff(q_f, axis=0)) ** MOVE_NORM_P, axis=1) ** (1.0 / MOVE_NORM_P)
    tau_f = np.concatenate([[0.0], np.cumsum(step)])
    length = float(tau_f[-1])
    t_r = MOVE_RAMP_S
    v = max(min(float(speed_mm_s), length / t_r), 1e-9)   # a short move: the two ramps only, at a lower peak
    t_c = max(0.0, (length - v * t_r) / v)
    n = max(2, int(np.ceil((2.0 * t_r + t_c) / dt)) + 1)
    t = np.arange(n) * dt
    # travel of the raised-cosine ramp up, cruise and ramp down
    up = lambda x: 0.5 * v * (x - t_r / np.pi * np.sin(np.pi * x / t_r))  # noqa: E731
    ramp_len = 0.5 * v * t_r
    tau = np.where(t < t_r, up(np.minimum(t, t_r)),
                   np.where(t < t_r + t_c, ramp_len + v * (t - t_r),
                            length - up(np.clip(2.0 * t_r + t_c - t, 0.0, t_r))))
    tau = np.clip(tau * (length / max(2.0 * ramp_len + v * t_c, 1e-12)), 0.0, length)
    s = np.interp(tau, tau_f, s_f)
    s[-1] = 1.0
    q = np.array([kin.inverse_pistons(p) for p in p0 + s[:, None] * (p1 - p0)], dtype=float)
    q = np.vstack([q, np.repeat(q[-1:], max(2, int(hold_s / dt)), axis=0)])
    return _program(cfg, name, q)
