"""The spool between the preparation process and the API process: a job's path, streamed.

One file in /dev/shm (tmpfs: shared memory) per prepared job, mapped by both processes: a header of int64
counters and a ring of ``capacity`` path rows (pneu.rt.shm.TRAJ_FIELDS). The preparation process (single
writer) builds the job's path group by group (pneu.control.trajectory.JobPath) and writes rows while the
ring has room; the API process (single reader) copies them on into the loop's path ring
(pneu.rt.path.PathStreamer) as the loop plays them. So a job of any length costs the ring's memory, and
the first motion waits only for the first group, not the whole job (issue 18).

Counters (x86-64 keeps 8-byte aligned stores atomic and in order; each counter has one writer):
``written`` rows (writer, published after the rows), ``finished`` (writer: 1 when every row is written, 2
when the build failed), ``consumed`` rows (reader), ``cancelled`` (reader: the writer drops the job).
"""

from __future__ import annotations

import os

import numpy as np

from pneu.rt.shm import TRAJ_FIELDS

NF = len(TRAJ_FIELDS)
_WRITTEN, _FINISHED, _CONSUMED, _CANCELLED, _CAPACITY = 0, 1, 2, 3, 4
_HEADER = 8  # int64 slots (64 bytes: the rows start 8-byte aligned)
FINISHED, FAILED = 1, 2


class Spool:
    """A job's spool file; ``create`` for the writer, ``attach`` for the reader."""

    def __init__(self, path: str, capacity: int, mode: str):
        self.path = path
        self.capacity = int(capacity)
        self._map = np.memmap(path, dtype=np.int64, mode=mode, shape=(_HEADER + self.capacity * NF,))
        self.head = self._map[:_HEADER]
        self.rows = self._map[_HEADER:].view(np.float64).reshape(self.capacity, NF)

    @classmethod
    def create(cls, path: str, capacity: int) -> "Spool":
        sp = cls(path, capacity, "w+")
        sp.head[_CAPACITY] = sp.capacity
        return sp

    @classmethod
    def attach(cls, path: str) -> "Spool":
        capacity = int(np.memmap(path, dtype=np.int64, mode="r", shape=(_HEADER,))[_CAPACITY])
        return cls(path, capacity, "r+")

    # ------------------------------------------------------------------ writer
    def room(self) -> int:
        return self.capacity - int(self.head[_WRITTEN] - self.head[_CONSUMED])

    @property
    def written(self) -> int:
        return int(self.head[_WRITTEN])

    def write(self, piece, src: slice, layer_offset: int = 0) -> None:
        """Rows ``src`` of trajectory ``piece`` (no more than :meth:`room`), then publish them."""
        from pneu.rt.shm import write_path_rows

        w = self.written
        start, stop = src.start, src.stop
        while start < stop:
            at = w % self.capacity
            m = min(stop - start, self.capacity - at)
            write_path_rows(self.rows[at:at + m], piece, slice(start, start + m), layer_offset)
            start += m
            w += m
        self.head[_WRITTEN] = w

    def finish(self, state: int = FINISHED) -> None:
        self.head[_FINISHED] = state

    @property
    def cancelled(self) -> bool:
        return bool(self.head[_CANCELLED])

    # ------------------------------------------------------------------ reader
    # The reader reads at its own index and publishes it as ``consumed`` (which frees the rows for the
    # writer) unless it holds: a start the loop refuses rewinds to the last published index and tries again.
    hold = False
    _read: int | None = None

    def _index(self) -> int:
        if self._read is None:
            self._read = int(self.head[_CONSUMED])
        return self._read

    @property
    def failed(self) -> bool:
        return int(self.head[_FINISHED]) == FAILED

    @property
    def finished(self) -> bool:
        """Every row has been written and read (the reader's end of the path)."""
        return int(self.head[_FINISHED]) == FINISHED and self._index() >= int(self.head[_WRITTEN])

    def first_q_mm(self) -> np.ndarray:
        return self.rows[self._index() % self.capacity, 0:3].copy()

    def fill(self, dst) -> int:
        """Copy up to ``len(dst)`` written rows into ``dst``; returns how many."""
        r = self._index()
        n = min(len(dst), int(self.head[_WRITTEN]) - r)
        done = 0
        while done < n:
            at = (r + done) % self.capacity
            m = min(n - done, self.capacity - at)
            dst[done:done + m] = self.rows[at:at + m]
            done += m
        self._read = r + n
        if not self.hold:
            self.head[_CONSUMED] = self._read
        return n

    def rewind(self) -> None:
        """Back to the last published index (the rows after it are still in the ring)."""
        self._read = int(self.head[_CONSUMED])

    def commit(self) -> None:
        self.hold = False
        self.head[_CONSUMED] = self._index()

    def cancel(self) -> None:
        self.head[_CANCELLED] = 1

    def release(self) -> None:
        """The reader is done with it: the writer stops, the file goes (the mappings stay valid)."""
        self.cancel()
        try:
            os.unlink(self.path)
        except FileNotFoundError:
            pass
