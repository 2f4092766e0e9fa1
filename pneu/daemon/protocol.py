"""The command protocol (docs/protocol.md): a versioned JSON envelope per request, one reply per request.

Request (frame 1, UTF-8 JSON object; ``submit`` may carry the job document as frame 2)::

    {"v": 1, "id": <any, echoed>, "cmd": "status", "args": {...}}

Reply::

    {"v": 1, "id": ..., "ok": true, "result": {...}}
    {"v": 1, "id": ..., "ok": false, "error": {"code": "bad_args", "message": "..."}}

Validation here is complete and cheap (types, ranges, unknown keys): the API never passes an
unchecked value on to the loop. A message over ``daemon.max_message_bytes`` is dropped by ZeroMQ
itself (ZMQ_MAXMSGSIZE) before it is read.
"""

from __future__ import annotations

import json
import math
from typing import Any

VERSION = 1
MAX_ENVELOPE_BYTES = 1 << 20  # frame 1; jobs travel in frame 2 or by path


class ProtocolError(Exception):
    def __init__(self, code: str, message: str):
        super().__init__(message)
        self.code = code
        self.message = message


def _finite(v) -> bool:
    """A JSON number that is a finite float; ints too large for a float are not (fuzz finding: 10**400
    raised OverflowError inside math.isfinite)."""
    try:
        return math.isfinite(v)
    except OverflowError:
        return False


def _number(lo=None, hi=None):
    def check(v):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not _finite(v):
            return "a finite number"
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            return f"a number in [{lo:g}, {hi:g}]"
        return None
    return check


def _integer(lo=0):
    def check(v):
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            return f"an integer >= {lo}"
        return None
    return check


def _string(v):
    return None if isinstance(v, str) and 0 < len(v) <= 4096 else "a non-empty string (<= 4096 chars)"


def _boolean(v):
    return None if isinstance(v, bool) else "true or false"


def _object(v):
    return None if isinstance(v, dict) else "an object"


def _triple(v):
    if (not isinstance(v, list) or len(v) != 3
            or any(isinstance(c, bool) or not isinstance(c, (int, float)) or not _finite(c) for c in v)):
        return "a list of 3 finite numbers"
    return None


# command -> {arg: (check, required)}
COMMANDS: dict[str, dict[str, tuple[Any, bool]]] = {
    "ping": {},
    "status": {},
    "jobs": {},
    "submit": {"path": (_string, False), "job": (_object, False), "name": (_string, False),
               "speed_scale": (_number(0.05, 1.0), False), "start_layer": (_integer(1), False)},
    "cancel": {"job_id": (_integer(1), True)},
    "resume_job": {"job_id": (_integer(1), True), "layer": (_integer(1), False)},
    "reorder": {"job_id": (_integer(1), True), "position": (_integer(1), True)},
    "home": {},
    "enable": {},
    "disable": {},
    "pause": {},
    "resume": {},
    "abort": {},
    "estop": {},
    "reset": {},
    "override": {"factor": (_number(0.05, 1.0), True)},
    "move": {"y_mm": (_triple, True)},
    "stream": {"on": (_boolean, True)},
    "shutdown": {},
    # identification programs (docs/identify.md): the table (float64 little-endian, n rows of q_ref x3,
    # open loop x3 (0/1), valve volts x3) travels as frame 2
    "program": {"name": (_string, True), "window_lo_mm": (_triple, True), "window_hi_mm": (_triple, True),
                "max_speed_mm_s": (_number(1e-3, 1e4), True), "stop_axis": (_number(-1, 2), False),
                "stop_travel_mm": (_number(0.0, 1e4), False), "needs_supply": (_boolean, True),
                "release_slack_mm": (_number(1e-6, 1e4), False), "release_mm_per_n": (_number(0.0, 1e4), False),
                "supply_confirmed": (_boolean, False)},
    "program_status": {},
    "program_record": {},
    "controller_values": {"identified": (_object, False)},  # absent: the nominal values
}


def parse_request(frame: bytes) -> tuple[Any, str, dict]:
    """(id, cmd, args) of a request frame, or :class:`ProtocolError` (the id is recovered when possible)."""
    if len(frame) > MAX_ENVELOPE_BYTES:
        raise ProtocolError("too_large", f"envelope of {len(frame)} bytes exceeds {MAX_ENVELOPE_BYTES}; "
                                         "send the job as frame 2 or by path")
    try:
        doc = json.loads(frame)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ProtocolError("bad_json", f"request is not valid JSON: {exc}") from None
    except RecursionError:
        raise ProtocolError("bad_json", "request nested too deeply") from None
    if not isinstance(doc, dict):
        raise ProtocolError("bad_envelope", "request must be a JSON object")
    rid = doc.get("id")
    if not (rid is None or isinstance(rid, (str, int)) and not isinstance(rid, bool)):
        rid = None
    v = doc.get("v")
    if isinstance(v, bool) or v != VERSION:  # JSON true is not the number 1 (fuzz finding)
        raise RequestError(rid, "unsupported_version", f"protocol version {v!r} not supported (this daemon speaks v{VERSION})")
    extra = set(doc) - {"v", "id", "cmd", "args"}
    if extra:
        raise RequestError(rid, "bad_envelope", f"unknown envelope key {sorted(map(str, extra))[0]!r}")
    cmd = doc.get("cmd")
    if not isinstance(cmd, str) or cmd not in COMMANDS:
        raise RequestError(rid, "unknown_command", f"unknown command {cmd!r}; known: {', '.join(COMMANDS)}")
    args = doc.get("args", {})
    if args is None:
        args = {}
    if not isinstance(args, dict):
        raise RequestError(rid, "bad_args", "args must be an object")
    spec = COMMANDS[cmd]
    for key, value in args.items():
        if key not in spec:
            raise RequestError(rid, "bad_args", f"{cmd}: unknown argument {str(key)[:64]!r}")
        why = spec[key][0](value)
        if why:
            raise RequestError(rid, "bad_args", f"{cmd}: {key} must be {why}")
    for key, (_, required) in spec.items():
        if required and key not in args:
            raise RequestError(rid, "bad_args", f"{cmd}: missing argument {key!r}")
    return rid, cmd, args


class RequestError(ProtocolError):
    def __init__(self, rid, code, message):
        super().__init__(code, message)
        self.rid = rid


def reply_ok(rid, result: dict | None = None) -> bytes:
    return json.dumps({"v": VERSION, "id": rid, "ok": True, "result": result or {}},
                      separators=(",", ":"), allow_nan=False, default=_plain).encode()


def reply_error(rid, code: str, message: str) -> bytes:
    return json.dumps({"v": VERSION, "id": rid, "ok": False, "error": {"code": code, "message": message}},
                      separators=(",", ":"), default=_plain).encode()


def request(cmd: str, args: dict | None = None, rid=None) -> bytes:
    return json.dumps({"v": VERSION, "id": rid, "cmd": cmd, "args": args or {}}, separators=(",", ":")).encode()


def _plain(o):
    import numpy as np
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
