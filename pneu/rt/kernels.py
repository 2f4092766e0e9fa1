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
from pneu.rt.states import MARGIN_NAMES

# Status-block slots as literals: numba bakes module constants into the machine code it caches, and its
# cache is keyed on this file alone, so slots read from shm.STATUS_SLOT would go stale in the cache when
# shm.STATUS_FIELDS changes. The check below makes such a change fail at import until these are updated
# (and this file's change refreshes the cache).
_ST_T, _ST_STATE, _ST_TICK = 0, 1, 9
_ST_INDEX, _ST_RATE, _ST_LAYER, _ST_SEGMENT = 18, 19, 21, 22
_ST_HOLD = 23
_ST_HSTEP, _ST_MOVING, _ST_MAXC = 26, 37, 15
_HIST_LAST = 5000
_SLOTS = {"t_s": _ST_T, "state": _ST_STATE, "tick": _ST_TICK, "traj_index": _ST_INDEX, "rate": _ST_RATE,
          "layer": _ST_LAYER, "segment": _ST_SEGMENT, "hold_a": _ST_HOLD, "homing_step": _ST_HSTEP,
          "moving": _ST_MOVING, "max_compute_us": _ST_MAXC}
_TEL_MARGIN = 28  # the row's margin and margin_check columns (shm.TEL_FIELDS), literals for the same reason
if (any(shm.STATUS_SLOT[name] != slot for name, slot in _SLOTS.items()) or _HIST_LAST != shm.HIST_BINS - 1
        or shm.TEL_COLUMN["margin"] != _TEL_MARGIN or shm.TEL_COLUMN["margin_check"] != _TEL_MARGIN + 1):
    raise ImportError("pneu.rt.kernels: the status-block slots or telemetry columns differ from pneu.rt.shm; "
                      "update them")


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
           index, late_us, compute_us, read_us, tick, traj_index, rate, homing_step, moving, margins, checked):
    """One telemetry row (the columns of shm.TEL_FIELDS) at ``head % ring``, the compute histogram and the
    loop's part of the status block. ``margins``: the plausibility checks' statistic / threshold of this
    tick, valid when ``checked`` (the row keeps the closest and its index, for the trip snapshot)."""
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
    if checked:
        k = 0
        for m in range(1, margins.shape[0]):
            if margins[m] > margins[k]:
                k = m
        row[_TEL_MARGIN] = margins[k]
        row[_TEL_MARGIN + 1] = k
    else:
        row[_TEL_MARGIN] = np.nan
        row[_TEL_MARGIN + 1] = -1.0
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
           v, v, v, np.zeros((3, 2)), v, 0.0, 0.0, 0.0, -1.0, -1.0, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0,
           np.zeros(len(MARGIN_NAMES)), True)
