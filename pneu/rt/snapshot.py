"""The trip snapshot: the last ~200 ms before a fault, as the check that tripped saw it (docs/security.md,
"Trip snapshot"), so a person at a rig can tell a false trip from a real fault.

The loop does nothing extra for it but two telemetry columns: every tick's row of the shared telemetry ring
(pneu.rt.shm.TEL_FIELDS) already holds the reference, the pistons, the six pressures and the valve commands,
and the loop adds ``margin`` (the closest of the plausibility checks' statistic / threshold that tick, NaN
when they did not run) and ``margin_check`` (which check, an index into MARGIN_NAMES; -1: none). The
trip's own tick is marked in the status block (``fault_seq``: the sequence number of its row). The reader
(the API process, or the headless runner) cuts the rows up to the trip out of the ring when it sees the
fault, and adds the tripped check's statistic and threshold per tick:

- plausibility faults (encoder frozen, pressure stuck / open, supply lost, valve stuck): the loop's own
  per-tick margin; threshold 1. It cannot be recomputed afterwards: those checks carry state over the
  whole path (the supply mean at its start, the run counters), which 200 rows do not hold;
- the safety monitor's checks, which are memoryless per tick: recomputed from the recorded columns with
  the limits the loop used (following error |q_ref - y| against the fault's limit, moved by
  following_error_per_mm_s times each row's reference speed against the trip row's; the piston against
  its soft limit; the chamber pressure against its window; the step per tick against the jump limit);
  at the trip row they are the fault's value and limit;
- the watchdog: the tick's lateness against daemon.late_threshold_s, or the gap between ticks.
Faults with no per-tick statistic (HAL, underrun, homing, program bound) carry the signals only.

The daemon's ring holds daemon.telemetry_ring_s (>= 1 s) of rows and its API process sees the fault
within one pass of its 2 ms poll loop, long before the 200 rows are overwritten; rows overwritten anyway
are left out (each row's ``seq`` is checked), never misattributed. The headless ring has 256 rows and
the runner reads it in the trip tick.
"""

from __future__ import annotations

import math

import numpy as np

from pneu.rt import shm
from pneu.rt.states import MARGIN_NAMES, Fault, fault_text

SNAPSHOT_TICKS = 200
# the plausibility checks' faults: their statistic is the loop's per-tick margin
PLAUSIBILITY_FAULTS = frozenset({Fault.ENCODER_FROZEN, Fault.PRESSURE_STUCK, Fault.PRESSURE_OPEN,
                                 Fault.SUPPLY_LOST, Fault.VALVE_STUCK})
_C = shm.TEL_COLUMN
_DECIMALS = 6  # 1 nm, 1 ubar, 1 uV, 1 us: below every sensor's resolution


def cut_rows(tel: np.ndarray, head: int, last_seq: int, n: int = SNAPSHOT_TICKS) -> np.ndarray:
    """Rows ``last_seq - n + 1 .. last_seq`` of a telemetry ring whose writer has written ``head`` rows
    (fewer when the ring has not reached them yet, or has overwritten some: each row's seq is checked)."""
    ring = tel.shape[0]
    last = min(int(last_seq), int(head) - 1)
    first = max(0, last - n + 1, int(head) - ring)
    if last < first:
        return np.zeros((0, tel.shape[1]))
    seqs = np.arange(first, last + 1)
    rows = tel[seqs % ring]  # a copy
    return rows[rows[:, _C["seq"]] == seqs]


def _axis_cols(prefix: str, axis: int) -> str:
    return f"{prefix}_{'abc'[axis]}"


def statistic(code: int, axis: int, value: float, limit: float, rows: np.ndarray, cfg):
    """(name, unit, statistic per row, threshold per row) of the check behind fault ``code``, or None where
    the fault has no per-tick statistic (module doc)."""
    f = Fault(code)
    n = len(rows)
    if f in PLAUSIBILITY_FAULTS:
        return "closest plausibility margin (statistic / threshold)", "1", rows[:, _C["margin"]], np.ones(n)
    if not 0 <= axis < 3 and f in (Fault.FOLLOWING_ERROR, Fault.SOFT_LIMIT, Fault.PRESSURE, Fault.ENCODER_JUMP):
        return None
    if f is Fault.FOLLOWING_ERROR:
        err = np.abs(rows[:, _C[_axis_cols("q_ref", axis)]] - rows[:, _C[_axis_cols("y", axis)]])
        speed = np.abs(rows[:, _C[_axis_cols("qd_ref", axis)]])
        # the allowance grows with the reference speed from the one the loop tripped on (the newest row)
        allowed = limit + cfg.limits.following_error_per_mm_s * (speed - speed[-1])
        return f"following error |q_ref - y|, axis {'ABC'[axis]}", "mm", err, allowed
    if f is Fault.SOFT_LIMIT:
        return f"piston position, axis {'ABC'[axis]}", "mm", rows[:, _C[_axis_cols("y", axis)]], np.full(n, limit)
    if f is Fault.PRESSURE:
        # the chamber whose reading crossed the window: the one that reads the fault's value at the trip
        p1, p2 = rows[:, _C[_axis_cols("p1", axis)]], rows[:, _C[_axis_cols("p2", axis)]]
        chamber = p1 if n == 0 or not (abs(p2[-1] - value) < abs(p1[-1] - value)) else p2
        return f"chamber pressure, axis {'ABC'[axis]}", "bar", chamber, np.full(n, limit)
    if f is Fault.ENCODER_JUMP:
        y = rows[:, _C[_axis_cols("y", axis)]]
        step = np.abs(np.diff(y, prepend=y[:1])) if n else y
        return f"piston step per tick, axis {'ABC'[axis]}", "mm", step, np.full(n, limit)
    if f is Fault.WATCHDOG_LATE:
        return "tick wake-up lateness", "us", rows[:, _C["late_us"]], np.full(n, cfg.daemon.late_threshold_s * 1e6)
    if f is Fault.WATCHDOG_GAP:
        t = rows[:, _C["t_s"]]
        gap = np.diff(t, prepend=t[:1] - cfg.control.period_s) if n else t
        return "time between ticks", "s", gap, np.full(n, limit)
    return None


def _json_column(a: np.ndarray) -> list:
    return [None if not math.isfinite(v) else v for v in np.round(np.asarray(a, dtype=float), _DECIMALS).tolist()]


def build(rows: np.ndarray, status: dict, cfg) -> dict:
    """The snapshot of the fault held in ``status`` (``Shared.status_dict()``) from its rows (cut_rows):
    the fault's evidence, the trip row, every telemetry column by name, and the check's statistic and
    threshold per row (JSON-ready: NaN as null)."""
    code, axis = int(status["fault_code"]), int(status["fault_axis"])
    value, limit = float(status["fault_value"]), float(status["fault_limit"])
    trip_seq = int(status["fault_seq"])
    seqs = rows[:, _C["seq"]].astype(np.int64)
    hit = np.flatnonzero(seqs == trip_seq)
    columns = {name: _json_column(rows[:, i]) for i, name in enumerate(shm.TEL_FIELDS)}
    columns["margin_check"] = [MARGIN_NAMES[int(c)] if c == c and 0 <= c < len(MARGIN_NAMES) else None
                               for c in rows[:, _C["margin_check"]]]
    out = {
        "ticks": int(len(rows)),
        "trip_seq": trip_seq,
        "trip_row": int(hit[0]) if hit.size else None,  # None: the trip tick wrote no row (a failed read)
        "fault": {"kind": Fault(code).name.lower(), "message": fault_text(status), "code": code, "axis": axis,
                  "value": value, "limit": limit, "rule": int(status["fault_rule"]),
                  "chamber": int(status["fault_chamber"])},
        "statistic": None,
        "columns": columns,
    }
    stat = statistic(code, axis, value, limit, rows, cfg)
    if stat is not None:
        name, unit, values, threshold = stat
        out["statistic"] = {"name": name, "unit": unit}
        columns["statistic"] = _json_column(values)
        columns["threshold"] = _json_column(threshold)
    return out


def take(sh: shm.Shared, cfg, n: int = SNAPSHOT_TICKS) -> dict | None:
    """The snapshot of the fault the loop holds now (None when it holds none), cut from the shared ring."""
    status = sh.status_dict()
    if int(status["fault_code"]) == 0:
        return None
    rows = cut_rows(sh.tel, int(sh.ctl[shm.CTL_TEL_HEAD]), int(status["fault_seq"]), n)
    return build(rows, status, cfg)
