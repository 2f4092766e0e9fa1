"""The G-code reader on real slicer output (tests/gcode/data, README.md there) and on small hand-written
programs for each modal rule and each refusal."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from pneu import job as jobmod
from pneu.errors import InputError
from pneu.gcode import reader

DATA = Path(__file__).parent / "data"
REAL = {  # file: layers expected from the slice settings (0.3 mm layers, first layer 0.3 mm too)
    "plate_prusa.gcode": 7,  # 2 mm high: 0.3 .. 2.1
    "lbracket_prusa.gcode": 5,  # 1.5 mm high
    "lbracket_cura.gcode": 5,
    "disc_slic3r.gcode": 5,
}


def slicer_layer_z(text: str) -> list[float]:
    """The layer Z values the slicer itself announced: PrusaSlicer ';Z:', Slic3r '; move to next layer (n)'
    on its Z move, Cura ';LAYER:n' with its header's ';Layer height:' (first layer sliced at that height too)."""
    zs, cura_h = [], None
    for line in text.splitlines():
        if line.startswith(";Z:"):
            zs.append(float(line[3:]))
        elif line.startswith(";Layer height:"):
            cura_h = float(line.split(":")[1])
        elif line.startswith(";LAYER:"):
            zs.append(round(cura_h * (int(line[7:]) + 1), 9))
        elif "; move to next layer" in line:
            zs.append(float(re.search(r"Z([-\d.]+)", line).group(1)))
    return zs


def extruding_length(text: str) -> tuple[float, int, set]:
    """Sum of the lengths of moves that advance E, computed directly from the G0/G1 words (the real files
    use neither arcs nor G91 nor G92 on X/Y/Z), the count of such moves and their F values (mm/min)."""
    pos = {"X": None, "Y": None, "Z": None}
    e, rel_e, total, count, f, feeds = 0.0, False, 0.0, 0, None, set()
    for line in text.splitlines():
        code = line.split(";")[0].strip()
        if code.startswith("M83"):
            rel_e = True
        elif code.startswith("M82"):
            rel_e = False
        elif code.startswith("G92"):
            m = re.search(r"E([-\d.]+)", code)
            if m:
                e = float(m.group(1))
        elif code.startswith(("G0 ", "G1 ")):
            words = dict((w[0], float(w[1:])) for w in code.split()[1:])
            f = words.get("F", f)
            new = {a: words.get(a, pos[a]) for a in "XYZ"}
            adv = 0.0
            if "E" in words:
                adv = words["E"] if rel_e else words["E"] - e
                e = e + adv if rel_e else words["E"]
            if None not in pos.values() and adv > 0:
                d = math.dist([pos[a] for a in "XYZ"], [new[a] for a in "XYZ"])
                if d > 0:
                    total += d
                    count += 1
                    feeds.add(f)
            pos = new
    return total, count, feeds


@pytest.fixture(scope="module")
def real_jobs(cfg):
    return {name: reader.read(DATA / name, cfg) for name in REAL}


@pytest.mark.parametrize("name", sorted(REAL))
def test_layers_are_the_slicers_layers(name, real_jobs, cfg):
    job = real_jobs[name]
    announced = slicer_layer_z((DATA / name).read_text())
    assert len(announced) == REAL[name] == len(job.layers)
    # layer z in the rig frame = slicer Z + bed.z_mm (slicer Z 0 is the bed)
    got = [round(layer.z - cfg.bed.z_mm, 9) for layer in job.layers]
    assert got == pytest.approx(announced, abs=1e-9)
    assert got == pytest.approx([0.3 * (k + 1) for k in range(REAL[name])], abs=1e-9)
    # every print point lies on its layer (no vase mode in these files)
    for layer in job.layers:
        for seg in layer.segments:
            if seg.kind == "print":
                assert np.abs(seg.points[:, 2] - layer.z).max() < 1e-9


@pytest.mark.parametrize("name", sorted(REAL))
def test_print_length_equals_the_extruding_moves(name, real_jobs, cfg):
    job = real_jobs[name]
    want, moves, feeds = extruding_length((DATA / name).read_text())
    assert moves > 300
    got = sum(s.length_mm for layer in job.layers for s in layer.segments if s.kind == "print")
    assert got == pytest.approx(want, rel=1e-12, abs=1e-9)
    # the print segments carry exactly the slicer's print feeds, F/60, capped by the rig
    cap = cfg.limits.max_speed_mm_s
    got_feeds = {s.feed_mm_s for layer in job.layers for s in layer.segments if s.kind == "print"}
    assert sorted(got_feeds) == pytest.approx(sorted({min(f / 60, cap) for f in feeds}), abs=1e-12)
    assert len(got_feeds) >= 2
    # ;TYPE: comments: every extruding move of these files is under one (PrusaSlicer, Cura)
    by_type = job.stats["gcode"]["print_length_by_type_mm"]
    if by_type:
        assert sum(by_type.values()) == pytest.approx(want, abs=1e-4)
    # and the count of print steps is the count of extruding moves (one point per move, no arcs here)
    steps = sum(len(s.points) - 1 for layer in job.layers for s in layer.segments if s.kind == "print")
    assert steps == moves


@pytest.mark.parametrize("name", sorted(REAL))
def test_job_is_valid_placed_and_within_limits(name, real_jobs, cfg, kin):
    job = real_jobs[name]
    # the job format's own structural checks (chaining, bottom-up, finite) pass on the written form
    back = jobmod.from_dict(job.to_dict(), name)
    assert len(back.layers) == len(job.layers)
    prints = np.concatenate([s.points for layer in job.layers for s in layer.segments if s.kind == "print"])
    centre = (prints[:, :2].min(axis=0) + prints[:, :2].max(axis=0)) / 2
    assert centre == pytest.approx([cfg.bed.centre_x_mm, cfg.bed.centre_y_mm], abs=1e-9)
    assert prints[:, 2].min() == pytest.approx(cfg.bed.z_mm + 0.3, abs=1e-9)
    feeds = [s.feed_mm_s for layer in job.layers for s in layer.segments]
    assert all(f is not None and 0 < f <= cfg.limits.max_speed_mm_s for f in feeds)
    jobmod.check_against_rig(job, kin, cfg.limits)
    # the job starts at the first position the file fully set and ends with its last print move
    assert job.layers[0].segments[0].kind in ("print", "travel")
    assert job.layers[-1].segments[-1].kind == "print"


def test_prusa_plate_feeds_and_first_moves(real_jobs, cfg):
    """plate_prusa.gcode lines 26-35: layer change to Z.3, retract, hop to Z.7, travel, drop, prime, skirt."""
    job = real_jobs["plate_prusa.gcode"]
    off = np.array(job.stats["gcode"]["offset_mm"])
    first = job.layers[0].segments[0]
    assert first.kind == "travel"
    # anchor: "G1 X85.004 Y85.787" at the hop height .7, then "G1 Z.3" (F7800 -> 130 mm/s, under the 150 cap)
    assert first.points - off == pytest.approx(np.array([[85.004, 85.787, 0.7], [85.004, 85.787, 0.3]]))
    assert first.feed_mm_s == pytest.approx(7800 / 60)
    skirt = job.layers[0].segments[1]
    assert skirt.kind == "print" and skirt.feed_mm_s == pytest.approx(1800 / 60)
    assert skirt.points[1] - off == pytest.approx([86.753, 84.328, 0.3])
    assert job.gcode_lines[0][1][1] == 35  # "G1 X86.753 Y84.328 E.15217" is file line 35
    # the plate's 20 mm square and its skirt: bed coordinates 100 +- 16.536 mm
    assert job.stats["gcode"]["slicer"] == "PrusaSlicer 2.5.0"
    assert off == pytest.approx([cfg.bed.centre_x_mm - 100.0, cfg.bed.centre_y_mm - 100.0, cfg.bed.z_mm])


def test_feed_capped_by_the_rig(cfg):
    text = "G1 X0 Y0 Z0.3 F600\nG1 X10 E1 F30000\nG1 X20 E2 F1200\n"
    job = reader.parse_text(text, cfg, "cap.gcode")
    feeds = [s.feed_mm_s for s in job.layers[0].segments]
    assert feeds == [cfg.limits.max_speed_mm_s, 20.0]


def test_placement_follows_the_config(cfg):
    moved = cfg.with_overrides({"bed": {"z_mm": -280.0, "centre_x_mm": 12.0, "centre_y_mm": -7.0}})
    job = reader.read(DATA / "lbracket_prusa.gcode", moved)
    base = reader.read(DATA / "lbracket_prusa.gcode", cfg)
    shift = np.array([12.0, -7.0, 20.0])
    for la, lb in zip(job.layers, base.layers):
        assert la.z == pytest.approx(lb.z + 20.0)
        for sa, sb in zip(la.segments, lb.segments):
            assert sa.points == pytest.approx(sb.points + shift, abs=1e-9)


# ---------------------------------------------------------------------- modal rules
def _points(job):
    return [(s.kind, np.round(s.points, 9).tolist()) for layer in job.layers for s in layer.segments]


def test_absolute_and_relative_e_and_g92(cfg):
    """The same path in M82 absolute E with G92 resets and in M83 relative E gives the same job."""
    absolute = "\n".join([
        "M82", "G92 E0", "G1 X0 Y0 Z0.3 F1200",
        "G1 X10 Y0 E1",  # print
        "G1 E0.5",  # retract (E only): no point
        "G1 X10 Y10",  # travel
        "G1 E1",  # prime
        "G92 E0",  # reset: the next E1 advances by 1
        "G1 X0 Y10 E1",  # print
        "G1 X0 Y0 E0.8",  # E goes down while moving: a wipe, travel
        "G1 X5 Y5 E0.8",  # no E advance: travel
    ])
    relative = "\n".join([
        "M83", "G1 X0 Y0 Z0.3 F1200",
        "G1 X10 Y0 E1", "G1 E-0.5", "G1 X10 Y10", "G1 E0.5", "G1 X0 Y10 E1", "G1 X0 Y0 E-0.2",
        "G1 X5 Y5 E0", "G1 X6 Y6 E0.1",
    ])
    a = reader.parse_text(absolute + "\nG1 X6 Y6 E0.9\n", cfg, "abs")
    b = reader.parse_text(relative + "\n", cfg, "rel")
    assert _points(a) == _points(b)
    kinds = [k for k, _ in _points(a)]
    assert kinds == ["print", "travel", "print", "travel", "print"]


def test_g91_makes_e_relative_unless_m82_m83_say_otherwise(cfg):
    """Marlin: G91 makes XYZ and E relative; M82 after it keeps E absolute."""
    g91 = "G90\nG1 X0 Y0 Z0.3\nG91\nG1 X10 E1\nG1 X10 E1\n"
    job = reader.parse_text(g91, cfg, "g91")
    seg = job.layers[0].segments[0]
    assert seg.kind == "print" and len(seg.points) == 3  # both relative E1 advance
    g91_m82 = "G90\nG1 X0 Y0 Z0.3\nG91\nM82\nG1 X10 E1\nG1 X10 E1\n"
    job = reader.parse_text(g91_m82, cfg, "g91m82")
    kinds = [s.kind for s in job.layers[0].segments]
    # absolute E1 then E1 again: only the first advances; the second move is travel, trailing, dropped
    assert kinds == ["print"] and len(job.layers[0].segments[0].points) == 2


def test_g92_on_axes_shifts_the_logical_frame(cfg):
    text = "G1 X0 Y0 Z0.3\nG1 X10 E1\nG92 X0\nG1 X10 E2\n"  # after G92 X0 at machine 10, X10 is machine 20
    job = reader.parse_text(text, cfg, "g92")
    off = np.array(job.stats["gcode"]["offset_mm"])
    pts = job.layers[0].segments[0].points - off
    assert pts[:, 0].tolist() == pytest.approx([0.0, 10.0, 20.0])


def test_layers_from_print_z_travel_belongs_to_the_next_layer(cfg):
    text = "\n".join([
        "G1 X0 Y0 Z0.2 F600", "G1 X10 E1",  # layer 1
        "G1 Z0.6", "G1 X0", "G1 Z0.4",  # z-hop travel, lands at layer 2
        "G1 X10 E2",  # layer 2
        "G1 Z5", "G1 X50 Y50",  # end: trailing travel, dropped
    ]) + "\n"
    job = reader.parse_text(text, cfg, "layers")
    off = np.array(job.stats["gcode"]["offset_mm"])
    assert [round(layer.z - cfg.bed.z_mm, 9) for layer in job.layers] == [0.2, 0.4]
    hop = job.layers[1].segments[0]
    assert hop.kind == "travel"
    assert (hop.points - off)[:, [0, 2]] == pytest.approx(np.array([[10, 0.2], [10, 0.6], [0, 0.6], [0, 0.4]]))
    assert job.layers[-1].segments[-1].kind == "print"
    assert [ln for ln in job.gcode_lines[1][1]] == [5, 6]


def test_comments_line_numbers_and_checksums(cfg):
    def ck(s):
        c = 0
        for ch in s:
            c ^= ord(ch)
        return f"{s}*{c}"
    text = "\n".join([
        "; header", "", ck("N1 G1 X0 Y0 Z0.3 F600"), "(a whole-line comment)",
        ck("N2 G1 X10 (inline) E1") + " ; trailing", "n3 g1 x20 e2", "%",
    ]) + "\n"
    job = reader.parse_text(text, cfg, "ck")
    off = np.array(job.stats["gcode"]["offset_mm"])
    assert (job.layers[0].segments[0].points - off)[:, 0].tolist() == pytest.approx([0, 10, 20])
    assert job.gcode_lines[0][0] == [3, 5, 6]


def test_ignored_commands_are_counted_and_g28_does_not_move(cfg):
    text = "M104 S200\nM109 S200\nM140 S60\nM190 S60\nM106 S255\nM107\nM84\nM117 Printing now...\nM73 P0\nG21\n" \
           "G28\nG1 X0 Y0 Z0.3\nG1 X10 E1\nG28 X0 Y0\nG1 X20 E2\n"
    job = reader.parse_text(text, cfg, "ign")
    st = job.stats["gcode"]
    assert st["homes_ignored"] == 2
    assert st["ignored"] == {"G21": 1, "M104": 1, "M106": 1, "M107": 1, "M109": 1, "M117": 1, "M140": 1,
                             "M190": 1, "M73": 1, "M84": 1}
    seg = job.layers[0].segments[0]
    assert len(seg.points) == 3 and seg.kind == "print"  # G28 between the prints kept the chain


# ---------------------------------------------------------------------- refusals with line numbers
BAD = [
    ("G1 X0 Y0 Z0.3\nG20\nG1 X1 E1\n", 2, "G20 (inch units) is not supported"),
    ("G1 X0 Y0 Z0.3\nG1 X1 E1\nG38.2 Z-5\n", 3, "unsupported command G38.2"),
    ("G1 X0 Y0 Z0.3\nG1 X1 E1\nG5 X2\n", 3, "unsupported command G5"),
    ("G1 X0 Y0 Z0.3\nM999\n", 2, "unsupported command M999"),
    ("G1 X0 Y0 Z0.3\nG1 X1.2.3 E1\n", 2, "malformed G-code near '.3 E1'"),
    ("G1 X0 Y0 Z0.3\nG1 Xabc E1\n", 2, "G1: X without a number"),
    ("G1 X0 Y0 Z0.3\nG1 X1 E1 Q4\n", 2, "unsupported word Q4"),
    ("G1 X0 Y0 Z0.3\nG1 X1 X2 E1\n", 2, "X given twice"),
    ("N1 G1 X0 Y0 Z0.3*99\n", 1, "checksum mismatch"),
    ("G1 X0 Y0 Z0.3\nT1\n", 2, "tool change"),
    ("G1 X0 Y0 Z0.3\nG18\n", 2, "outside the XY plane"),
    ("G1 X0 Y0 Z0.3\nG92\n", 2, "G92 without axes"),
    ("G1 X0 Y0 Z0.3\nG1 X1 E1 F0\n", 2, "feed F0 must be positive"),
    ("G1 X0 Y0\nG1 X1 E1\n", 2, "extruding move from a position the file never set"),
    ("G1 X0 Y0 Z0.3\nG2 X10 Y0 I1 J0 E1\n", 2, "off the arc's circle"),
    ("G1 X0 Y0 Z0.3\nG2 X10 Y0 E1\n", 2, "needs I/J (centre offset) or R"),
    ("G1 X0 Y0 Z0.3\nG2 X10 Y0 R2 E1\n", 2, "shorter than half the chord"),
    ("G1 X0 Y0 Z0.3\nG1 X1 (open comment E1\n", 2, "comment '(' is not closed"),
    ("G1 X0 Y0 Z0.6\nG1 X1 E1\nG1 Z0.3\nG1 X2 E2\n", 4, "below the layer at Z0.6"),
    ("G1 X0 Y0 Z0.3\nG1 X1 E1\n;pneu-layer: z=0\n", 3, "without ';pneu-frame: rig'"),
    ("G1 X0 Y0 Z0.3\n;pneu-frame: rig\n", 2, "must come before the first move"),
]


@pytest.mark.parametrize("text,line,message", BAD, ids=[b[2][:28] for b in BAD])
def test_refusals_name_the_line(text, line, message, cfg):
    with pytest.raises(InputError) as exc:
        reader.parse_text(text, cfg, "bad.gcode")
    msg = str(exc.value)
    assert msg.startswith(f"bad.gcode:{line}: "), msg
    assert message in msg
    assert "\n" not in msg


def test_no_print_moves_is_refused(cfg):
    with pytest.raises(InputError, match=r"^t.gcode: no print moves"):
        reader.parse_text("G1 X0 Y0 Z1\nG1 X10\n", cfg, "t.gcode")


def test_out_of_workspace_is_refused_naming_the_line(cfg):
    # prints centred on the bed; line 4 travels 600 mm out along +x, beyond any stroke
    text = "G1 X0 Y0 Z0.3 F600\nG1 X10 E1\nG1 X10 Y10\nG1 X610 Y10\nG1 X10 Y10\nG1 X0 Y10 E2\n"
    with pytest.raises(InputError) as exc:
        reader.parse_text(text, cfg, "far.gcode")
    msg = str(exc.value)
    assert msg.startswith("far.gcode:4: the move to X610.000 Y10.000 Z0.300 (rig (605.000, 5.000, -299.700) mm)")
    assert "out of the rig's reach" in msg


def test_out_of_workspace_real_file_names_its_first_line(cfg):
    # a bed 600 mm lower than the rig reaches: the first point (anchor, line 29 "G1 X85.004 Y85.787") fails
    low = cfg.with_overrides({"bed": {"z_mm": -900.0}})
    with pytest.raises(InputError, match=r"plate_prusa.gcode:29: the move to X85.004 Y85.787 Z0.700 "):
        reader.read(DATA / "plate_prusa.gcode", low)


def test_read_errors(tmp_path, cfg):
    with pytest.raises(InputError, match="no such file"):
        reader.read(tmp_path / "missing.gcode", cfg)
    p = tmp_path / "bin.gcode"
    p.write_bytes(b"G1 X0\xff\xfe\n")
    with pytest.raises(InputError, match="not a text G-code file"):
        reader.read(p, cfg)


def test_start_and_end_gcode_accounting(real_jobs):
    # PrusaSlicer: "G1 Z5", "G1 Z.3", "G1 Z.7" move before X/Y are known; the end G-code's lift after
    # the last print is dropped (its "G28 X0" is ignored, like the start's "G28")
    g = real_jobs["plate_prusa.gcode"].stats["gcode"]
    assert (g["moves_before_position_known"], g["trailing_travel_dropped"], g["homes_ignored"]) == (3, 1, 2)
    # Cura: "G1 Z15.0" and "G1 F600 Z1.3" before "G0 ... X94.623 Y94.349 Z1.3"; nothing moves after the last print
    g = real_jobs["lbracket_cura.gcode"].stats["gcode"]
    assert (g["moves_before_position_known"], g["trailing_travel_dropped"], g["homes_ignored"]) == (2, 0, 2)


def test_prusa_printer_checks_and_free_text_are_ignored(cfg):
    text = 'M862.3 P "MK3S"\nM862.1 P0.4\nM117 G1 X5 is only text\nM201 X1000 Y1000\nN7\n' \
           "g1 x0 y0 z0.3 f600\nG28 X Y\nG01 X10 E1\n"
    job = reader.parse_text(text, cfg, "prusa")
    assert job.stats["gcode"]["ignored"] == {"M117": 1, "M201": 1, "M862.1": 1, "M862.3": 1}
    assert len(job.layers[0].segments[0].points) == 2


@pytest.mark.parametrize("line", ["G90 G21", "G21 G90", "G1 X1 G90 E1", "M82 E0"])
def test_one_command_per_line(line, cfg):
    with pytest.raises(InputError, match=r"^c.gcode:2: .*(one command per line|takes no parameters)"):
        reader.parse_text(f"G1 X0 Y0 Z0.3\n{line}\nG1 X5 E1\n", cfg, "c.gcode")


def test_point_limit_stops_reading_at_the_line(cfg):
    small = cfg.with_overrides({"limits": {"max_job_points": 3}})
    text = "G1 X0 Y0 Z0.3\nG1 X1 E1\nG1 X2 E2\nG1 X3 E3\nG1 X4 E4\n"
    with pytest.raises(InputError, match=r"^lim.gcode:4: more moves than limits.max_job_points \(3\)"):
        reader.parse_text(text, small, "lim.gcode")
    assert len(reader.parse_text(text, cfg, "lim.gcode").layers[0].segments[0].points) == 5
