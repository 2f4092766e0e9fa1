"""pneu-web's side of pneud's sockets (docs/protocol.md), on asyncio: an async command client and the
telemetry subscriber that decimates the loop's full-rate samples for the browsers.

The command client is a DEALER socket speaking the same envelope as :class:`pneu.daemon.client.Client`
(pneu.daemon.protocol), so many requests can be in flight at once and one slow request (a big submit)
never holds up status or an e-stop. ``ZMQ_IMMEDIATE``: a request is only queued on a live connection, so a
request made while pneud is down fails after its timeout instead of being delivered to the next pneud
that starts (a stale "home" must never move the rig later).
"""

from __future__ import annotations

import asyncio
import itertools
import json
import math

import numpy as np
import zmq
import zmq.asyncio

from pneu.daemon import protocol
from pneu.daemon.client import DaemonError
from pneu.rt.shm import TEL_COLUMN as TEL
from pneu.rt.states import State

TRACKING_STATES = (float(State.READY), float(State.PRINTING), float(State.PAUSED))


class AsyncClient:
    def __init__(self, endpoint: str, curve=None, timeout_s: float = 5.0):
        self.endpoint = endpoint
        self.curve = curve
        self.timeout_s = timeout_s
        self.ctx = zmq.asyncio.Context.instance()
        self._ids = itertools.count(1)
        self._waiting: dict[int, asyncio.Future] = {}
        self.sock = self.ctx.socket(zmq.DEALER)
        self.sock.setsockopt(zmq.LINGER, 0)
        self.sock.setsockopt(zmq.IMMEDIATE, 1)
        if curve is not None:
            from pneu.daemon.auth import make_client
            make_client(self.sock, curve)
        self.sock.connect(endpoint)
        self._reader = None

    async def _read(self) -> None:
        while True:
            frames = await self.sock.recv_multipart()
            try:
                reply = json.loads(frames[-1])
            except (ValueError, UnicodeDecodeError):
                continue
            fut = self._waiting.pop(reply.get("id"), None)
            if fut is not None and not fut.done():
                fut.set_result(reply)

    async def call(self, cmd: str, args: dict | None = None, frames: list[bytes] | None = None,
                   timeout_s: float | None = None) -> dict:
        if self._reader is None:
            self._reader = asyncio.ensure_future(self._read())
        timeout = self.timeout_s if timeout_s is None else timeout_s
        rid = next(self._ids)
        fut = asyncio.get_running_loop().create_future()
        self._waiting[rid] = fut
        try:
            await asyncio.wait_for(self.sock.send_multipart([b"", protocol.request(cmd, args, rid)] + list(frames or [])),
                                   timeout)
            reply = await asyncio.wait_for(fut, timeout)
        except asyncio.TimeoutError:
            raise DaemonError(f"no answer from pneud at {self.endpoint} within {timeout:g} s (is it running?)") from None
        finally:
            self._waiting.pop(rid, None)
        if not reply.get("ok"):
            err = reply.get("error") or {}
            raise DaemonError(f"pneud: {err.get('message', 'error')}", err.get("code", "error"))
        return reply.get("result", {})

    def close(self) -> None:
        if self._reader is not None:
            self._reader.cancel()
        self.sock.close(linger=0)


# decimated point columns sent to the page (one row per bucket of ticks)
POINT_FIELDS = ("t_s", "ref_a", "ref_b", "ref_c", "y_a", "y_b", "y_c", "ee_err_mm",
                "p1_a", "p1_b", "p1_c", "p2_a", "p2_b", "p2_c", "u_a", "u_b", "u_c",
                "x_mm", "y_mm", "z_mm", "extrude", "layer")
_REF = [TEL["q_ref_a"], TEL["q_ref_b"], TEL["q_ref_c"]]
_Y = [TEL["y_a"], TEL["y_b"], TEL["y_c"]]
_P = [TEL[k] for k in ("p1_a", "p1_b", "p1_c", "p2_a", "p2_b", "p2_c")]
_U = [TEL["u_a"], TEL["u_b"], TEL["u_c"]]


class Decimator:
    """Full-rate loop samples -> one point per bucket of ``bucket_ticks`` ticks, in a ring of ``window_s``.

    A point carries the bucket's last sample for the signals (references, pistons, pressures, valves,
    position) and the bucket's MAXIMUM end-effector tracking error (|FK(y) - FK(ref)|, Eq. 4.15), so that
    a short error peak is never decimated away. Buckets are aligned to the loop's sequence numbers, so a
    bucket split over two telemetry messages is completed by the second."""

    def __init__(self, kin, period_s: float, rate_hz: float, window_s: float):
        self.kin = kin
        self.bucket_ticks = max(1, int(round(1.0 / (rate_hz * period_s))))
        self.rate_hz = 1.0 / (self.bucket_ticks * period_s)
        self.n = int(round(window_s * self.rate_hz))
        self.ring = np.zeros((self.n, len(POINT_FIELDS)))
        self.count = 0           # points ever written; point k is at ring[k % n]
        self.carry = None        # rows of the unfinished bucket
        self.last_seq = -1
        self.gaps = 0

    def feed(self, rows: np.ndarray) -> int:
        """Add loop rows (TEL_FIELDS columns); returns the number of points completed."""
        if len(rows) == 0:
            return 0
        if self.last_seq >= 0 and rows[0, 0] != self.last_seq + 1:
            self.gaps += 1
        self.last_seq = int(rows[-1, 0])
        if self.carry is not None:
            rows = np.concatenate([self.carry, rows])
        bucket = (rows[:, 0] // self.bucket_ticks).astype(np.int64)
        starts = np.flatnonzero(np.r_[True, bucket[1:] != bucket[:-1]])
        done = len(starts) - 1          # the last bucket may still get samples
        self.carry = rows[starts[-1]:].copy()
        if done == 0:
            return 0
        rows = rows[:starts[-1]]
        ends = np.r_[starts[1:done], len(rows)] - 1
        ee = self.kin.forward_pistons(rows[:, _Y], check=False)
        ee_ref = self.kin.forward_pistons(rows[:, _REF], check=False)
        err = np.linalg.norm(ee - ee_ref, axis=1)
        # the tracking error exists only while the loop tracks a reference (READY, PRINTING, PAUSED); while
        # homing the encoders are not zeroed yet and in SAFE/FAULT/ESTOP nothing tracks: no value (a gap)
        tracking = np.isin(rows[:, TEL["state"]], TRACKING_STATES) & np.isfinite(err)
        err = np.where(tracking, err, np.nan)
        with np.errstate(invalid="ignore"):
            err_max = np.fmax.reduceat(err, starts[:done])  # NaN only where the whole bucket has none
        last = rows[ends]
        pts = np.column_stack([last[:, TEL["t_s"]], last[:, _REF], last[:, _Y], err_max, last[:, _P], last[:, _U],
                               ee[ends], last[:, TEL["extrude"]], last[:, TEL["layer"]]])
        self.count += len(pts) - min(len(pts), self.n)  # points older than the window are never stored
        for p in pts[-self.n:]:
            self.ring[self.count % self.n] = p
            self.count += 1
        return done

    def since(self, cursor: int) -> tuple[np.ndarray, int]:
        """Points after ``cursor`` (at most one window), and the new cursor."""
        first = max(cursor, self.count - self.n)
        idx = np.arange(first, self.count) % self.n
        return self.ring[idx], self.count


def columns(points: np.ndarray) -> dict:
    """Points as {field: [values]} for JSON (rounded: µm, mbar, mV are far below what a plot shows)."""
    digits = {"t_s": 3, "ee_err_mm": 4, "extrude": 0, "layer": 0}
    out = {}
    for j, name in enumerate(POINT_FIELDS):
        col = np.round(points[:, j], digits.get(name, 3))
        # JSON has no NaN (an unhomed rig's encoders give no pose): null, which the plots leave as a gap
        out[name] = col.tolist() if np.isfinite(col).all() else [v if math.isfinite(v) else None for v in col.tolist()]
    return out


class Telemetry:
    """SUB to pneud's telemetry socket: keeps the newest status and feeds the decimator."""

    def __init__(self, endpoint: str, decimator: Decimator, curve=None):
        self.endpoint = endpoint
        self.decimator = decimator
        self.ctx = zmq.asyncio.Context.instance()
        self.sock = self.ctx.socket(zmq.SUB)
        self.sock.setsockopt(zmq.LINGER, 0)
        self.sock.setsockopt(zmq.RCVHWM, 20000)
        if curve is not None:
            from pneu.daemon.auth import make_client
            make_client(self.sock, curve)
        for topic in (b"status", b"samples"):
            self.sock.setsockopt(zmq.SUBSCRIBE, topic)
        self.sock.connect(endpoint)
        self.status: dict | None = None
        self.status_seq = 0
        self.messages = 0

    async def run(self) -> None:
        while True:
            frames = await self.sock.recv_multipart()
            self.messages += 1
            if frames[0] == b"status" and len(frames) >= 2:
                try:
                    self.status = json.loads(frames[1])
                except ValueError:
                    continue
                self.status_seq += 1
            elif frames[0] == b"samples" and len(frames) >= 3:
                try:
                    hdr = json.loads(frames[1])
                    rows = np.frombuffer(frames[2], dtype="<f8").reshape(int(hdr["n"]), len(hdr["fields"]))
                except (ValueError, KeyError):
                    continue
                self.decimator.feed(rows)

    def close(self) -> None:
        self.sock.close(linger=0)
