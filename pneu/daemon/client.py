"""A small client of the pneud command socket (used by pneuctl; any ZeroMQ REQ client works the same).

Errors a user can act on become :class:`DaemonError` (a UserError: one line, exit code 2):
no daemon answering, or the daemon's error object (its code is kept in ``.code``).
"""

from __future__ import annotations

import itertools
import json

import zmq

from pneu.daemon import protocol
from pneu.errors import UserError


class DaemonError(UserError):
    def __init__(self, message: str, code: str = "unreachable"):
        super().__init__(message)
        self.code = code


class Client:
    def __init__(self, endpoint: str, timeout_s: float = 5.0, curve=None):
        self.endpoint = endpoint
        self.curve = curve  # (client public, client secret, server public): pneu.daemon.auth.client_curve
        self.timeout_ms = int(timeout_s * 1000)
        self.ctx = zmq.Context.instance()
        self._ids = itertools.count(1)
        self.sock = None
        self._connect()

    def _connect(self) -> None:
        if self.sock is not None:
            self.sock.close(linger=0)
        self.sock = self.ctx.socket(zmq.REQ)
        self.sock.setsockopt(zmq.LINGER, 0)
        if self.curve is not None:
            from pneu.daemon.auth import make_client
            make_client(self.sock, self.curve)
        self.sock.connect(self.endpoint)

    def call(self, cmd: str, args: dict | None = None, frames: list[bytes] | None = None,
             timeout_s: float | None = None) -> dict:
        return self.call_frames(cmd, args, frames, timeout_s)[0]

    def call_frames(self, cmd: str, args: dict | None = None, frames: list[bytes] | None = None,
                    timeout_s: float | None = None) -> tuple[dict, list[bytes]]:
        """As :meth:`call`, also returning the binary frames after the reply (program_record)."""
        rid = next(self._ids)
        msg = [protocol.request(cmd, args, rid)] + list(frames or [])
        self.sock.send_multipart(msg)
        timeout = self.timeout_ms if timeout_s is None else int(timeout_s * 1000)
        if not self.sock.poll(timeout):
            self._connect()  # a REQ socket that lost its reply is unusable: start over
            raise DaemonError(f"no answer from pneud at {self.endpoint} within {timeout / 1000:g} s "
                              "(is it running? start it with `pneud --hal sim` or use `pneuctl print --sim`)")
        parts = self.sock.recv_multipart()
        reply = json.loads(parts[0])
        if not reply.get("ok"):
            err = reply.get("error") or {}
            raise DaemonError(f"pneud: {err.get('message', 'error')}", err.get("code", "error"))
        return reply.get("result", {}), parts[1:]

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close(linger=0)
            self.sock = None


def subscribe(endpoint: str, topics=(b"status",), curve=None) -> zmq.Socket:
    sock = zmq.Context.instance().socket(zmq.SUB)
    sock.setsockopt(zmq.LINGER, 0)
    if curve is not None:
        from pneu.daemon.auth import make_client
        make_client(sock, curve)
    for t in topics:
        sock.setsockopt(zmq.SUBSCRIBE, t)
    sock.connect(endpoint)
    return sock
