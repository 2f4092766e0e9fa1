"""The shared memory between the loop process and the API process (one anonymous MAP_SHARED mapping).

Created by the API process before it forks the loop, so both see the same pages; nothing is named in
/dev/shm and nothing leaks when either process dies. Every block is a fixed-size numpy view:

- ``ctl`` int64: mailbox sequence numbers and ring heads (single writer per slot, see the CTL_* names).
- ``args`` float64: arguments of the pending mailbox command.
- ``status`` float64: the loop's state, fault, counters and progress (field names in STATUS_FIELDS).
- ``hist_late`` / ``hist_compute`` int64: 1 us histograms of wake-up lateness and tick compute time
  (last bin = overflow); percentiles are computed by the reader, so the loop never sorts anything.
- ``tel`` float64 (ring_n, len(TEL_FIELDS)): one row per tick, written by the loop at ``head % ring_n``.
- ``traj`` float64 (traj_n, len(TRAJ_FIELDS)): the prepared path, streamed in by the API process ahead
  of the loop's read index (the loop never waits for, or parses, a job).
- ``prog`` float64 (prog_n, 15), ``prog_hdr`` (16,), ``prog_rec`` (prog_n, 14) (widths: pneu.rt.program
  TABLE_COLUMNS, HDR_N, REC_COLUMNS): pneud's identification program channel (the validated table
  written by the API process, played by the loop from there; the loop records each tick into
  ``prog_rec``). prog_n = 0 where no program is played
  through pneud (headless runs keep their program in-process).
- ``ctrl_vals`` float64 (64,): values for Cmd.CONTROLLER_VALUES (the identification's verification step
  puts candidate identified values into the running controller; pneu.rt.loop._cmd_controller_values).

Mailbox protocol (single producer, single consumer): the writer fills ``args`` and CTL_CMD_CODE, then
increments CTL_CMD_SEQ; the loop executes it at its next tick, writes CTL_CMD_RESULT and sets
CTL_CMD_ACK = CTL_CMD_SEQ. x86-64 keeps stores in order and 8-byte aligned stores are atomic.
"""

from __future__ import annotations

import mmap
import time

import numpy as np

from pneu.rt.program import HDR_N, REC_COLUMNS, TABLE_COLUMNS
from pneu.rt.states import MARGIN_NAMES

CTL_CMD_SEQ, CTL_CMD_ACK, CTL_CMD_CODE, CTL_CMD_RESULT = 0, 1, 2, 3
CTL_TEL_HEAD = 4          # rows written to tel so far (loop)
CTL_TRAJ_WRITTEN = 5      # samples of the current path written to traj (API)
CTL_TRAJ_TOTAL = 6        # samples in the current path (API)
CTL_TRAJ_ID = 7           # id of the path in the ring (API)
CTL_RT_PID = 8
CTL_RT_RUNNING = 9        # 1 while the loop runs, 0 after it has made the outputs safe and exited
CTL_STOP = 10             # API asks the loop to exit
CTL_DONE_ID = 11          # id of the last path that ended (loop)
CTL_DONE_RESULT = 12      # how it ended: a pneu.rt.states.PathResult
CTL_N = 32

STATUS_FIELDS = (
    "t_s", "state", "fault_code", "fault_axis", "fault_value", "fault_limit", "fault_rule", "fault_chamber",
    "homed", "tick",
    "late_ticks", "late_run", "late_run_max", "missed_ticks", "max_late_us", "max_compute_us",
    "max_gap_us", "traj_id", "traj_index", "rate", "override", "layer", "segment",
    "hold_a", "hold_b", "hold_c", "homing_step", "stroke_a", "stroke_b", "stroke_c",
    "rt_fifo", "rt_mlock", "period_s", "virtual", "estop_count", "fault_count", "elapsed_s", "moving",
) + tuple(f"margin_{name}" for name in MARGIN_NAMES) + (  # the plausibility checks' worst over the current path
    "fault_seq",  # the telemetry row (seq) of the tick that tripped: where the trip snapshot ends (pneu.rt.snapshot)
    "program_seq", "program_k", "program_n", "program_result",  # pneud's program channel: which, where, how ended
    "fe_min_mm")  # FERROR's standstill allowance as the loop's safety monitor holds it (pneu.rt.safety)
STATUS_SLOT = {name: i for i, name in enumerate(STATUS_FIELDS)}

TEL_FIELDS = (
    "seq", "t_s", "state",
    "q_ref_a", "q_ref_b", "q_ref_c", "qd_ref_a", "qd_ref_b", "qd_ref_c",
    "y_a", "y_b", "y_c",
    "p1_a", "p1_b", "p1_c", "p2_a", "p2_b", "p2_c",
    "u_a", "u_b", "u_c",
    "extrude", "layer", "segment", "index", "late_us", "compute_us", "read_us",
    # the closest plausibility margin of the tick (statistic / threshold, >= 1 trips; NaN: the checks did not
    # run) and which check it is (index into MARGIN_NAMES, -1: none): the trip snapshot's statistic
    "margin", "margin_check",
)
TEL_COLUMN = {name: i for i, name in enumerate(TEL_FIELDS)}

TRAJ_FIELDS = ("q_a", "q_b", "q_c", "qd_a", "qd_b", "qd_c", "qdd_a", "qdd_b", "qdd_c",
               "extrude", "layer", "segment")


def write_path_rows(dst: np.ndarray, traj, src: slice, layer_offset: int = 0) -> None:
    """Pack trajectory samples ``src`` into path-ring rows ``dst`` (TRAJ_FIELDS order). Job layers are
    shifted by ``layer_offset`` (a job split into parts, or resumed); inserted moves keep layer -1."""
    dst[:, 0:3] = traj.q_mm[src]
    dst[:, 3:6] = traj.qd_mm_s[src]
    dst[:, 6:9] = traj.qdd_mm_s2[src]
    dst[:, 9] = traj.extrude[src]
    lay = traj.layer[src]
    dst[:, 10] = np.where(lay >= 0, lay + layer_offset, -1) if layer_offset else lay
    dst[:, 11] = traj.segment[src]
HIST_BINS = 5001  # 0..4999 us, then overflow
CTRL_VALS_N = 64  # Cmd.CONTROLLER_VALUES: the controller's parameters, pneumatic model, null offsets (V), dead bands


class LoopGone(RuntimeError):
    """The loop did not acknowledge a mailbox command in time (or its process is gone)."""


def post_command(sh: "Shared", cmd: int, *args: float) -> int:
    """Put a command into the loop's mailbox; returns its sequence number. The arguments and the code are
    stored before the sequence number, so the loop never sees a new number with old arguments."""
    for i, a in enumerate(args):
        sh.args[i] = a
    sh.ctl[CTL_CMD_CODE] = int(cmd)
    seq = int(sh.ctl[CTL_CMD_SEQ]) + 1
    sh.ctl[CTL_CMD_SEQ] = seq
    return seq


def command_result(sh: "Shared", seq: int) -> int | None:
    """The loop's answer (a Refusal code) to command ``seq``, or None while it is not acknowledged."""
    return int(sh.ctl[CTL_CMD_RESULT]) if sh.ctl[CTL_CMD_ACK] == seq else None


def wait_command(sh: "Shared", seq: int, timeout_s: float, alive=lambda: True) -> int:
    """Wait for the loop (in another process) to acknowledge command ``seq``; its Refusal code. Raises
    LoopGone after ``timeout_s`` or as soon as ``alive()`` is false."""
    t_end = time.monotonic() + timeout_s
    while sh.ctl[CTL_CMD_ACK] != seq:
        if time.monotonic() > t_end or not alive():
            raise LoopGone("the loop did not take the command")
        time.sleep(0.0001)
    return int(sh.ctl[CTL_CMD_RESULT])


class Shared:
    """All blocks in one mapping; build before fork, use from both sides."""

    def __init__(self, ring_n: int, traj_n: int, prog_n: int = 0):
        self.ring_n = int(ring_n)
        self.traj_n = int(traj_n)
        self.prog_n = int(prog_n)
        sizes = [("ctl", np.int64, (CTL_N,)), ("args", np.float64, (16,)),
                 ("status", np.float64, (len(STATUS_FIELDS),)),
                 ("hist_late", np.int64, (HIST_BINS,)), ("hist_compute", np.int64, (HIST_BINS,)),
                 ("tel", np.float64, (self.ring_n, len(TEL_FIELDS))),
                 ("traj", np.float64, (self.traj_n, len(TRAJ_FIELDS))),
                 ("prog", np.float64, (self.prog_n, TABLE_COLUMNS)), ("prog_hdr", np.float64, (HDR_N,)),
                 ("prog_rec", np.float64, (self.prog_n, REC_COLUMNS)), ("ctrl_vals", np.float64, (CTRL_VALS_N,))]
        total = sum(int(np.prod(shape)) * 8 for _, _, shape in sizes)
        self._map = mmap.mmap(-1, total, flags=mmap.MAP_SHARED, prot=mmap.PROT_READ | mmap.PROT_WRITE)
        offset = 0
        for name, dtype, shape in sizes:
            count = int(np.prod(shape))
            view = np.frombuffer(self._map, dtype=dtype, count=count, offset=offset).reshape(shape)
            setattr(self, name, view)
            offset += count * 8

    def status_dict(self) -> dict[str, float]:
        snap = self.status.copy()
        return {name: float(snap[i]) for i, name in enumerate(STATUS_FIELDS)}


def percentiles_us(hist: np.ndarray, qs=(50.0, 99.0, 99.9)) -> dict[str, float | None]:
    """Percentiles (upper bin edge, us) of a 1 us histogram; None when empty."""
    total = int(hist.sum())
    out: dict[str, float | None] = {}
    if total == 0:
        return {f"p{q:g}": None for q in qs}
    cum = np.cumsum(hist)
    for q in qs:
        rank = max(1, int(np.ceil(q * total / 100.0 - 1e-9)))  # nearest-rank percentile, float-safe
        k = int(np.searchsorted(cum, rank))
        out[f"p{q:g}"] = float(min(k, HIST_BINS - 1) + 1)
    return out
