"""Read G-code from real slicers (PrusaSlicer, Slic3r, Cura) or from pneu's own exporter into a job.

Contract (docs/gcode.md):

- ``read(path, cfg) -> pneu.job.Job`` and ``parse_text(text, cfg, source) -> Job``. Every problem is a
  :class:`pneu.errors.InputError` whose one-line message starts ``<source>:<line>:`` (1-based file line).
- Supported: G0/G1 (X Y Z E F), G2/G3 arcs in XY with I/J or R (linearized within
  ``arc_tolerance_mm``), G90/G91, M82/M83 (Marlin semantics: M82/M83 override G90/G91 for E), G92
  (any of X Y Z E; a bare G92 differs between firmwares and is refused), G21, N line numbers and ``*`` checksums, ``;`` and ``( )`` comments,
  PrusaSlicer/Slic3r/Cura layer and type comments. The harmless commands in :data:`IGNORED` are
  skipped and counted; anything else (G20 inches, unknown G/M codes, malformed numbers) is refused.
- G28 (home) does not move and does not change the tracked position: the rig homes itself before a
  job, and the slicer's home is meaningless in the rig frame. It is counted in ``stats["gcode"]``.
- A move whose XYZ displacement is non-zero and which advances E (absolute or relative E) is a print
  move; every other move is travel; moves with no displacement (retract/prime, E only) add no point.
- Slicer files: moves count from the first point where X, Y and Z are all known (the start G-code
  before it homes and lifts an unknown position); travel after the last print move (parking, end
  G-code) is dropped. Layers are formed by the Z of horizontal print moves, bottom-up (a print that
  climbs, as in vase mode or a helical arc, stays in its layer); travel before a layer's first print
  belongs to that layer (it approaches it). Consecutive moves of the same kind and feed form one
  segment. Placement: the XY bounding-box centre of the print moves goes to ``cfg.bed.centre_x_mm``/
  ``centre_y_mm``; slicer Z = 0 (the bed; the first layer is printed one layer height above it) goes
  to ``cfg.bed.z_mm``.
- pneu files (``;pneu-frame: rig`` before the first move, written by :mod:`pneu.gcode.writer`): the
  coordinates are the rig frame already and are kept; ``;pneu-layer:`` and ``;pneu-segment:`` comments
  give the layers and segments exactly, so a job exported and read back is the same job.
- Feeds: F (mm/min) / 60, capped at ``cfg.limits.max_speed_mm_s``. Then the job is checked against the
  rig (reach, limits) and a point out of reach is refused naming the G-code line that produced it.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections import Counter
from array import array
from pathlib import Path

import numpy as np

from pneu.errors import InputError, JobError
from pneu.gcode import arcs
from pneu.job import Job, Layer, Segment, check_against_rig, from_dict

ARC_TOLERANCE_MM = 0.01  # chord-to-arc deviation of linearized G2/G3
SAME_Z_MM = 1e-6  # print moves within this of a layer's Z are on that layer
ZERO_MOVE_MM = 1e-9

# Commands that do not move the tool and have no meaning on this rig (temperatures, fans, progress,
# firmware settings). Skipped, counted in stats["gcode"]["ignored"]. Anything not here is refused.
IGNORED = {
    "G4": "dwell",
    "G21": "millimetre units (the only units read)",
    "G29": "bed levelling probe (the rig has none)",
    "G80": "cancel canned cycle / mesh levelling (Prusa)",
    "M17": "enable steppers", "M18": "disable steppers", "M84": "disable steppers",
    "M73": "progress display",
    "M104": "hotend temperature", "M109": "hotend temperature, wait",
    "M105": "report temperatures",
    "M106": "fan on", "M107": "fan off",
    "M108": "break wait",
    "M115": "firmware info",
    "M117": "display message", "M118": "serial message",
    "M140": "bed temperature", "M190": "bed temperature, wait",
    "M141": "chamber temperature", "M191": "chamber temperature, wait",
    "M201": "firmware acceleration limits", "M203": "firmware feed limits",
    "M204": "firmware acceleration", "M205": "firmware jerk",
    "M220": "feed-rate override", "M221": "flow override",
    "M300": "beep",
    "M400": "wait for moves to finish",
    "M486": "object labels",
    "M862.1": "nozzle diameter check (Prusa)", "M862.3": "printer model check (Prusa)",
    "M900": "linear advance factor",
    "M907": "stepper current",
}

# No exponent notation: "X10E5" is X10 then E5 in G-code.
_WORD = re.compile(r"\s*([A-Za-z])\s*([-+]?(?:\d+\.?\d*|\.\d+))?")
_PAIR = re.compile(r"([A-Za-z])\s*([-+]?(?:\d+\.?\d*|\.\d+))?")
_LINE = re.compile(r"\s*(?:[A-Za-z]\s*(?:[-+]?(?:\d+\.?\d*|\.\d+))?\s*)*")
# The command word (after an optional N line number): G1, M104, G38.2, M862.3, T0.
_HEAD = re.compile(r"\s*(?:[Nn]\s*\d+\s*)?([GMTgmt])\s*(\d+)(?:\.(\d+))?")
_LINE_NUMBER_ONLY = re.compile(r"\s*[Nn]\s*\d+\s*")
_FREE_TEXT = {"M117", "M118", "M862.1", "M862.3"}  # parameters are text or quoted strings
_SECOND_COMMAND = re.compile(r"[GgMm]\s*\d")
_MODAL_ONLY = {"G17", "G90", "G91", "M82", "M83"}
# Commands dispatch() interprets (T codes are checked there too).
_HANDLED = {"G0", "G1", "G2", "G3", "G17", "G18", "G19", "G20", "G28", "G90", "G91", "G92", "M82", "M83"}
_MARKER = re.compile(r";\s*pneu-([a-z]+)\s*:\s*(.*)$")


class _Moves:
    """The moves of a file, flat and compact (8 bytes a number): end point, kind, feed (NaN = none),
    source line; markers by move index."""

    def __init__(self, max_moves: int, source: str):
        self.x, self.y, self.z = array("d"), array("d"), array("d")
        self.kind = array("b")  # 0 travel, 1 print, 2 anchor (first known position)
        self.feed = array("d")  # mm/s, NaN before any F
        self.line = array("q")
        self.markers: list = []  # (move index, name, value, line)
        self.max_moves = max_moves
        self.source = source

    def add(self, p, kind, feed, line):
        self.x.append(p[0])
        self.y.append(p[1])
        self.z.append(p[2])
        self.kind.append(kind)
        self.feed.append(math.nan if feed is None else feed)
        self.line.append(line)
        if len(self.kind) > self.max_moves:
            raise InputError(f"{self.source}:{line}: more moves than limits.max_job_points ({self.max_moves})")

    def feed_at(self, i: int):
        f = self.feed[i]
        return None if f != f else f


class _Parser:
    """Modal G-code state and the per-line interpreter."""

    def __init__(self, source: str, max_speed_mm_s: float, arc_tolerance_mm: float, max_moves: int):
        self.source = source
        self.max_speed_mm_s = max_speed_mm_s
        self.arc_tolerance_mm = arc_tolerance_mm
        self.pos = [None, None, None]  # machine position, None = not yet set by the file
        self.shift = [0.0, 0.0, 0.0]  # G92: logical = machine + shift
        self.e = 0.0
        self.relative_xyz = False
        self.e_mode = None  # None: follow G90/G91; "abs" (M82) / "rel" (M83)
        self.feed_mm_s = None
        self.anchored = False
        self.moves = _Moves(max_moves, source)
        self.pneu_frame = False
        self.ignored = Counter()
        self.homes = 0
        self.moves_unplaced = 0  # moves while X, Y or Z was still unknown (start G-code): no points
        self.layer_marks = 0
        self.layer_z_marks: list[float] = []
        self.type_now = None
        self.print_by_type: Counter = Counter()
        self.slicer = None

    def fail(self, line_no: int, msg: str):
        raise InputError(f"{self.source}:{line_no}: {msg}")

    # ------------------------------------------------------------------ lines
    def feed_line(self, raw: str, line_no: int) -> None:
        text = raw.strip()
        if not text:
            return
        if text.startswith(";"):
            self.comment(text, line_no)
            return
        code = text.split(";", 1)[0].strip()
        if "*" in code:
            code = self._checksum(code, line_no)  # over the line as sent, comments in ( ) included
        if "(" in code or ")" in code:
            code = self._strip_parens(code, line_no).strip()
        if not code or code == "%":
            return
        head = _HEAD.match(code)
        if not head:
            if _LINE_NUMBER_ONLY.fullmatch(code):
                return
            self.fail(line_no, f"expected a G, M or T command, got {code!r}")
        letter, major, minor = head.group(1).upper(), int(head.group(2)), head.group(3)
        cmd = f"{letter}{major}" + (f".{minor}" if minor is not None else "")
        if cmd in IGNORED:
            if cmd not in _FREE_TEXT and _SECOND_COMMAND.search(code, head.end()):
                self.fail(line_no, f"one command per line, got {code!r}")
            self.ignored[cmd] += 1  # its parameters (free text, quoted strings) are not read
            return
        if cmd not in _HANDLED and letter != "T":
            self.fail(line_no, f"unsupported command {cmd} in {code!r}")
        self.dispatch(cmd, self._words(code[head.end():], line_no), line_no, code)

    def _strip_parens(self, code: str, line_no: int) -> str:
        out, depth = [], 0
        for ch in code:
            if ch == "(":
                if depth:
                    self.fail(line_no, "nested '(' in a comment")
                depth = 1
            elif ch == ")":
                if not depth:
                    self.fail(line_no, "')' without '('")
                depth = 0
            elif not depth:
                out.append(ch)
        if depth:
            self.fail(line_no, "comment '(' is not closed on this line")
        return "".join(out)

    def _checksum(self, code: str, line_no: int) -> str:
        body, _, given = code.partition("*")
        given = given.strip()
        if not given.isdigit():
            self.fail(line_no, f"malformed checksum '*{given}'")
        want = 0
        for ch in body:
            want ^= ord(ch)
        if int(given) != want:
            self.fail(line_no, f"checksum mismatch: line says *{given}, content gives *{want}")
        return body

    def _words(self, code: str, line_no: int):
        if _LINE.fullmatch(code):  # fast path: the whole line is letter[number] words
            return [(letter.upper(), val or None) for letter, val in _PAIR.findall(code)]
        return self._words_checked(code, line_no)

    def _words_checked(self, code: str, line_no: int):
        """Word by word, to name what is malformed."""
        words, i, n = [], 0, len(code)
        while i < n:
            m = _WORD.match(code, i)
            if not m or m.end() == i:
                rest = code[i:].strip()
                if not rest:
                    break
                self.fail(line_no, f"malformed G-code near {rest[:20]!r}")
            letter = m.group(1).upper()
            val = m.group(2)
            words.append((letter, val))
            i = m.end()
        return words

    def comment(self, text: str, line_no: int) -> None:
        m = _MARKER.match(text)
        if m:
            self.marker(m.group(1), m.group(2).strip(), line_no)
            return
        body = text[1:].strip()
        if body == "LAYER_CHANGE" or body.startswith("LAYER:"):
            self.layer_marks += 1
        elif body.startswith("Z:"):
            try:
                self.layer_z_marks.append(float(body[2:]))
            except ValueError:
                pass  # a comment, not a command: a malformed one is not an error
        elif body.startswith("TYPE:"):
            self.type_now = body[5:].strip()
        elif body.startswith("generated by") or body.startswith("Generated with"):
            if self.slicer is None:
                self.slicer = body.split(" on ")[0].replace("generated by ", "").replace("Generated with ", "")

    def marker(self, name: str, value: str, line_no: int) -> None:
        if name == "frame":
            if value != "rig":
                self.fail(line_no, f"unknown frame {value!r}: pneu writes ';pneu-frame: rig'")
            if self.moves.kind:
                self.fail(line_no, "';pneu-frame: rig' must come before the first move")
            self.pneu_frame = True
            return
        if not self.pneu_frame:
            self.fail(line_no, f"';pneu-{name}:' without ';pneu-frame: rig' in the header")
        if name == "name":
            try:
                val = json.loads(value)
            except json.JSONDecodeError:
                val = None
            if not isinstance(val, str):
                self.fail(line_no, "';pneu-name:' expects a JSON string")
            self.moves.markers.append((len(self.moves.kind), "name", val, line_no))
        elif name == "grid":
            kv = self._kv(value, line_no, {"cell_mm"})
            cell = None if kv["cell_mm"] == "none" else self._num(kv["cell_mm"], "cell_mm", line_no)
            if cell is not None and cell <= 0:
                self.fail(line_no, f"cell_mm must be positive, got {cell:g}")
            self.moves.markers.append((len(self.moves.kind), "grid", cell, line_no))
        elif name == "layer":
            kv = self._kv(value, line_no, {"z"})
            self.moves.markers.append((len(self.moves.kind), "layer", self._num(kv["z"], "z", line_no), line_no))
        elif name == "segment":
            kv = self._kv(value, line_no, {"kind", "feed_mm_s"})
            if kv["kind"] not in ("print", "travel"):
                self.fail(line_no, f"segment kind must be print or travel, got {kv['kind']!r}")
            feed = None if kv["feed_mm_s"] == "none" else self._num(kv["feed_mm_s"], "feed_mm_s", line_no)
            if feed is not None and feed <= 0:
                self.fail(line_no, f"feed_mm_s must be positive, got {feed:g}")
            if feed is not None:
                feed = min(feed, self.max_speed_mm_s)
            self.moves.markers.append((len(self.moves.kind), "segment", (kv["kind"], feed), line_no))
        else:
            self.fail(line_no, f"unknown marker ';pneu-{name}:'")

    def _kv(self, value: str, line_no: int, keys: set) -> dict:
        out = {}
        for part in value.split():
            k, sep, v = part.partition("=")
            if not sep or k not in keys:
                self.fail(line_no, f"expected {' '.join(sorted(k + '=...' for k in keys))}, got {value!r}")
            out[k] = v
        missing = keys - set(out)
        if missing:
            self.fail(line_no, f"missing {sorted(missing)[0]}=")
        return out

    def _num(self, text: str, what: str, line_no: int) -> float:
        try:
            v = float(text)
        except ValueError:
            v = math.nan
        if not math.isfinite(v):
            self.fail(line_no, f"{what}: expected a finite number, got {text!r}")
        return v

    # ------------------------------------------------------------------ commands
    def dispatch(self, cmd: str, words, line_no: int, code: str) -> None:
        if cmd in _MODAL_ONLY and words:
            letter, val = words[0]
            self.fail(line_no, f"{cmd} takes no parameters, got {letter}{val or ''} (one command per line)")
        if cmd == "G28":
            for letter, val in words:
                if letter not in "XYZW":
                    self.fail(line_no, f"G28: unsupported word {letter}{val or ''}")
        if cmd in ("G0", "G1"):
            self.linear(words, line_no)
        elif cmd in ("G2", "G3"):
            self.arc(words, line_no, ccw=cmd == "G3")
        elif cmd == "G90":
            self.relative_xyz = False
        elif cmd == "G91":
            self.relative_xyz = True
        elif cmd == "M82":
            self.e_mode = "abs"
        elif cmd == "M83":
            self.e_mode = "rel"
        elif cmd == "G92":
            self.set_position(words, line_no)
        elif cmd == "G28":
            self.homes += 1
        elif cmd == "G20":
            self.fail(line_no, "G20 (inch units) is not supported: slice in millimetres")
        elif cmd == "G17":
            pass  # XY arc plane, the only one read
        elif cmd in ("G18", "G19"):
            self.fail(line_no, f"{cmd}: arcs outside the XY plane are not supported")
        elif cmd == "T0":
            pass  # the single extruder
        elif cmd.startswith("T"):
            self.fail(line_no, f"{cmd}: tool change; the rig has one extruder (T0)")
        else:
            self.fail(line_no, f"unsupported command {cmd} in {code.strip()!r}")

    def _values(self, words, allowed: str, line_no: int, cmd: str) -> dict:
        vals = {}
        for letter, val in words:
            if letter in "GMTN":
                self.fail(line_no, f"one command per line: {cmd} followed by {letter}{val or ''}")
            if letter not in allowed:
                self.fail(line_no, f"{cmd}: unsupported word {letter}{val or ''}")
            if val is None:
                self.fail(line_no, f"{cmd}: {letter} without a number")
            if letter in vals:
                self.fail(line_no, f"{cmd}: {letter} given twice")
            v = float(val)
            if not math.isfinite(v):
                self.fail(line_no, f"{cmd}: {letter}{val} is not finite")
            vals[letter] = v
        return vals

    def set_position(self, words, line_no: int) -> None:
        """G92: redefine the logical position (usually ``G92 E0``); the machine does not move."""
        vals = self._values(words, "XYZE", line_no, "G92")
        if not vals:
            self.fail(line_no, "G92 without axes means different things to different firmwares: name them")
        for i, a in enumerate("XYZ"):
            if a in vals:
                if self.pos[i] is None:
                    self.pos[i] = vals[a]  # declares where the tool is: machine = logical here
                    self.shift[i] = 0.0
                else:
                    self.shift[i] = vals[a] - self.pos[i]
        if "E" in vals:
            self.e = vals["E"]
        if not self.anchored and None not in self.pos:
            self.moves.add(list(self.pos), 2, self.feed_mm_s, line_no)
            self.anchored = True

    def _e_relative(self) -> bool:
        return self.e_mode == "rel" if self.e_mode else self.relative_xyz

    def _target(self, vals):
        """Machine target of a move (None for an axis still unknown) and the E advance."""
        tgt = list(self.pos)
        for i, a in enumerate("XYZ"):
            if a in vals:
                if self.relative_xyz:
                    tgt[i] = None if self.pos[i] is None else self.pos[i] + vals[a]
                else:
                    tgt[i] = vals[a] - self.shift[i]
        adv = 0.0
        if "E" in vals:
            if self._e_relative():
                adv = vals["E"]
                self.e += adv
            else:
                adv = vals["E"] - self.e
                self.e = vals["E"]
        return tgt, adv

    def _set_feed(self, vals, line_no):
        if "F" in vals:
            if vals["F"] <= 0:
                self.fail(line_no, f"feed F{vals['F']:g} must be positive")
            self.feed_mm_s = min(vals["F"] / 60.0, self.max_speed_mm_s)

    def linear(self, words, line_no: int) -> None:
        vals = self._values(words, "XYZEF", line_no, "G1")
        self._set_feed(vals, line_no)
        tgt, adv = self._target(vals)
        has_axis = any(a in vals for a in "XYZ")
        self._emit(tgt, adv, line_no, has_axis)

    def _emit(self, tgt, adv, line_no, has_axis) -> None:
        start = self.pos
        self.pos = tgt
        if not has_axis:
            return  # E only (retract / prime) or F only: no motion
        known = None not in tgt
        if None in start:
            if adv > 0 and any(a is not None for a in tgt):
                self.fail(line_no, "extruding move from a position the file never set (no X, Y and Z yet)")
            if known:  # the first fully known position: where the job starts
                self.moves.add(tgt, 2, self.feed_mm_s, line_no)
                self.anchored = True
            else:
                self.moves_unplaced += 1
            return
        disp = math.dist(start, tgt)
        kind = 1 if (adv > 0 and disp > ZERO_MOVE_MM) else 0
        if kind == 1 and self.type_now:
            self.print_by_type[self.type_now] += disp
        self.moves.add(tgt, kind, self.feed_mm_s, line_no)

    def _check_arc_size(self, start, centre, line_no: int, cmd: str) -> None:
        """Refuse before linearizing an arc whose full circle alone would need more points than the job may
        have left (arcs.linearize keeps each chord within the tolerance: 2 acos(1 - tol / r) per chord); a
        corrupt radius (I/J/R of thousands of km) would otherwise allocate the points first."""
        r_mm = math.hypot(start[0] - centre[0], start[1] - centre[1])
        if not math.isfinite(r_mm):
            self.fail(line_no, f"{cmd}: the arc's radius is not finite")
        left = self.moves.max_moves - len(self.moves.kind)
        if r_mm > self.arc_tolerance_mm:
            step = 2.0 * math.acos(1.0 - self.arc_tolerance_mm / r_mm)
            if step <= 0.0 or 2.0 * math.pi / step > left:
                self.fail(line_no, f"{cmd}: an arc of radius {r_mm:.6g} mm: at {self.arc_tolerance_mm:g} mm chord "
                                   f"tolerance its circle needs more points than limits.max_job_points "
                                   f"leaves ({left})")

    def arc(self, words, line_no: int, ccw: bool) -> None:
        cmd = "G3" if ccw else "G2"
        vals = self._values(words, "XYZEFIJR", line_no, cmd)
        if "R" in vals and ("I" in vals or "J" in vals):
            self.fail(line_no, f"{cmd}: give either I/J or R, not both")
        if "R" not in vals and "I" not in vals and "J" not in vals:
            self.fail(line_no, f"{cmd}: needs I/J (centre offset) or R (radius)")
        if None in self.pos:
            self.fail(line_no, f"{cmd}: arc from a position the file never set (no X, Y and Z yet)")
        self._set_feed(vals, line_no)
        start = list(self.pos)
        tgt, adv = self._target(vals)
        try:
            if "R" in vals:
                centre = arcs.centre_from_radius(start[:2], tgt[:2], vals["R"], ccw)
            else:
                centre = (start[0] + vals.get("I", 0.0), start[1] + vals.get("J", 0.0))
            self._check_arc_size(start, centre, line_no, cmd)
            pts = arcs.linearize(start, tgt, centre, ccw, self.arc_tolerance_mm)
        except arcs.ArcError as exc:
            self.fail(line_no, f"{cmd}: {exc}")
        n = len(pts)
        for k, p in enumerate(pts):
            self._emit(list(p), adv / n, line_no, True)


# ---------------------------------------------------------------------- building the job
class _Builder:
    """Moves -> layers of chained segments, with the G-code line of every point."""

    def __init__(self):
        self.layers: list[Layer] = []
        self.lines: list[list[list[int]]] = []  # per layer, per segment, per point
        self.cursor = None  # (point, line) where the next segment starts
        self.dropped_trailing = 0  # travel moves after the last print (parking, end G-code)

    def new_layer(self, z: float) -> None:
        self.layers.append(Layer(z, []))
        self.lines.append([])

    def new_segment(self, kind: str, feed) -> None:
        p, ln = self.cursor
        self.layers[-1].segments.append(Segment(kind, [p], feed))
        self.lines[-1].append([ln])

    def add_point(self, p, line: int) -> None:
        self.layers[-1].segments[-1].points.append(p)
        self.lines[-1][-1].append(line)
        self.cursor = (p, line)

    def add_move(self, kind: str, feed, p, line: int) -> None:
        segs = self.layers[-1].segments
        if not segs or segs[-1].kind != kind or segs[-1].feed_mm_s != feed:
            self.new_segment(kind, feed)
        self.add_point(p, line)

    def finish(self) -> None:
        for layer in self.layers:
            for s in layer.segments:
                s.points = np.asarray(s.points, dtype=float).reshape(-1, 3)


def _build_slicer(mv: _Moves, parser: _Parser) -> _Builder:
    kinds = mv.kind
    if 1 not in kinds:
        raise InputError(f"{parser.source}: no print moves (no move advances E): nothing to print")
    last = len(kinds) - 1 - kinds[::-1].index(1)
    start = kinds.index(2)  # a print needs a known start, so an anchor precedes it
    b = _Builder()
    b.cursor = ((mv.x[start], mv.y[start], mv.z[start]), mv.line[start])
    pending = []
    layer_z = None
    prev = b.cursor[0]
    for i in range(start + 1, last + 1):
        p = (mv.x[i], mv.y[i], mv.z[i])
        if math.dist(p, prev) <= ZERO_MOVE_MM:
            continue  # no motion: adds no point
        z_start, prev = prev[2], p
        if kinds[i] == 0:
            pending.append((mv.feed_at(i), p, mv.line[i]))
            continue
        z = p[2]
        # A horizontal print at a new Z starts a layer; a climbing print (vase spiral, helical arc)
        # continues the current one, so a spiral stays one layer instead of one layer per chord.
        horizontal = abs(z - z_start) <= SAME_Z_MM
        if layer_z is None and not horizontal:
            z = z_start
        if layer_z is None or (horizontal and abs(z - layer_z) > SAME_Z_MM):
            if layer_z is not None and z < layer_z:
                raise InputError(f"{parser.source}:{mv.line[i]}: print move at Z{z:g} below the layer at "
                                 f"Z{layer_z:g}: object-by-object (sequential) printing is not supported")
            layer_z = z
            b.new_layer(z)
        for feed, q, ln in pending:
            b.add_move("travel", feed, q, ln)
        pending = []
        b.add_move("print", mv.feed_at(i), p, mv.line[i])
    b.finish()
    b.dropped_trailing = len(kinds) - 1 - last
    return b


def _build_pneu(mv: _Moves, parser: _Parser) -> tuple[_Builder, str | None, float | None]:
    src = parser.source
    b = _Builder()
    name = cell = None
    marks = {}
    for idx, mname, val, ln in mv.markers:
        marks.setdefault(idx, []).append((mname, val, ln))
    pos = None  # (point, line) of the current position
    in_segment = False
    n = len(mv.kind)
    for i in range(n + 1):
        for mname, val, ln in marks.get(i, ()):
            if mname == "name":
                name = val
            elif mname == "grid":
                cell = val
            elif mname == "layer":
                if b.layers and val <= b.layers[-1].z:
                    raise InputError(f"{src}:{ln}: layers must go bottom-up (z {val:g} after {b.layers[-1].z:g})")
                b.new_layer(val)
                in_segment = False
            else:
                if not b.layers:
                    raise InputError(f"{src}:{ln}: ';pneu-segment:' before the first ';pneu-layer:'")
                if pos is None:
                    raise InputError(f"{src}:{ln}: segment starts before any position was set")
                b.cursor = pos
                b.new_segment(*val)
                in_segment = True
        if i == n:
            break
        p = (mv.x[i], mv.y[i], mv.z[i])
        if in_segment:
            seg = b.layers[-1].segments[-1]
            if seg.kind == "travel" and mv.kind[i] == 1:
                raise InputError(f"{src}:{mv.line[i]}: extruding move inside a travel segment")
            b.add_point(p, mv.line[i])
        elif b.layers:
            raise InputError(f"{src}:{mv.line[i]}: move outside a ';pneu-segment:'")
        elif mv.kind[i] == 1:
            raise InputError(f"{src}:{mv.line[i]}: extruding move before the first ';pneu-segment:'")
        pos = (p, mv.line[i])
    if not b.layers or not any(layer.segments for layer in b.layers):
        raise InputError(f"{src}: pneu G-code without layers or segments")
    for layer in b.layers:
        if not layer.segments:
            raise InputError(f"{src}: layer at z {layer.z:g} has no segments")
    b.finish()
    return b, name, cell


def _place(b: _Builder, cfg) -> np.ndarray:
    """Offset that puts the print moves' XY bounding-box centre on the bed centre and slicer Z 0 on the bed."""
    pts = np.concatenate([s.points for layer in b.layers for s in layer.segments if s.kind == "print"])
    lo, hi = pts[:, :2].min(axis=0), pts[:, :2].max(axis=0)
    centre = (lo + hi) / 2.0
    offset = np.array([cfg.bed.centre_x_mm - centre[0], cfg.bed.centre_y_mm - centre[1], cfg.bed.z_mm])
    for layer in b.layers:
        layer.z = float(layer.z + offset[2])
        for s in layer.segments:
            s.points = s.points + offset
    return offset


def _mm(v: float) -> str:
    """A coordinate for a message: 3 decimals, or 6 significant digits when it is absurdly large."""
    return f"{v:.3f}" if abs(v) < 1e9 else f"{v:.6g}"


def _check_rig(job: Job, b: _Builder, cfg, source: str, offset: np.ndarray, kin=None) -> None:
    from pneu.kinematics import DeltaKinematics
    kin = kin or DeltaKinematics.from_config(cfg)
    segs = [(li, si, seg) for li, layer in enumerate(job.layers) for si, seg in enumerate(layer.segments)]
    pts = np.concatenate([seg.points for _, _, seg in segs])
    with np.errstate(over="ignore", invalid="ignore"):  # X of 200 digits overflows Eq. 4.5: simply unreachable
        ok = kin.reachable(pts)  # one vectorized call; the per-segment check below then only confirms
    if not ok.all():
        bad = int(np.argmin(ok))
        ends = np.cumsum([len(seg.points) for _, _, seg in segs])
        n = int(np.searchsorted(ends, bad, side="right"))
        li, si, seg = segs[n]
        k = bad - (int(ends[n - 1]) if n else 0)
        p = seg.points[k]
        reason = "out of reach"
        try:
            with np.errstate(over="ignore", invalid="ignore"):
                kin.check_reachable(p)
        except ValueError as exc:
            reason = str(exc).split(": ", 1)[-1]
        g = p - offset
        raise InputError(f"{source}:{b.lines[li][si][k]}: the move to X{_mm(g[0])} Y{_mm(g[1])} Z{_mm(g[2])} "
                         f"(rig ({_mm(p[0])}, {_mm(p[1])}, {_mm(p[2])}) mm) is out of the rig's reach: {reason}")
    try:
        check_against_rig(job, kin, cfg.limits)
    except JobError as exc:
        raise InputError(f"{source}: {exc}") from None


def parse_text(text: str, cfg, source: str = "gcode", arc_tolerance_mm: float = ARC_TOLERANCE_MM,
               kin=None) -> Job:
    """Parse G-code text into a job placed in the rig frame and checked against the rig."""
    parser = _Parser(source, cfg.limits.max_speed_mm_s, arc_tolerance_mm, cfg.limits.max_job_points)
    if text.startswith("\ufeff"):
        text = text[1:]
    for line_no, raw in enumerate(text.splitlines(), start=1):
        parser.feed_line(raw, line_no)
    mv = parser.moves
    if parser.pneu_frame:
        b, name, cell = _build_pneu(mv, parser)
        offset = np.zeros(3)
    else:
        b = _build_slicer(mv, parser)
        name = cell = None
        offset = _place(b, cfg)
    points = sum(len(s.points) for layer in b.layers for s in layer.segments)
    if points > cfg.limits.max_job_points:
        raise InputError(f"{source}: {points} points exceed limits.max_job_points {cfg.limits.max_job_points}")
    stem = Path(source).stem if source else "gcode"
    job = Job(name or stem, b.layers, cell, {"gcode": {
        "source": os.path.basename(source),
        "frame": "rig" if parser.pneu_frame else "slicer",
        "slicer": parser.slicer,
        "offset_mm": [float(v) for v in offset],
        "arc_tolerance_mm": arc_tolerance_mm,
        "slicer_layer_marks": parser.layer_marks,  # ;LAYER_CHANGE (Prusa) or ;LAYER:n (Cura) comments
        "slicer_layer_z_mm": parser.layer_z_marks,  # ;Z: comments (PrusaSlicer), slicer frame
        "homes_ignored": parser.homes,
        "moves_before_position_known": parser.moves_unplaced,
        "trailing_travel_dropped": b.dropped_trailing,
        "ignored": dict(sorted(parser.ignored.items())),
        "print_length_by_type_mm": {k: round(v, 6) for k, v in sorted(parser.print_by_type.items())},
    }})
    job.gcode_lines = b.lines  # per layer, per segment, per point: the G-code line that produced it
    if cell is not None:
        # a planner job's grid rules (print steps between 4-adjacent cells at the layer's z)
        try:
            from_dict(job.to_dict(), source)
        except JobError as exc:
            raise InputError(str(exc)) from None
    _check_rig(job, b, cfg, source, offset, kin)
    return job


def read(path, cfg, arc_tolerance_mm: float = ARC_TOLERANCE_MM) -> Job:
    """Read a G-code file into a checked job in the rig frame (see the module doc)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise InputError(f"{p}: no such file") from None
    except OSError as exc:
        raise InputError(f"{p}: cannot read: {exc.strerror}") from None
    if not data.strip():
        raise InputError(f"{p}: empty file: no G-code in it")
    try:
        text = data.decode("utf-8", errors="strict")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise InputError(f"{p}:{line}: not a text G-code file (byte {exc.start}, 0x{data[exc.start]:02x}, is not "
                         f"UTF-8)") from None
    nul = data.find(b"\0")
    if nul >= 0:  # valid UTF-8 but binary: say so instead of a parse error about the bytes around it
        line = data.count(b"\n", 0, nul) + 1
        raise InputError(f"{p}:{line}: not a text G-code file (byte {nul} is a NUL byte)")
    return parse_text(text, cfg, str(p), arc_tolerance_mm)
