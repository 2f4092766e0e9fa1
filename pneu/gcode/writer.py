"""Write a job as G-code in absolute rig-frame coordinates (docs/gcode.md).

The file reads as ordinary G-code (G21, G90, M83, G0 travel, G1 print with a nominal relative E), and
its ``;pneu-`` comments carry what G-code cannot: the layers, the segment boundaries and each
segment's feed (or its absence). :func:`pneu.gcode.reader.read` keeps the frame of a file that starts
``;pneu-frame: rig`` and rebuilds the same job: same layers, segments, kinds, feeds, and points to the
nine decimals written here (1e-9 mm, what ``job.json`` keeps too).
"""

from __future__ import annotations

import json
import os


import numpy as np

from pneu.fsutil import atomic_write
from pneu.job import Job

# E per mm of path: a 0.4 x 0.3 mm bead from 1.75 mm filament (0.12 / 2.405 mm^2). Nominal only: the
# rig's extruder is switched on and off per segment, E just marks print moves for other G-code tools.
E_PER_MM = 0.05


def _num(v: float) -> str:
    s = f"{v:.9f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def _xyz(p) -> str:
    return f"X{_num(p[0])} Y{_num(p[1])} Z{_num(p[2])}"


def to_text(job: Job, print_feed_mm_s: float | None = None, travel_feed_mm_s: float | None = None) -> str:
    """The job as G-code text. Segments without a feed get F from the optional defaults (for other
    G-code tools); their marker still says ``feed_mm_s=none`` so reading back restores None."""
    out = [
        f"; pneu job {job.name!r} as G-code (pneu.gcode.writer): absolute rig-frame mm, z up",
        ";pneu-frame: rig",
        f";pneu-name: {json.dumps(job.name)}",
        f";pneu-grid: cell_mm={'none' if job.cell_mm is None else repr(float(job.cell_mm))}",
        "G21",
        "G90",
        "M83",
    ]
    first = job.layers[0].segments[0].points[0]
    out.append(f"G0 {_xyz(first)} ; start of the job")
    for layer in job.layers:
        out.append(f";pneu-layer: z={_num(layer.z)}")
        for seg in layer.segments:
            feed = seg.feed_mm_s
            out.append(f";pneu-segment: kind={seg.kind} feed_mm_s={'none' if feed is None else repr(float(feed))}")
            if feed is None:
                feed = print_feed_mm_s if seg.kind == "print" else travel_feed_mm_s
            f_word = "" if feed is None else f" F{_num(feed * 60.0)}"
            pts = np.asarray(seg.points, dtype=float)
            steps = np.linalg.norm(np.diff(pts, axis=0), axis=1)
            for k in range(1, len(pts)):
                if seg.kind == "print":
                    out.append(f"G1 {_xyz(pts[k])} E{_num(steps[k - 1] * E_PER_MM)}{f_word}")
                else:
                    out.append(f"G0 {_xyz(pts[k])}{f_word}")
                f_word = ""
    out.append("M107 ; end of the job")
    return "\n".join(out) + "\n"


def export(job: Job, path: str | os.PathLike, **feeds) -> None:
    """Write :func:`to_text` atomically: a crash never leaves half a G-code file."""
    atomic_write(path, to_text(job, **feeds))
