"""Full-rate telemetry: the writer the daemon uses for every job, and the reader for everyone else.

File format (``.tel``), little-endian::

    b"PNEUTEL1"                      8 bytes magic
    uint64 header_length             8 bytes
    header                           header_length bytes of UTF-8 JSON:
                                     {"format": "pneu-telemetry", "version": 1, "fields": [...],
                                      "period_s": 0.001, "job": {...}, "started_utc": ...}
    rows                             float64 x len(fields) per row, one row per control tick

Fields (pneu.rt.shm.TEL_FIELDS): ``seq`` (the loop's tick sequence number, +1 per tick), ``t_s``
(loop time), ``state`` (pneu.rt.states.State), piston references ``q_ref_*`` (mm) and ``qd_ref_*``
(mm/s), measured pistons ``y_*`` (mm), pressures ``p1_*``/``p2_*`` (bar gauge, upper/lower chamber),
valve outputs ``u_*`` (V), ``extrude`` (0/1), ``layer``/``segment`` (0-based job indices, -1 for inserted
moves), ``index`` (fractional path index), ``late_us`` (wake-up lateness), ``compute_us`` (read->write),
``read_us`` (``hal.read`` alone; on the simulated rig this includes integrating the plant).

The file is appended as samples arrive and flushed + fsynced at every layer boundary and at the end,
so a crash loses at most the current layer's tail. Samples lost between the loop and the writer (ring
overrun) show as gaps in ``seq``; the writer counts them (``drops``) and :func:`read` reports them.
A trailing partial row (crash mid-write) is ignored by the reader.
"""

from __future__ import annotations

import json
import os
import struct
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pneu.rt.shm import TEL_FIELDS

MAGIC = b"PNEUTEL1"


class TelemetryWriter:
    def __init__(self, path: Path, period_s: float, job: dict, fields=TEL_FIELDS):
        self.path = Path(path)
        self.fields = tuple(fields)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        header = json.dumps({"format": "pneu-telemetry", "version": 1, "fields": list(self.fields),
                             "period_s": period_s, "job": job, "started_utc": time.time()}).encode()
        self.fh = open(self.path, "wb")
        self.fh.write(MAGIC + struct.pack("<Q", len(header)) + header)
        self.rows = 0
        self.drops = 0
        self.last_seq = None
        self._layer_col = self.fields.index("layer")
        self._last_layer = None

    def append(self, rows: np.ndarray) -> None:
        if len(rows) == 0:
            return
        seq = rows[:, 0]
        if self.last_seq is not None:
            self.drops += int(max(0.0, seq[0] - self.last_seq - 1))
        if len(seq) > 1:
            self.drops += int((np.diff(seq) - 1).clip(min=0).sum())
        self.last_seq = float(seq[-1])
        self.fh.write(np.ascontiguousarray(rows, dtype="<f8").tobytes())
        self.rows += len(rows)
        layers = rows[:, self._layer_col]
        if self._last_layer is not None and (layers != self._last_layer).any() or (
                self._last_layer is None and len(np.unique(layers)) > 1):
            self.sync()  # layer boundary: make everything so far durable
        self._last_layer = float(layers[-1])

    def sync(self) -> None:
        self.fh.flush()
        os.fsync(self.fh.fileno())

    def close(self) -> None:
        if not self.fh.closed:
            self.sync()
            self.fh.close()


@dataclass
class Telemetry:
    header: dict
    data: np.ndarray          # (n, len(fields)) float64
    drops: int                # samples missing by sequence number

    @property
    def fields(self) -> list[str]:
        return self.header["fields"]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.data[:, self.fields.index(name)]

    def columns(self, *names: str) -> np.ndarray:
        return np.stack([self[n] for n in names], axis=1)


def read(path) -> Telemetry:
    """Read a ``.tel`` file; raises ValueError with the reason for a file that is not one."""
    raw = Path(path).read_bytes()
    if len(raw) < 16 or raw[:8] != MAGIC:
        raise ValueError(f"{path}: not a pneu telemetry file")
    (hlen,) = struct.unpack("<Q", raw[8:16])
    if 16 + hlen > len(raw):
        raise ValueError(f"{path}: truncated header")
    header = json.loads(raw[16:16 + hlen])
    nf = len(header["fields"])
    body = raw[16 + hlen:]
    n = len(body) // (8 * nf)
    data = np.frombuffer(body[:n * nf * 8], dtype="<f8").reshape(n, nf).copy()
    drops = 0
    if n > 1:
        drops = int((np.diff(data[:, 0]) - 1).clip(min=0).sum())
    return Telemetry(header, data, drops)
