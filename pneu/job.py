"""The job format (`job.json`, docs/job-format.md): what the planner writes and the daemon prints.

    {"format": "pneu-job", "version": 1, "units": "mm", "name": "...",
     "grid": {"cell_mm": 5.0} | null,
     "layers": [{"z": -300.0,
                 "segments": [{"kind": "print" | "travel", "points": [[x, y, z], ...],
                               "feed_mm_s": 40.0 (optional)}, ...]}, ...],
     "stats": {...}}

Structural rules checked on every read (:func:`from_dict`): the envelope, finite coordinates, at least
one point per segment, segments chained (each starts where the previous one ended), layers bottom-up.
With a ``grid`` (planner jobs) print points also lie at their layer's z and step only between
4-adjacent cells; line trajectories (thesis 6.1.1-6.1.2) and slicer G-code have no grid. Semantic rules that need the rig (reachability, speeds, size) are in
:func:`check_against_rig`. Every error names the layer, segment and point (1-based, as a user counts).
"""

from __future__ import annotations

import json
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pneu.errors import JobError
from pneu.fsutil import atomic_write

FORMAT = "pneu-job"
VERSION = 1
KINDS = ("print", "travel")
CHAIN_TOL_MM = 1e-6


@dataclass
class Segment:
    kind: str
    points: np.ndarray  # (n, 3) mm
    feed_mm_s: float | None = None

    @property
    def length_mm(self) -> float:
        return float(np.linalg.norm(np.diff(self.points, axis=0), axis=1).sum())


@dataclass
class Layer:
    z: float
    segments: list[Segment] = field(default_factory=list)


@dataclass
class Job:
    name: str
    layers: list[Layer]
    cell_mm: float | None = None
    stats: dict[str, Any] = field(default_factory=dict)

    @property
    def point_count(self) -> int:
        return sum(len(s.points) for layer in self.layers for s in layer.segments)

    def all_points(self) -> np.ndarray:
        chunks = [s.points for layer in self.layers for s in layer.segments]
        return np.concatenate(chunks) if chunks else np.zeros((0, 3))

    def compute_stats(self) -> dict[str, Any]:
        """Per-layer and total print/travel lengths and move counts."""
        per_layer = []
        for layer in self.layers:
            lengths = _segment_lengths_mm(layer.segments)
            prints = [k for k, s in enumerate(layer.segments) if s.kind == "print"]
            travels = [k for k, s in enumerate(layer.segments) if s.kind == "travel"]
            per_layer.append({
                "z": layer.z,
                "print_segments": len(prints),
                "print_length_mm": round(sum(lengths[k] for k in prints), 6),
                "travel_moves": len(travels),
                "travel_length_mm": round(sum(lengths[k] for k in travels), 6),
            })
        return {
            "layers": len(self.layers),
            "print_segments": sum(x["print_segments"] for x in per_layer),
            "print_length_mm": round(sum(x["print_length_mm"] for x in per_layer), 6),
            "travel_moves": sum(x["travel_moves"] for x in per_layer),
            "travel_length_mm": round(sum(x["travel_length_mm"] for x in per_layer), 6),
            "per_layer": per_layer,
        }

    def to_dict(self) -> dict[str, Any]:
        stats = dict(self.stats)
        stats.update(self.compute_stats())
        return {"format": FORMAT, "version": VERSION, "units": "mm", "name": self.name,
                "grid": {"cell_mm": self.cell_mm} if self.cell_mm else None,
                "layers": [{"z": float(layer.z), "segments": [_segment_dict(s) for s in layer.segments]}
                           for layer in self.layers],
                "stats": stats}


def _segment_lengths_mm(segments: list[Segment]) -> list[float]:
    """Each segment's Segment.length_mm, from one pass over the layer's points: the step lengths of the
    whole chain, each segment's share summed the way length_mm sums it (numpy's pairwise sum of the
    same values), so the numbers are the same to the last bit."""
    if len(segments) < 2:
        return [s.length_mm for s in segments]
    pts = np.concatenate([s.points for s in segments])
    steps = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    out, a = [], 0
    for s in segments:
        b = a + len(s.points)
        out.append(float(steps[a:b - 1].sum()))  # steps a .. b-2 lie inside the segment; b-1 joins the next
        a = b
    return out


# ---------------------------------------------------------------------- writing
def _points_json(points: list[np.ndarray]) -> list[str] | None:
    """The JSON text of each (n, 3) array as json.dumps writes np.round(points, 9).tolist(), or None when
    that is not float64 or a value is not finite (json.dumps then writes NaN/Infinity: left to it). A
    layer has few distinct coordinates (grid lines, one z), so each is formatted once (float repr, as
    json does) with the punctuation around it, and each segment's text is one join of those pieces:
    ~10x faster than json.dumps of nested lists, and no Python list per point."""
    if any(np.asarray(p).dtype != np.float64 for p in points):  # ints and float32 print otherwise: left to json
        return None
    flat = np.round(np.concatenate(points), 9)
    if not np.isfinite(flat).all():
        return None
    bits = np.ascontiguousarray(flat).view(np.int64)  # bit patterns: -0.0 keeps its own text
    pieces = np.empty(bits.shape, dtype=object)
    for c, (before, after) in enumerate(((",[", ""), (",", ""), (",", "]"))):
        uniq, inv = _distinct(bits[:, c])
        text = np.array([before + float.__repr__(v) + after for v in uniq.view(np.float64).tolist()], dtype=object)
        pieces[:, c] = text[inv.reshape(-1)]
    flat_pieces = pieces.reshape(-1).tolist()
    out, a = [], 0
    for p in points:
        b = a + 3 * len(p)
        out.append("[" + "".join(flat_pieces[a:b])[1:] + "]")  # drop the first point's leading comma
        a = b
    return out


def _distinct(col: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """np.unique(col, return_inverse=True) for a column with few distinct values: the distinct values of a
    sample, completed by any value the sample missed, then one binary search per value (no sort of the
    whole column)."""
    uniq = np.unique(col[::max(1, len(col) // 256)])
    inv = np.searchsorted(uniq, col)
    missed = uniq[np.minimum(inv, len(uniq) - 1)] != col
    if missed.any():
        uniq = np.union1d(uniq, col[missed])
        inv = np.searchsorted(uniq, col)
    return uniq, inv


def _layer_json(layer: Layer) -> str:
    segs = layer.segments
    texts = _points_json([s.points for s in segs]) if segs else []
    if texts is None:
        return json.dumps({"z": float(layer.z), "segments": [_segment_dict(s) for s in segs]}, separators=(",", ":"))
    parts = []
    for s, pts in zip(segs, texts):
        feed = "" if s.feed_mm_s is None else ',"feed_mm_s":' + json.dumps(float(s.feed_mm_s))
        parts.append('{"kind":' + json.dumps(s.kind) + ',"points":' + pts + feed + "}")
    return '{"z":' + json.dumps(float(layer.z)) + ',"segments":[' + ",".join(parts) + "]}"


def _segment_dict(s: Segment) -> dict[str, Any]:
    d: dict[str, Any] = {"kind": s.kind, "points": np.round(s.points, 9).tolist()}
    if s.feed_mm_s is not None:
        d["feed_mm_s"] = float(s.feed_mm_s)
    return d


def iter_json(job: Job, stats: dict[str, Any] | None = None):
    """json.dumps(job.to_dict(), separators=(",", ":")) in pieces, one per layer, the same text to the byte
    (tests/test_job.py): a 2 M-point job is written without holding its nested lists or whole text.
    ``stats``: job.compute_stats() when the caller already has it."""
    full = dict(job.stats)
    full.update(job.compute_stats() if stats is None else stats)
    head = json.dumps({"format": FORMAT, "version": VERSION, "units": "mm", "name": job.name,
                       "grid": {"cell_mm": job.cell_mm} if job.cell_mm else None}, separators=(",", ":"))
    yield head[:-1] + ',"layers":['
    for k, layer in enumerate(job.layers):
        yield ("," if k else "") + _layer_json(layer)
    yield '],"stats":' + json.dumps(full, separators=(",", ":")) + "}"


def dumps(job: Job, stats: dict[str, Any] | None = None) -> str:
    """The job file's text (compact JSON), as :func:`save` writes it."""
    return "".join(iter_json(job, stats))


# ---------------------------------------------------------------------- reading and checking
def _where(li: int, si: int | None = None, pi: int | None = None) -> str:
    s = f"layer {li + 1}"
    if si is not None:
        s += f" segment {si + 1}"
    if pi is not None:
        s += f" point {pi + 1}"
    return s


def from_dict(doc: Any, source: str = "job", max_points: int | None = None, arrays=None) -> Job:
    """Parse and structurally validate a job document (``arrays``: the fast path's pre-parsed points)."""
    def fail(msg):
        raise JobError(f"{source}: {msg}")

    if not isinstance(doc, dict):
        fail("expected a JSON object at the top level")
    if doc.get("format") != FORMAT:
        fail(f"format: expected {FORMAT!r}, got {doc.get('format')!r}")
    if doc.get("version") != VERSION:
        fail(f"version: this pneu reads version {VERSION}, got {doc.get('version')!r}")
    if doc.get("units") != "mm":
        fail(f"units: expected 'mm', got {doc.get('units')!r}")
    unknown = set(doc) - {"format", "version", "units", "name", "grid", "layers", "stats"}
    if unknown:
        fail(f"unknown key {sorted(unknown)[0]!r}")
    name = doc.get("name", "job")
    if not isinstance(name, str):
        fail("name: expected a string")
    cell = None
    grid = doc.get("grid")
    if grid is not None:
        if not isinstance(grid, dict) or not isinstance(grid.get("cell_mm"), (int, float)) or isinstance(
                grid.get("cell_mm"), bool) or not (grid["cell_mm"] > 0 and math.isfinite(grid["cell_mm"])):
            fail("grid: expected {\"cell_mm\": a positive number} or null")
        cell = float(grid["cell_mm"])
    layers_doc = doc.get("layers")
    if not isinstance(layers_doc, list) or not layers_doc:
        fail("layers: expected a non-empty list")
    stats = doc.get("stats", {})
    if not isinstance(stats, dict):
        fail("stats: expected an object")

    total = 0
    layers: list[Layer] = []
    prev_z = -math.inf
    for li, ld in enumerate(layers_doc):
        if not isinstance(ld, dict):
            fail(f"{_where(li)}: expected an object")
        extra = set(ld) - {"z", "segments"}
        if extra:
            fail(f"{_where(li)}: unknown key {sorted(extra)[0]!r}")
        z = ld.get("z")
        if isinstance(z, bool) or not isinstance(z, (int, float)) or not math.isfinite(z):
            fail(f"{_where(li)}: z must be a finite number, got {z!r}")
        if z <= prev_z:
            fail(f"{_where(li)}: layers must go bottom-up (z {z:g} after {prev_z:g})")
        prev_z = float(z)
        segs_doc = ld.get("segments")
        if not isinstance(segs_doc, list) or not segs_doc:
            fail(f"{_where(li)}: segments: expected a non-empty list")
        segments = []
        for si, sd in enumerate(segs_doc):
            if not isinstance(sd, dict):
                fail(f"{_where(li, si)}: expected an object")
            extra = set(sd) - {"kind", "points", "feed_mm_s"}
            if extra:
                fail(f"{_where(li, si)}: unknown key {sorted(extra)[0]!r}")
            kind = sd.get("kind")
            if kind not in KINDS:
                fail(f"{_where(li, si)}: kind must be 'print' or 'travel', got {kind!r}")
            feed = sd.get("feed_mm_s")
            if feed is not None and (isinstance(feed, bool) or not isinstance(feed, (int, float))
                                     or not math.isfinite(feed) or feed <= 0):
                fail(f"{_where(li, si)}: feed_mm_s must be a positive number, got {feed!r}")
            pts_doc = sd.get("points")
            pts = arrays.take(pts_doc) if arrays is not None else None
            if pts is None:
                if not isinstance(pts_doc, list) or len(pts_doc) < 1:
                    fail(f"{_where(li, si)}: points: expected a list of [x, y, z]")
                if max_points is not None and total + len(pts_doc) > max_points:
                    fail(f"{_where(li, si)}: more than the configured maximum of {max_points} points")
                for pi, pt in enumerate(pts_doc):
                    if (not isinstance(pt, list) or len(pt) != 3
                            or any(isinstance(c, bool) or not isinstance(c, (int, float)) for c in pt)):
                        fail(f"{_where(li, si, pi)}: expected [x, y, z] numbers, got {pt!r}")
                pts = np.asarray(pts_doc, dtype=float)
            total += len(pts)
            if max_points is not None and total > max_points:
                fail(f"{_where(li, si)}: more than the configured maximum of {max_points} points")
            bad = ~np.isfinite(pts).all(axis=1)
            if bad.any():
                pi = int(np.argmax(bad))
                fail(f"{_where(li, si, pi)}: coordinates must be finite, got {pts_doc[pi]!r}")
            segments.append(Segment(kind, pts, None if feed is None else float(feed)))
        layer = Layer(float(z), segments)
        _check_layer(layer, li, cell, fail)
        layers.append(layer)
    return Job(name, layers, cell, dict(stats))


def _check_layer(layer: Layer, li: int, cell: float | None, fail) -> None:
    last = None
    for si, seg in enumerate(layer.segments):
        pts = seg.points
        if seg.kind == "print" and cell is not None:
            off = np.abs(pts[:, 2] - layer.z) > CHAIN_TOL_MM
            if off.any():
                pi = int(np.argmax(off))
                fail(f"{_where(li, si, pi)}: print point z {pts[pi, 2]:g} is not the layer's z {layer.z:g}")
        if last is not None and np.abs(pts[0] - last).max() > CHAIN_TOL_MM:
            fail(f"{_where(li, si, 0)}: segment does not start where the previous one ended "
                 f"({_fmt(pts[0])} vs {_fmt(last)})")
        if seg.kind == "print" and cell is not None and len(pts) > 1:
            step = np.abs(np.diff(pts[:, :2], axis=0))
            ok = ((np.abs(step[:, 0] - cell) < 1e-6 * max(cell, 1)) & (step[:, 1] < 1e-6 * max(cell, 1))) | (
                (np.abs(step[:, 1] - cell) < 1e-6 * max(cell, 1)) & (step[:, 0] < 1e-6 * max(cell, 1)))
            if not ok.all():
                pi = int(np.argmin(ok)) + 1
                fail(f"{_where(li, si, pi)}: print step is not between 4-adjacent cells of {cell:g} mm")
        last = pts[-1]


def _fmt(p) -> str:
    return "(" + ", ".join(f"{v:g}" for v in p) + ")"


def check_against_rig(job: Job, kin, limits=None) -> None:
    """Refuse, before any motion, a job the rig cannot follow: unreachable points, feeds over the limits."""
    segs = [(li, si, seg) for li, layer in enumerate(job.layers) for si, seg in enumerate(layer.segments)]
    for li, si, seg in segs:
        if limits is not None and seg.feed_mm_s is not None and seg.feed_mm_s > limits.max_speed_mm_s + 1e-9:
            raise JobError(f"{_where(li, si)}: feed {seg.feed_mm_s:g} mm/s exceeds limits.max_speed_mm_s "
                           f"{limits.max_speed_mm_s:g}")
    # Vectorized reach tests over batches of segments (bounded temporaries whatever the job's size); only
    # a failure walks back to its layer/segment/point.
    batch, count = [], 0
    for k, item in enumerate(segs):
        batch.append(item)
        count += len(item[2].points)
        if count >= _REACH_BATCH or k == len(segs) - 1:
            _check_reach(batch, kin)
            batch, count = [], 0


_REACH_BATCH = 1 << 16  # points per vectorized reach test


def _check_reach(segs, kin) -> None:
    ok = kin.reachable(np.concatenate([seg.points for _, _, seg in segs]))
    if ok.all():
        return
    first = int(np.argmin(ok))
    for li, si, seg in segs:
        if first < len(seg.points):
            try:
                kin.check_reachable(seg.points[first])
                reason = "unreachable"
            except ValueError as exc:
                reason = str(exc).split(": ", 2)[-1]
            raise JobError(f"{_where(li, si, first)}: {_fmt(seg.points[first])} mm is out of reach: {reason}")
        first -= len(seg.points)


def loads(text: str | bytes, source: str = "job", max_points: int | None = None) -> Job:
    """Parse and validate a job document. Big documents take the fast path (:func:`_split_points`); a
    document it does not take whole, and every refusal, goes through the full JSON parse, so the messages
    are the same either way."""
    data = text.encode("utf-8", "surrogatepass") if isinstance(text, str) else text
    fast = _split_points(data)
    if fast is not None:
        skeleton, arrays = fast
        try:
            feed = _ArrayFeed(arrays)
            job = from_dict(json.loads(skeleton), source, max_points, feed)
            if feed.used == len(arrays):
                return job
        except (ValueError, RecursionError, JobError):  # JSONDecodeError and UnicodeDecodeError included
            pass
    if isinstance(text, bytes):
        try:
            text = text.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise JobError(f"{source}: cannot read: {exc}") from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise JobError(f"{source}: not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}") from None
    except RecursionError:
        raise JobError(f"{source}: JSON nested too deeply") from None
    return from_dict(doc, source, max_points)


# The fast path: each segment's "points": [[x, y, z], ...] is read from the bytes by a compiled parser
# (pneu.jobparse: the JSON grammar of a triple array, exact float conversion) and replaced by a
# placeholder; the rest of the document, small, goes through json.loads. 2 M points: ~0.5 s instead of ~14 s
# through Python lists and per-point checks (bench/bench_stream.py).
_POINTS_KEY = re.compile(rb'"points"[ \t\r\n]*+:[ \t\r\n]*+\[')
_PLACEHOLDER = "\u0000points"  # stands in for a points array; a document with a NUL escape anywhere
_PLACEHOLDER_JSON = json.dumps(_PLACEHOLDER).encode()  # takes the plain path, so no job can contain it
FAST_MIN_BYTES = 1 << 16  # below this the plain parse is as fast (and needs no compiled code)


def _split_points(data: bytes):
    """(skeleton, [points arrays]) or ``None`` when the document is small or not of the expected shape."""
    if len(data) < FAST_MIN_BYTES or b"\\u0000" in data:
        return None
    from pneu.jobparse import parse_points

    buf = np.frombuffer(data, dtype=np.uint8)
    keys = list(_POINTS_KEY.finditer(data))
    if not keys:
        return None
    parts, arrays, pos = [], [], 0
    slow = np.empty((1 << 16, 3), dtype=np.int64)
    for i, key in enumerate(keys):
        open_at = key.end() - 1
        if open_at < pos:
            return None
        upto = keys[i + 1].start() if i + 1 < len(keys) else len(data)
        out = np.empty((data.count(b"[", open_at, upto), 3))  # at least one row per point
        n, end, n_slow = parse_points(buf, open_at, out, slow)
        if n < 0:
            return None
        if n_slow:  # numbers outside the exact fast path: Python's float(), as json.loads would
            flat = out.reshape(-1)
            for j, t0, t1 in slow[:n_slow]:
                flat[j] = float(data[t0:t1])
        parts.append(data[pos:open_at])
        parts.append(_PLACEHOLDER_JSON)
        arrays.append(out[:n])
        pos = end
    parts.append(data[pos:])
    return b"".join(parts), arrays


def warm_fast_path() -> None:
    """Load (or compile) the fast path's kernel by reading a small document through it."""
    row = "[1.25, -2.5, -300.0]"
    layer = '{"z": Z, "segments": [{"kind": "travel", "points": [' + ", ".join([row] * 64) + "]}]}"
    layers = ", ".join(layer.replace("Z", f"{-300.0 + k:.1f}") for k in range(FAST_MIN_BYTES // len(layer) + 1))
    doc = ('{"format": "pneu-job", "version": 1, "units": "mm", "layers": [' + layers + "]}").encode()
    assert _split_points(doc) is not None
    loads(doc)


class _ArrayFeed:
    """Hands the fast path's arrays to :func:`from_dict` in document order."""

    def __init__(self, arrays):
        self.arrays = arrays
        self.used = 0

    def take(self, value):
        if value != _PLACEHOLDER or self.used >= len(self.arrays):
            return None
        self.used += 1
        return self.arrays[self.used - 1]


def load(path: str | os.PathLike, max_points: int | None = None) -> Job:
    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise JobError(f"{p}: no such file") from None
    except OSError as exc:
        raise JobError(f"{p}: cannot read: {exc}") from None
    return loads(data, str(p), max_points)


def save(job: Job, path: str | os.PathLike, stats: dict[str, Any] | None = None) -> None:
    """Write atomically (a crash never leaves a half-written job file), one layer's text at a time.
    ``stats``: job.compute_stats() when the caller already has it."""
    atomic_write(path, iter_json(job, stats))
