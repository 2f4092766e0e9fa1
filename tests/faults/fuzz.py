"""A seeded generator of bad requests for the pneud command socket (used by test_fuzz_api.py and
bench/soak.py). Every message it makes must be answered with an error object (never ``ok``) in a rig
that is SAFE and not homed; none of them may change the state.

Families (weights in FAMILIES): random bytes, broken JSON, JSON that is not an object, envelopes with
a wrong version / unknown keys / missing or non-string cmd / strange ids, known commands with wrongly
typed, out-of-range, unknown or missing arguments, commands out of order for the state (pause,
resume, abort, reset, enable before homing, move while not READY, cancel/resume_job of jobs that do
not exist), submits with no or two job sources, broken envelopes on the wire (no delimiter frame, junk
in the delimiter, only a delimiter), and envelope frames over the 1 MiB envelope limit.
"""

from __future__ import annotations

import json

import numpy as np

NASTY_VALUES = [None, True, False, 0, -1, 1e308, -1e308, 2 ** 63, -(2 ** 64), 1.5, "", "x" * 5000, "\u0000",
                "\ud7ff", [], {}, [1, 2], [[[]]], {"a": {"b": {}}}, "NaN", "Infinity", 3.0e-320]
RAW_NUMBERS = ["NaN", "Infinity", "-Infinity", "1e999", "-0", "1" * 400]
OUT_OF_ORDER = ["pause", "resume", "abort", "reset", "enable"]
ARG_CMDS = {"override": "factor", "move": "y_mm", "stream": "on", "cancel": "job_id", "resume_job": "job_id"}
ALL_CMDS = ["ping", "status", "jobs", "submit", "cancel", "resume_job", "home", "enable", "disable", "pause",
            "resume", "abort", "estop", "reset", "override", "move", "stream", "shutdown"]
FAMILIES = ("bytes", "json_broken", "json_not_object", "envelope", "args", "order", "submit", "wire", "huge")
WEIGHTS = np.array([14, 12, 8, 16, 22, 10, 6, 8, 0.2])
WEIGHTS = WEIGHTS / WEIGHTS.sum()
HUGE_BYTES = (1 << 20) + 17


def _dump(doc) -> bytes:
    return json.dumps(doc, allow_nan=True).encode()


class BadRequests:
    """``next()`` -> (family, the frames of one request as a DEALER sends them).

    ``exclude`` drops families: a rig that is printing accepts the "order" family's pause/abort, so the
    soak, which fuzzes during prints, leaves it out."""

    def __init__(self, seed: int = 0, exclude=()):
        self.rng = np.random.default_rng(seed)
        self.n = 0
        keep = [i for i, f in enumerate(FAMILIES) if f not in exclude]
        self.families = [FAMILIES[i] for i in keep]
        self.weights = WEIGHTS[keep] / WEIGHTS[keep].sum()

    def _pick(self, seq):
        return seq[int(self.rng.integers(len(seq)))]

    def _nasty(self):
        return self._pick(NASTY_VALUES)

    def next(self):
        fam = self.families[int(self.rng.choice(len(self.families), p=self.weights))]
        self.n += 1
        return fam, getattr(self, "_" + fam)()

    # each returns the list of frames of one request (the DEALER adds nothing; "wire" is sent as is)
    def _bytes(self):
        n = int(self.rng.integers(0, 600))
        body = self.rng.integers(0, 256, n).astype(np.uint8).tobytes()
        if body[:1] in (b"{", b"[") or not body:  # keep it undecodable or empty
            body = b"\xff" + body
        return [b""] + [body]

    def _json_broken(self):
        good = _dump({"v": 1, "id": self.n, "cmd": self._pick(ALL_CMDS), "args": {}})
        cut = int(self.rng.integers(1, len(good)))
        choice = int(self.rng.integers(4))
        if choice == 0:
            body = good[:cut]
        elif choice == 1:
            body = good[:cut] + b"\x00" + good[cut:]
        elif choice == 2:
            body = b"[" * int(self.rng.integers(1000, 200000))
        else:
            body = good.replace(b'"v"', b"v", 1)
        return [b"", body]

    def _json_not_object(self):
        return [b"", _dump(self._pick([[], [1, 2, 3], 7, "status", None, True, [{"v": 1, "cmd": "status"}]]))]

    def _envelope(self):
        choice = int(self.rng.integers(6))
        doc = {"v": 1, "id": self.n, "cmd": self._pick(ALL_CMDS), "args": {}}
        if choice == 0:
            doc["v"] = self._pick([0, 2, "1", 1.5, None, [], True])
        elif choice == 1:
            doc[self._pick(["zzz", "V", "command", "", "args2"])] = self._nasty()
        elif choice == 2:
            doc.pop("cmd")
        elif choice == 3:
            doc["cmd"] = self._pick([None, 1, [], {}, "", "STATUS", "status ", "fly", "x" * 3000])
        elif choice == 4:
            doc.pop("v")
        else:
            doc["id"] = self._nasty()
            doc["v"] = 3  # still wrong: the strange id must not break the error reply
        return [b"", _dump(doc)]

    def _args(self):
        choice = int(self.rng.integers(5))
        if choice == 0:  # args not an object
            doc = {"v": 1, "id": self.n, "cmd": self._pick(ALL_CMDS), "args": self._pick([[], 1, "a", True])}
        elif choice == 1:  # unknown argument on any command
            doc = {"v": 1, "id": self.n, "cmd": self._pick(ALL_CMDS),
                   "args": {self._pick(["x", "factor2", "", "y", "jobid"]): self._nasty()}}
        elif choice == 2:  # wrongly typed / out of range value of the real argument
            cmd = self._pick(list(ARG_CMDS))
            bad = {"override": [0.0, 1.01, 100, -1, "0.5", None, True, [0.5]],
                   "move": [[1, 2], [1, 2, 3, 4], "up", [None, 1, 2], [True, 1, 2], {}, 5],
                   "stream": [1, 0, "yes", None, []],
                   "cancel": [0, -3, 1.5, "1", True, None],
                   "resume_job": [0, -1, 2.5, "7", None]}[cmd]
            doc = {"v": 1, "id": self.n, "cmd": cmd, "args": {ARG_CMDS[cmd]: self._pick(bad)}}
        elif choice == 3:  # missing required argument
            doc = {"v": 1, "id": self.n, "cmd": self._pick(list(ARG_CMDS)), "args": {}}
        else:  # non-finite numbers written as JSON extensions
            cmd = self._pick(["override", "move"])
            raw = self._pick(RAW_NUMBERS)
            body = (f'{{"v":1,"id":{self.n},"cmd":"override","args":{{"factor":{raw}}}}}' if cmd == "override" else
                    f'{{"v":1,"id":{self.n},"cmd":"move","args":{{"y_mm":[100,{raw},100]}}}}')
            return [b"", body.encode()]
        return [b"", _dump(doc)]

    def _order(self):
        choice = int(self.rng.integers(4))
        if choice == 0:
            doc = {"v": 1, "id": self.n, "cmd": self._pick(OUT_OF_ORDER)}
        elif choice == 1:
            doc = {"v": 1, "id": self.n, "cmd": "move", "args": {"y_mm": [250.0, 250.0, 250.0]}}
        elif choice == 2:
            doc = {"v": 1, "id": self.n, "cmd": "cancel", "args": {"job_id": int(self.rng.integers(10 ** 6, 10 ** 9))}}
        else:
            doc = {"v": 1, "id": self.n, "cmd": "resume_job",
                   "args": {"job_id": int(self.rng.integers(10 ** 6, 10 ** 9))}}
        return [b"", _dump(doc)]

    def _submit(self):
        if self.rng.integers(2):
            return [b"", _dump({"v": 1, "id": self.n, "cmd": "submit", "args": {"name": "x"}})]  # no source
        return [b"", _dump({"v": 1, "id": self.n, "cmd": "submit",  # two sources
                            "args": {"path": "/nonexistent.json", "job": {"version": 1}}}), b"{}"]

    def _wire(self):
        choice = int(self.rng.integers(3))
        if choice == 0:
            return [_dump({"v": 1, "cmd": "status"})]  # no delimiter frame
        if choice == 1:
            return [b"junk", _dump({"v": 1, "cmd": "status"})]
        return [b""]  # a delimiter and nothing else

    def _huge(self):
        return [b"", b'{"v":1,"cmd":"status","args":{"pad":"' + b"a" * HUGE_BYTES + b'"}}']
