"""The loop's per-tick array work as numba kernels (target: tick compute p99 <= 150 us, bench/bench_daemon.py).

The loop's logic (states, commands, ramps) stays in Python in :mod:`pneu.rt.loop`; what would take a
dozen small numpy calls per tick (each ~0.3-0.5 us of dispatch for three numbers) is done here in one
compiled call each: sampling the shared path ring at the fractional index, and writing the telemetry
row, the compute histogram and the status block. Measured on the printing tick of sample:circle
(virtual clock; bench/bench_daemon.py gives the real-time numbers): path sampling 6.7 -> ~1 us,
telemetry + status 5.4 -> ~1.5 us p50.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from pneu.rt import shm

_T = shm.STATUS_SLOT
_ST_T, _ST_STATE, _ST_TICK = _T["t_s"], _T["state"], _T["tick"]
_ST_INDEX, _ST_RATE, _ST_LAYER, _ST_SEGMENT = _T["traj_index"], _T["rate"], _T["layer"], _T["segment"]
_ST_HOLD = _T["hold_a"]
_ST_HSTEP, _ST_MOVING, _ST_MAXC = _T["homing_step"], _T["moving"], _T["max_compute_us"]
_HIST_LAST = shm.HIST_BINS - 1


@njit(cache=True, nogil=True)
def sample_path(traj, k, k1, f, r, rate_dot, q_ref, qd_ref, qdd_ref):
    """Interpolate rows ``k`` and ``k1`` of the path ring (fraction ``f``) and time-scale them by the path
    rate r = s': q' r, q'' r^2 + q' r' (d/dt q(s(t)) with s' = r, r' = rate_dot). Returns the ring
    slot of row k, whose tags (extruder, layer, segment) apply: tags are not interpolated."""
    n = traj.shape[0]
    a = k % n
    b = k1 % n
    r2 = r * r
    for j in range(3):
        q_ref[j] = traj[a, j] + (traj[b, j] - traj[a, j]) * f
        qd = traj[a, 3 + j] + (traj[b, 3 + j] - traj[a, 3 + j]) * f
        qdd = traj[a, 6 + j] + (traj[b, 6 + j] - traj[a, 6 + j]) * f
        qd_ref[j] = qd * r
        qdd_ref[j] = qdd * r2 + qd * rate_dot
    return a


@njit(cache=True, nogil=True)
def record(tel, head, st, hist_compute, q_ref, qd_ref, y, p, u, t_s, state, extrude, layer, segment,
           index, late_us, compute_us, read_us, tick, traj_index, rate, homing_step, moving):
    """One telemetry row (the columns of shm.TEL_FIELDS) at ``head % ring``, the compute histogram and the
    loop's part of the status block."""
    row = tel[head % tel.shape[0]]
    row[0] = head
    row[1] = t_s
    row[2] = state
    for j in range(3):
        row[3 + j] = q_ref[j]
        row[6 + j] = qd_ref[j]
        row[9 + j] = y[j]
        row[12 + j] = p[j, 0]
        row[15 + j] = p[j, 1]
        row[18 + j] = u[j]
    row[21] = extrude
    row[22] = layer
    row[23] = segment
    row[24] = index
    row[25] = late_us
    row[26] = compute_us
    row[27] = read_us
    c = int(compute_us)
    hist_compute[c if c < _HIST_LAST else _HIST_LAST] += 1
    st[_ST_T] = t_s
    st[_ST_STATE] = state
    st[_ST_TICK] = tick
    st[_ST_INDEX] = traj_index
    st[_ST_RATE] = rate
    st[_ST_LAYER] = layer
    st[_ST_SEGMENT] = segment
    for j in range(3):
        st[_ST_HOLD + j] = q_ref[j]
    st[_ST_HSTEP] = homing_step
    st[_ST_MOVING] = moving
    if compute_us > st[_ST_MAXC]:
        st[_ST_MAXC] = compute_us


def warm_up() -> None:
    """Compile (or load from numba's cache) both kernels before the loop starts, on scratch arrays."""
    traj = np.zeros((4, len(shm.TRAJ_FIELDS)))
    v = np.zeros(3)
    sample_path(traj, 0, 1, 0.5, 1.0, 0.0, v, v.copy(), v.copy())
    record(np.zeros((2, len(shm.TEL_FIELDS))), 0, np.zeros(len(shm.STATUS_FIELDS)), np.zeros(shm.HIST_BINS, np.int64),
           v, v, v, np.zeros((3, 2)), v, 0.0, 0.0, 0.0, -1.0, -1.0, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0)
