"""The path a job hands the loop: the approach in front of it, and its streaming into the shared path ring.

Both the API process (pneu.daemon.jobrun) and the headless runner (pneu.rt.headless) start a path with
:func:`with_approach` and stream it with :class:`PathStreamer`, so a headless run plays the same samples
the daemon would.

Ring protocol (single writer, the streamer; single reader, the loop): the streamer sets CTL_TRAJ_TOTAL
(UNKNOWN_TOTAL until the path's end is known), CTL_TRAJ_WRITTEN = 0 and CTL_TRAJ_ID before the loop is
told to start, writes rows ahead of the loop's read index and publishes CTL_TRAJ_WRITTEN after the rows
are in place. It never writes over the two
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


def approach(q_now_mm, q_start_mm, cfg, kin) -> list:
    """The pieces to play before a path starting at ``q_start_mm`` from piston position ``q_now_mm``:
    none when it starts there, else a jerk-limited joint-space move (pneu.control.trajectory.move_to)."""
    from pneu.control.trajectory import move_to

    if np.abs(np.asarray(q_now_mm) - np.asarray(q_start_mm)).max() > APPROACH_FROM_MM:
        return [move_to(q_now_mm, q_start_mm, cfg, kin)]
    return []


def with_approach(q_now_mm, traj, cfg, kin) -> list:
    """The pieces to stream for ``traj`` from piston position ``q_now_mm``: the approach, then the path."""
    return approach(q_now_mm, traj.q_mm[0], cfg, kin) + [traj]


UNKNOWN_TOTAL = 1 << 62  # CTL_TRAJ_TOTAL while a streamed path's length is not known yet


class Pieces:
    """A row source of trajectory pieces played back to back, packed into path-ring rows as they are
    needed. ``pieces`` may be a generator (pneu.control.trajectory.JobPath.pieces: each group is built when
    the ring has room for it). ``layer_offset`` shifts job layers; inserted moves keep layer -1."""

    def __init__(self, pieces, layer_offset: int = 0):
        self._it = iter(pieces)
        self.layer_offset = layer_offset
        self.played: list = []  # every piece taken, in order (the headless runner's record of the path)
        self._cur = None
        self._pos = 0
        self.finished = False  # every row has been handed out
        self._advance()

    def _advance(self) -> None:
        # the next non-empty piece, fetched as soon as the current one is used up, so ``finished`` is known
        # when the last row goes out (the streamer publishes the total before those rows)
        while True:
            self._cur = next(self._it, None)
            self._pos = 0
            if self._cur is None:
                self.finished = True
                return
            self.played.append(self._cur)
            if self._cur.n:
                return

    def first_q_mm(self):
        return None if self._cur is None else self._cur.q_mm[self._pos]

    def fill(self, dst) -> int:
        """Write up to ``len(dst)`` rows into ``dst``; returns how many (0 when finished)."""
        n = 0
        while n < len(dst) and self._cur is not None:
            m = min(len(dst) - n, self._cur.n - self._pos)
            shm.write_path_rows(dst[n:n + m], self._cur, slice(self._pos, self._pos + m), self.layer_offset)
            self._pos += m
            n += m
            if self._pos >= self._cur.n:
                self._advance()
        return n


class Chain:
    """Row sources one after the other (the approach, then the job's)."""

    def __init__(self, sources):
        self.sources = list(sources)

    @property
    def finished(self) -> bool:
        return all(s.finished for s in self.sources)

    def fill(self, dst) -> int:
        n = 0
        for s in self.sources:
            if n == len(dst):
                break
            if not s.finished:
                n += s.fill(dst[n:])
                if not s.finished:
                    break  # nothing more from this one for now: the next must wait its turn
        return n


class PathStreamer:
    """Streams a row source (:class:`Pieces`, :class:`Chain`, or the preparation process's spool) into the
    shared path ring ahead of the loop. The path's length is published (CTL_TRAJ_TOTAL) as soon as the
    source has handed out its last row, before those rows; until then the loop sees UNKNOWN_TOTAL.
    """

    def __init__(self, sh: shm.Shared, source, traj_id: int):
        self.sh = sh
        self.source = source
        self.traj_id = int(traj_id)
        self.written = 0
        self.total: int | None = None
        sh.ctl[shm.CTL_TRAJ_TOTAL] = UNKNOWN_TOTAL
        sh.ctl[shm.CTL_TRAJ_WRITTEN] = 0
        sh.ctl[shm.CTL_TRAJ_ID] = self.traj_id

    @property
    def done(self) -> bool:
        return self.total is not None

    def needs_feed(self, read_index: int) -> bool:
        """Less than half a ring is written ahead of ``read_index``."""
        return self.total is None and self.written - read_index < self.sh.traj_n // 2

    def feed(self, read_index: int) -> None:
        """Write every row the ring has room for, and the source has, ahead of the loop's ``read_index``."""
        sh = self.sh
        n = sh.traj_n
        limit = read_index + n - _RING_SLACK
        while self.total is None and self.written < limit:
            w = self.written
            m = min(limit - w, CHUNK, n - (w % n))  # stop at the ring's wrap
            got = self.source.fill(sh.traj[w % n: w % n + m])
            self.written = w + got
            if self.source.finished:
                self.total = self.written
                sh.ctl[shm.CTL_TRAJ_TOTAL] = self.total  # the end is known before its rows are published
            sh.ctl[shm.CTL_TRAJ_WRITTEN] = self.written  # published after the rows are in place
            if got < m:
                break  # the source has nothing more for now
