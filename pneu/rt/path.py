"""The path a job hands the loop: the approach in front of it, and its streaming into the shared path ring.

Both the API process (pneu.daemon.jobrun) and the headless runner (pneu.rt.headless) start a path with
:func:`with_approach` and stream it with :class:`PathStreamer`, so a headless run plays the same samples
the daemon would.

Ring protocol (single writer, the streamer; single reader, the loop): the streamer sets CTL_TRAJ_TOTAL,
CTL_TRAJ_WRITTEN = 0 and CTL_TRAJ_ID before the loop is told to start, writes rows ahead of the loop's
read index and publishes CTL_TRAJ_WRITTEN after the rows are in place. It never writes over the two
samples the loop interpolates between (``read_index`` and the one after), with two rows of slack for
the index the streamer read being a tick old. The loop trips UNDERRUN when the sample it needs is not
written yet.
"""

from __future__ import annotations

import numpy as np

from pneu.rt import shm

CHUNK = 8192               # rows per copy: bounds the time one top-up holds the API process
APPROACH_FROM_MM = 1e-3    # a path starting farther than this from where the pistons are gets an approach
_RING_SLACK = 4            # rows kept unwritten behind the loop's read index (two interpolated + two of lag)


def with_approach(q_now_mm, traj, cfg, kin) -> list:
    """The pieces to stream for ``traj`` from piston position ``q_now_mm``: the path alone when it starts
    there, else a jerk-limited joint-space approach (pneu.control.trajectory.move_to) in front of it."""
    from pneu.control.trajectory import move_to

    if np.abs(np.asarray(q_now_mm) - traj.q_mm[0]).max() > APPROACH_FROM_MM:
        return [move_to(q_now_mm, traj.q_mm[0], cfg, kin), traj]
    return [traj]


class PathStreamer:
    """Streams trajectory pieces, back to back, into the shared path ring ahead of the loop.

    ``layer_offset`` shifts job layers (a job resumed or split into parts); inserted moves keep layer -1.
    """

    def __init__(self, sh: shm.Shared, pieces: list, traj_id: int, layer_offset: int = 0):
        self.sh = sh
        self.pieces = pieces
        self.offsets = np.cumsum([0] + [p.n for p in pieces])
        self.total = int(self.offsets[-1])
        self.traj_id = int(traj_id)
        self.layer_offset = layer_offset
        self.written = 0
        sh.ctl[shm.CTL_TRAJ_TOTAL] = self.total
        sh.ctl[shm.CTL_TRAJ_WRITTEN] = 0
        sh.ctl[shm.CTL_TRAJ_ID] = self.traj_id

    @property
    def done(self) -> bool:
        return self.written >= self.total

    def needs_feed(self, read_index: int) -> bool:
        """Less than half a ring is written ahead of ``read_index``."""
        return self.written < self.total and self.written - read_index < self.sh.traj_n // 2

    def feed(self, read_index: int) -> None:
        """Write every row the ring has room for ahead of the loop's ``read_index``."""
        sh = self.sh
        n = sh.traj_n
        limit = min(self.total, read_index + n - _RING_SLACK)
        while self.written < limit:
            w = self.written
            m = min(limit - w, CHUNK, n - (w % n))  # stop at the ring's wrap
            k = int(np.searchsorted(self.offsets, w, side="right")) - 1
            piece = self.pieces[k]
            local = w - int(self.offsets[k])
            m = min(m, piece.n - local)  # stop at the piece's end
            shm.write_path_rows(sh.traj[w % n: w % n + m], piece, slice(local, local + m), self.layer_offset)
            self.written = w + m
            sh.ctl[shm.CTL_TRAJ_WRITTEN] = self.written  # published after the rows are in place
