"""Mutated planner inputs (STL, CSV, G-code) and a runner with `pneuctl plan`'s exit-code contract.

Shared by tests/planning/test_fuzz_inputs.py (a few thousand files, in CI) and bench/fuzz_inputs.py
(as many as asked). Every mutated file must give exit code 0 (it still plans) or 2 with one error line;
anything else (an exception that is not a user error, a traceback, a missing-module name, more than the
time bound for one file) is a failure, reported with the seed file, the mutation and the case number so
that it can be replayed with :func:`make_case`.
"""

from __future__ import annotations

import contextlib
import io
import re
import signal
import time
from argparse import Namespace
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
GCODE_DATA = ROOT / "tests" / "gcode" / "data"

# Options as a user would give them for a small part: coarse STL cells keep a mutated mesh that still
# plans cheap (the fuzz is about the file, not the planner's speed).
STL_OPTIONS = {"cell": 5.0, "layer": 5.0}

SPECIAL_NUMBERS = [b"nan", b"NaN", b"inf", b"-inf", b"1e309", b"-1e308", b"0", b"-0", b"99999999999999",
                   b"-99999999999999", b"1e-300", b"", b"--1", b"1.2.3", b"0x10", b"1,5", b"+", b".",
                   b"1" + b"0" * 200, b"-" + b"9" * 400, b"0." + b"0" * 300 + b"1"]


@dataclass
class Seed:
    name: str
    suffix: str
    data: bytes
    text: bool  # line/number mutations make sense
    options: dict


def make_seeds(directory: Path) -> list[Seed]:
    """Valid inputs of each kind that plan (exit 0) as they are."""
    import trimesh

    directory.mkdir(parents=True, exist_ok=True)
    box = trimesh.creation.box((20.0, 20.0, 20.0))
    seeds = [
        Seed("box_binary", ".stl", box.export(file_type="stl"), False, STL_OPTIONS),
        Seed("box_ascii", ".stl", box.export(file_type="stl_ascii").encode(), True, STL_OPTIONS),
    ]
    rows = ["x,y,z"]
    rows += [f"{x},{y},-300" for x in range(-75, -24, 10) for y in range(-60, -19, 10)]
    rows += [f"{x},{y},-290" for x in range(-60, -19, 10) for y in range(-60, -19, 10)]
    seeds.append(Seed("staggered_csv", ".csv", ("\n".join(rows) + "\n").encode(), True, {}))
    seeds.append(Seed("arcs_gcode", ".gcode", (GCODE_DATA / "arcs_handwritten.gcode").read_bytes(), True, {}))
    seeds.append(Seed("plate_prusa_gcode", ".gcode", (GCODE_DATA / "plate_prusa.gcode").read_bytes(), True, {}))
    return seeds


# ------------------------------------------------------------------------------------------ mutations
def _flip_bits(rng, d: bytes) -> bytes:
    b = bytearray(d)
    for _ in range(int(rng.integers(1, 9))):
        k = int(rng.integers(len(b)))
        b[k] ^= 1 << int(rng.integers(8))
    return bytes(b)


def _random_bytes(rng, d: bytes) -> bytes:
    b = bytearray(d)
    k = int(rng.integers(len(b)))
    n = int(rng.integers(1, 33))
    b[k:k + n] = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
    return bytes(b)


def _truncate(rng, d: bytes) -> bytes:
    return d[:int(rng.integers(0, len(d)))]


def _insert(rng, d: bytes) -> bytes:
    k = int(rng.integers(len(d) + 1))
    return d[:k] + rng.integers(0, 256, int(rng.integers(1, 65)), dtype=np.uint8).tobytes() + d[k:]


def _delete_span(rng, d: bytes) -> bytes:
    k = int(rng.integers(len(d)))
    return d[:k] + d[k + int(rng.integers(1, max(2, len(d) // 4))):]


def _duplicate_span(rng, d: bytes) -> bytes:
    k = int(rng.integers(len(d)))
    n = int(rng.integers(1, max(2, len(d) // 4)))
    return d[:k + n] + d[k:k + n] + d[k + n:]


def _garbage(rng, d: bytes) -> bytes:
    return rng.integers(0, 256, int(rng.integers(0, 2048)), dtype=np.uint8).tobytes()


def _empty(rng, d: bytes) -> bytes:
    return b"" if rng.random() < 0.5 else b"\n \n\t\n"


def _nul_or_high(rng, d: bytes) -> bytes:
    k = int(rng.integers(len(d) + 1))
    return d[:k] + (b"\0" if rng.random() < 0.5 else b"\xff\xfe") + d[k:]


def _number(rng, d: bytes) -> bytes:
    import re
    spans = [m.span() for m in re.finditer(rb"[-+]?\d+\.?\d*", d)]
    if not spans:
        return _flip_bits(rng, d)
    out = bytearray(d)
    for _ in range(int(rng.integers(1, 4))):
        s, e = spans[int(rng.integers(len(spans)))]
        if e > len(out):
            continue
        out[s:e] = SPECIAL_NUMBERS[int(rng.integers(len(SPECIAL_NUMBERS)))]
        spans = [m.span() for m in re.finditer(rb"[-+]?\d+\.?\d*", bytes(out))] or [(0, 0)]
    return bytes(out)


def _lines(rng, d: bytes) -> bytes:
    lines = d.split(b"\n")
    if len(lines) < 2:
        return _insert(rng, d)
    i, j = (int(v) for v in rng.integers(len(lines), size=2))
    op = int(rng.integers(5))
    if op == 0:
        lines[i], lines[j] = lines[j], lines[i]
    elif op == 1:
        del lines[i]
    elif op == 2:
        lines.insert(i, lines[j])
    elif op == 3:
        lines.insert(i, bytes(rng.integers(32, 127, int(rng.integers(0, 40)), dtype=np.uint8)))
    else:
        lines[i] = lines[i].upper() if rng.random() < 0.5 else lines[i][: len(lines[i]) // 2]
    return b"\n".join(lines)


def _splice(rng, d: bytes, others: list[bytes]) -> bytes:
    o = others[int(rng.integers(len(others)))]
    k = int(rng.integers(len(d) + 1))
    return d[:k] + o[int(rng.integers(len(o) + 1)):]


BINARY_MUTATIONS = [_flip_bits, _random_bytes, _truncate, _insert, _delete_span, _duplicate_span, _garbage,
                    _empty, _nul_or_high]
TEXT_MUTATIONS = BINARY_MUTATIONS + [_number, _number, _number, _lines, _lines, _lines]


def make_case(seeds: list[Seed], k: int, base_seed: int = 13) -> tuple[Seed, str, bytes]:
    """Case ``k``: (seed, mutation names, mutated bytes); the same k always gives the same file."""
    rng = np.random.default_rng([base_seed, k])
    seed = seeds[k % len(seeds)]
    data, names = seed.data, []
    for _ in range(int(rng.integers(1, 4))):  # one to three mutations on top of each other
        if rng.random() < 0.08:
            data, name = _splice(rng, data, [s.data for s in seeds if s is not seed]), "splice"
        else:
            pool = TEXT_MUTATIONS if seed.text else BINARY_MUTATIONS
            fn = pool[int(rng.integers(len(pool)))]
            data, name = (fn(rng, data) if data else _insert(rng, data)), fn.__name__.lstrip("_")
        names.append(name)
    return seed, "+".join(names), data


# ------------------------------------------------------------------------------------------ running
class _Timeout(Exception):
    pass


def _alarm(signum, frame):
    raise _Timeout()


@dataclass
class Outcome:
    rc: int
    message: str   # stderr + stdout of the planning entry
    seconds: float


class Planner:
    """`pneuctl plan`'s entry in-process (pneu.cli.cmd_plan) with the CLI's error contract (pneu.cli.main):
    a UserError or kinematics Unreachable is exit code 2 with one line; any other exception propagates."""

    def __init__(self, out_path: Path, config_path: Path = ROOT / "config" / "rig.yaml"):
        from pneu import config
        from pneu.kinematics import DeltaKinematics
        self.cfg = config.load(config_path)
        self.kin = DeltaKinematics.from_config(self.cfg)
        self.out = out_path

    def run(self, path: Path, options: dict, time_bound_s: float) -> Outcome:
        from pneu.cli import cmd_plan
        from pneu.errors import UserError
        args = Namespace(input=str(path), output=str(self.out), layer=options.get("layer"),
                         cell=options.get("cell"), optimizer="best", seed=0, config=None)
        buf = io.StringIO()
        old = signal.signal(signal.SIGALRM, _alarm)
        signal.setitimer(signal.ITIMER_REAL, time_bound_s)
        t0 = time.perf_counter()
        try:
            with contextlib.redirect_stderr(buf), contextlib.redirect_stdout(buf):
                try:
                    rc = cmd_plan._plan(args, self.cfg, self.kin, time.monotonic())
                except UserError as exc:
                    print(f"pneuctl: error: {exc}", file=buf)
                    rc = exc.exit_code
                except ValueError as exc:
                    if type(exc).__name__ != "Unreachable":
                        raise
                    print(f"pneuctl: error: {exc}", file=buf)
                    rc = 2
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, old)
        return Outcome(int(rc), buf.getvalue(), time.perf_counter() - t0)


_ANNOUNCEMENT = re.compile(r"pneuctl: (compiling for this CPU, first run only: |\w+ kernels ready \()")


def problem(out: Outcome) -> str | None:
    """What is wrong with an outcome, or None when it keeps the contract."""
    text = out.message
    if out.rc not in (0, 2):
        return f"exit code {out.rc}"
    if "Traceback" in text or "No module named" in text:
        return "a traceback or a module name in the output"
    if out.rc == 2:
        # a cold kernel cache is announced before the command runs (pneu.kernelcache): not part of the error
        lines = [ln for ln in text.splitlines() if ln.strip() and not _ANNOUNCEMENT.match(ln)]
        if len(lines) != 1 or not lines[0].startswith("pneuctl: error: ") or len(lines[0]) < 24:
            return f"not one error line: {text!r}"
    return None


def fuzz(directory: Path, count: int, time_bound_s: float, base_seed: int = 13, progress=None):
    """Run ``count`` cases; returns (failures [(k, seed, mutation, file, why)], exit-code counts, times)."""
    seeds = make_seeds(directory / "seeds")
    planner = Planner(directory / "job.json")
    failures, counts, times = [], {0: 0, 2: 0}, []
    for k in range(count):
        seed, mutation, data = make_case(seeds, k, base_seed)
        path = directory / f"case{seed.suffix}"
        path.write_bytes(data)
        try:
            out = planner.run(path, seed.options, time_bound_s)
        except _Timeout:
            why = f"no answer within {time_bound_s:g} s"
        except Exception as exc:  # the contract is broken: keep the file to replay
            why = f"{type(exc).__name__}: {exc}"
        else:
            times.append(out.seconds)
            why = problem(out)
            if why is None:
                counts[out.rc] += 1
        if why is not None:
            keep = directory / f"failure_{k}_{seed.name}{seed.suffix}"
            keep.write_bytes(data)
            failures.append((k, seed.name, mutation, str(keep), why))
        if progress is not None:
            progress(k + 1, count)
    return failures, counts, times
