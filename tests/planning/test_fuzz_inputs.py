"""Bad files named as bad files (issue 13 item 5).

Truncated, empty, binary-garbage and wrong-format STL, CSV and G-code files each get one error line that
says what is wrong with the file (and the line, where there is one), exit code 2, never a traceback and
never the name of a missing Python module. Then a fuzz: a few thousand mutated files through the planning
entry in-process, and a handful through the real `pneuctl plan` process. A bigger run:
``.venv/bin/python bench/fuzz_inputs.py --count 50000``.
"""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

sys.path.insert(0, str(Path(__file__).resolve().parent))
import fuzzing  # noqa: E402

ROOT = fuzzing.ROOT
CASES = 3000  # 2 shared cores: 5-26 s wall (load 5-10), ~10 s of CPU; the module ~51 s wall at load 9.6
TIME_BOUND_S = 30.0  # per file: a hang bound; the slowest of 34,000 mutated files took 2.5 s (load 6-10)


@pytest.fixture(scope="module")
def planner(tmp_path_factory):
    return fuzzing.Planner(tmp_path_factory.mktemp("fuzz_out") / "job.json")


def _refusal(planner, path, options=None):
    out = planner.run(path, options or {}, TIME_BOUND_S)
    assert fuzzing.problem(out) is None, out
    assert out.rc == 2, out
    return out.message.strip()[len("pneuctl: error: "):]


def _box_stl(size_mm=20.0):
    return trimesh.creation.box((size_mm,) * 3).export(file_type="stl")


def test_the_seeds_plan(tmp_path, planner):
    for seed in fuzzing.make_seeds(tmp_path / "seeds"):
        p = tmp_path / f"{seed.name}{seed.suffix}"
        p.write_bytes(seed.data)
        out = planner.run(p, seed.options, TIME_BOUND_S)
        assert out.rc == 0, (seed.name, out.message)


def test_bad_stl_files_say_what_is_wrong(tmp_path, planner):
    good = _box_stl()  # 12 triangles: 84 + 12 * 50 = 684 bytes
    assert len(good) == 684
    cases = {
        "empty.stl": (b"", "empty file (0 bytes), not an STL mesh"),
        "trunc.stl": (good[:342], "truncated or not an STL mesh: a binary STL header declaring 12 triangles "
                                  "needs 684 bytes, the file has 342 (5.2 triangles)"),
        "long.stl": (good + b"\0" * 7, "needs 684 bytes, the file has 691 (7 bytes too many)"),
        "short.stl": (good[:40], "40 bytes, shorter than a binary STL header (84 bytes)"),
        "zero.stl": (good[:80] + b"\0\0\0\0", "the mesh is empty (the binary STL declares 0 triangles)"),
    }
    garbage = bytearray(np.random.default_rng(5).integers(0, 256, 300, dtype=np.uint8).tobytes())
    garbage[80:84] = (1_000_000).to_bytes(4, "little")
    cases["garbage.stl"] = (bytes(garbage), "declaring 1000000 triangles needs 50000084 bytes, the file has 300")
    nan = bytearray(good)
    nan[84 + 50 * 3 + 12:84 + 50 * 3 + 16] = np.float32("nan").tobytes()  # triangle 4, vertex 1, x
    cases["nan.stl"] = (bytes(nan), "triangle 4 of 12 has a non-finite coordinate")
    ascii_stl = trimesh.creation.box((20.0,) * 3).export(file_type="stl_ascii").encode()
    lines = ascii_stl.split(b"\n")
    cases["trunc_ascii.stl"] = (b"\n".join(lines[:40]) + b"\n    endl",
                                "line 41 (the last line: a truncated file?): expected 'vertex x y z' (2 of 3 "
                                "vertices read), got 'endl'")
    bad_vertex = lines.copy()
    bad_vertex[10] = b"      vertex 1.0 2.0"
    cases["vertex.stl"] = (b"\n".join(bad_vertex), "line 11: expected 'vertex x y z' with three numbers")
    cases["obj.stl"] = (trimesh.creation.box((20.0,) * 3).export(file_type="obj").encode(),
                        "not an STL mesh: looks like a Wavefront OBJ mesh")
    cases["zip.stl"] = (b"PK\x03\x04" + b"\0" * 200, "looks like a ZIP archive (3MF, AMF or zipped files)")
    cases["ply.stl"] = (b"ply\nformat ascii 1.0\nelement vertex 8\n" + b"\0" * 100, "looks like a PLY mesh")
    cases["highbyte.stl"] = (b"solid x\n  facet normal 0 0 1\n\xff\xfe\n",
                             "line 3: byte 29 (0xff) is not ASCII: a corrupt ASCII STL")
    for name, (data, want) in cases.items():
        p = tmp_path / name
        p.write_bytes(data)
        msg = _refusal(planner, p, fuzzing.STL_OPTIONS)
        assert msg.startswith(str(p)) and want in msg, (name, msg)


def test_other_mesh_formats_and_directories_are_named(tmp_path, planner):
    obj = tmp_path / "part.obj"
    obj.write_text(trimesh.creation.box((20.0,) * 3).export(file_type="obj"))
    assert _refusal(planner, obj) == f"{obj}: a .obj model: pneu reads meshes as STL; export it as STL (binary or ASCII)"
    for name, what in (("d.stl", "an STL file"), ("d.csv", "a CSV file")):
        (tmp_path / name).mkdir()
        assert _refusal(planner, tmp_path / name) == f"{tmp_path / name}: a directory, not {what}"


def test_a_mesh_beyond_the_rigs_reach_is_refused_before_slicing(tmp_path, planner, kin):
    """A 20 mm cube exported in micrometres is 20000 mm wide: refused by size, not sliced into 8e12 cells."""
    p = tmp_path / "um.stl"
    p.write_bytes(_box_stl(20000.0))
    msg = _refusal(planner, p, {"cell": 1.0})
    across = 2 * (kin.base_radius_mm + kin.rod_length_mm)
    assert f"the mesh is 2e+04 x 2e+04 x 2e+04 mm, larger than the rig can reach ({across:.4g} x" in msg
    assert msg.endswith("wrong units?")
    huge = bytearray(_box_stl())
    huge[84 + 12:84 + 16] = np.float32(3e20).tobytes()  # triangle 1, vertex 1, x: finite but absurd
    p.write_bytes(bytes(huge))
    assert "triangle 1 has the vertex (3e+20, " in _refusal(planner, p, fuzzing.STL_OPTIONS)


def test_bad_csv_files_say_what_is_wrong(tmp_path, planner):
    cases = {
        "empty.csv": (b"", "empty file: expected the header 'x,y,z'"),
        "binary.csv": (b"x,y,z\n1,2,-300\n\x89PNG\r\n", "line 3: not a text CSV file (byte 15, 0x89, is not UTF-8)"),
        "trunc.csv": (b"x,y,z\n0,0,-300\n10,0,-300\n10,", "line 4: expected 3 values x,y,z, got 2"),
        "header.csv": (b"a,b,c\n0,0,-300\n", "line 1: expected the header 'x,y,z'"),
        "word.csv": (b"x,y,z\n0,0,-300\n0,abc,-300\n", "line 3: not a number in '0,abc,-300'"),
        "nan.csv": (b"x,y,z\n0,0,-300\n0,nan,-300\n", "line 3: coordinates must be finite"),
        "far.csv": (b"x,y,z\n0,0,-300\n1e300,0,-300\n-1e300,10,-300\n", "is more than 2^30 cells"),
    }
    for name, (data, want) in cases.items():
        p = tmp_path / name
        p.write_bytes(data)
        msg = _refusal(planner, p)
        assert msg.startswith(str(p)) and want in msg, (name, msg)
    far = tmp_path / "far_z.csv"
    far.write_bytes(b"x,y,z\n0,0,-300\n10,0,-300\n10,0,1" + b"0" * 200 + b"\n")
    assert _refusal(planner, far) == "layer 2 (z 1e+200 mm): point (10, 0, 1e+200) mm is outside the reachable workspace"
    bom = tmp_path / "bom.csv"  # a spreadsheet's UTF-8 byte-order mark is not an error
    bom.write_bytes(b"\xef\xbb\xbfx,y,z\n0,0,-300\n10,0,-300\n")
    assert planner.run(bom, {}, TIME_BOUND_S).rc == 0


def test_bad_gcode_files_say_what_is_wrong(tmp_path, planner):
    cases = {
        "empty.gcode": (b"\n\n", "empty file: no G-code in it"),
        "binary.gcode": (b"G21\nG90\n\x00\x01\x02garbage", ":3: not a text G-code file (byte 8 is a NUL byte)"),
        "latin1.gcode": (b"G21\n; caf\xe9\n", ":2: not a text G-code file (byte 9, 0xe9, is not UTF-8)"),
        "trunc.gcode": (b"G21\nG90\nM83\nG1 X10 Y0 Z0.3 F3000\nG1 X20 Y", ":5: G1: Y without a number"),
        # a 200-digit X: out of reach, said in one line (no numpy overflow warnings from Eq. 4.5)
        "huge.gcode": (b"G21\nG90\nM83\nG1 X10 Y0 Z0.3 F3000\nG1 X1" + b"0" * 200 + b" Y0 E1\nG1 X10 Y10 E1\n",
                       ":4: the move to X0.000 Y0.000 Z0.300 (rig (-5e+199, -5.000, -299.700) mm) is out of"),
        # a corrupt centre offset: refused before 2e7 points are made for its circle
        "arc.gcode": (b"G21\nG90\nM83\nG1 X10 Y0 Z0.3 F3000\nG2 X10 Y0 I-99999999999999 J0 E1\n",
                      ":5: G2: an arc of radius 1e+14 mm: at 0.01 mm chord tolerance its circle needs more points"),
    }
    for name, (data, want) in cases.items():
        p = tmp_path / name
        p.write_bytes(data)
        msg = _refusal(planner, p)
        assert msg.startswith(str(p)) and want in msg, (name, msg)


def test_fuzzed_files_exit_0_or_2_with_one_line(tmp_path):
    failures, counts, times = fuzzing.fuzz(tmp_path, CASES, TIME_BOUND_S)
    assert not failures, failures[:5]
    assert counts[0] + counts[2] == CASES
    # the fuzz reaches both sides: mutated files that still plan, and refusals
    assert counts[0] >= CASES // 50 and counts[2] >= CASES // 2, counts


def test_a_handful_through_the_real_pneuctl_plan(tmp_path):
    """The subprocess: what a user sees on the terminal, exit code and stderr, for a few mutated files
    and the corrupt binary STL of the issue (no charset_normalizer in the message)."""
    seeds = fuzzing.make_seeds(tmp_path / "seeds")
    garbage = np.random.default_rng(1).integers(0, 256, 300, dtype=np.uint8).tobytes()
    files = [("corrupt.stl", garbage, fuzzing.STL_OPTIONS)]
    for k in (0, 2, 3):  # a binary STL, a CSV, a G-code (each subprocess pays ~4 s of imports at load 7)
        seed, _, data = fuzzing.make_case(seeds, k)
        files.append((f"case{k}{seed.suffix}", data, seed.options))
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    rcs = []
    for name, data, options in files:
        p = tmp_path / name
        p.write_bytes(data)
        argv = [sys.executable, "-m", "pneu.cli.main", "--config", str(ROOT / "config" / "rig.yaml"), "plan", str(p),
                "-o", str(tmp_path / "job.json")]
        for flag, v in options.items():
            argv += [f"--{flag}", str(v)]
        r = subprocess.run(argv, capture_output=True, text=True, timeout=120, env=env)
        out = fuzzing.Outcome(r.returncode, r.stderr + r.stdout, 0.0)
        assert fuzzing.problem(out) is None, (name, r.returncode, r.stderr)
        rcs.append(r.returncode)
        if name == "corrupt.stl":
            assert r.returncode == 2 and "not an STL mesh" in r.stderr and "module" not in r.stderr
    assert set(rcs) <= {0, 2}
