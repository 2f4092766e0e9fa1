"""Reading STL files, checked as files first: a bad file is named as a bad file.

Every problem is a :class:`pneu.errors.InputError` whose one-line message starts with the path and says
what is wrong with the file (with the line for ASCII STL): empty, truncated, another format, a
malformed facet, a non-finite coordinate. The mesh library is given only triangles that were read and
checked here, so its own error texts (which can name a missing optional module) never reach a user.

Binary STL: an 80-byte header, a little-endian uint32 triangle count, then 50 bytes per triangle (normal,
three vertices as float32, a 2-byte attribute word); the file is exactly 84 + 50 n bytes. A binary file
whose header happens to start with "solid" is recognised by that exact size. ASCII STL: ``solid name``,
then per facet ``facet normal nx ny nz / outer loop / vertex x y z`` (three times) ``/ endloop /
endfacet``, then ``endsolid``; several solids in one file are read one after the other. The facet
normals are not used (the slicer needs only the vertices).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pneu.errors import InputError
from pneu.planning.filein import read_bytes

HEADER_BYTES = 84
TRIANGLE_BYTES = 50
_BINARY = np.dtype([("normal", "<f4", 3), ("vertices", "<f4", (3, 3)), ("attribute", "<u2")])
_FACET_TOKENS = 21  # facet normal n n n outer loop (vertex x y z) x3 endloop endfacet
_KEYWORDS = {0: "facet", 1: "normal", 5: "outer", 6: "loop", 7: "vertex", 11: "vertex", 15: "vertex",
             19: "endloop", 20: "endfacet"}
_NUMBER_COLUMNS = [2, 3, 4, 8, 9, 10, 12, 13, 14, 16, 17, 18]
# pneu.planning.mesh merges vertices by scaling them by 1e8 and rounding to int64: beyond
# 9.2e18 / 1e8 ~ 9e10 that overflows. Nothing this rig prints comes near; a coordinate past it is a
# corrupt file, not a model in mm.
MAX_COORD_MM = 1e10


def read_triangles(path: str | Path) -> np.ndarray:
    """The triangles of an STL file, (n, 3, 3) float64 mm (n >= 1), or an InputError naming what is wrong."""
    p = Path(path)
    data = read_bytes(p, "an STL")
    if not data:
        raise InputError(f"{p}: empty file (0 bytes), not an STL mesh")
    if len(data) >= HEADER_BYTES:
        n = int(np.frombuffer(data, "<u4", 1, 80)[0])
        if len(data) == HEADER_BYTES + TRIANGLE_BYTES * n:
            return _binary(p, data, n)
    if data.lstrip()[:5].lower() == b"solid":
        return _ascii(p, data)
    other = _other_format(data)
    if other:
        raise InputError(f"{p}: not an STL mesh: looks like {other}; export the model as STL")
    if len(data) < HEADER_BYTES:
        raise InputError(f"{p}: not an STL mesh: {len(data)} bytes, shorter than a binary STL header "
                         f"({HEADER_BYTES} bytes) and not ASCII STL (no 'solid' at the start)")
    n = int(np.frombuffer(data, "<u4", 1, 80)[0])
    want = HEADER_BYTES + TRIANGLE_BYTES * n
    if len(data) < want:
        have = (len(data) - HEADER_BYTES) / TRIANGLE_BYTES
        raise InputError(f"{p}: truncated or not an STL mesh: a binary STL header declaring {n} triangles "
                         f"needs {want} bytes, the file has {len(data)} ({have:.1f} triangles)")
    raise InputError(f"{p}: not an STL mesh: a binary STL header declaring {n} triangles needs {want} bytes, "
                     f"the file has {len(data)} ({len(data) - want} bytes too many)")


def _binary(p: Path, data: bytes, n: int) -> np.ndarray:
    if n == 0:
        raise InputError(f"{p}: the mesh is empty (the binary STL declares 0 triangles)")
    with np.errstate(invalid="ignore"):  # NaN payloads of a corrupt file: refused just below
        tri = np.frombuffer(data, _BINARY, n, HEADER_BYTES)["vertices"].astype(np.float64)
    bad = ~np.isfinite(tri).all(axis=(1, 2))
    if bad.any():
        raise InputError(f"{p}: triangle {int(np.argmax(bad)) + 1} of {n} has a non-finite coordinate "
                         f"(NaN or infinity): a corrupt binary STL")
    return _in_range(p, tri, "triangle")


def _ascii(p: Path, data: bytes) -> np.ndarray:
    try:
        text = data.decode("ascii")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise InputError(f"{p} line {line}: byte {exc.start} (0x{data[exc.start]:02x}) is not ASCII: "
                         f"a corrupt ASCII STL (or a binary STL of the wrong length)") from None
    tri = _ascii_fast(text)
    if tri is None:
        tri = _ascii_checked(p, text)
    if not len(tri):
        raise InputError(f"{p}: the mesh is empty (the ASCII STL has no facets)")
    bad = ~np.isfinite(tri).all(axis=(1, 2))
    if bad.any():
        raise InputError(f"{p}: facet {int(np.argmax(bad)) + 1} has a non-finite coordinate (NaN or infinity)")
    return _in_range(p, tri, "facet")


def _in_range(p: Path, tri: np.ndarray, what: str) -> np.ndarray:
    big = (np.abs(tri) > MAX_COORD_MM).any(axis=(1, 2))
    if big.any():
        k = int(np.argmax(big))
        v = tri[k][np.abs(tri[k]).max(axis=1).argmax()]
        raise InputError(f"{p}: {what} {k + 1} has the vertex ({v[0]:g}, {v[1]:g}, {v[2]:g}), beyond "
                         f"+-{MAX_COORD_MM:g} mm: a corrupt file, not a model in mm")
    return tri


def _ascii_fast(text: str) -> np.ndarray | None:
    """One solid in the common layout, vectorised; None when anything differs (the checked reader then
    finds and names the line)."""
    lines = text.split("\n", 1)
    if len(lines) < 2 or not lines[0].strip().lower().startswith("solid"):
        return None
    tokens = lines[1].split()
    end = len(tokens)
    for k in range(max(0, end - 2), end):  # "endsolid" or "endsolid name"
        if tokens[k].lower() == "endsolid":
            end = k
            break
    else:
        return None
    if end % _FACET_TOKENS or len(tokens) - end > 2:
        return None
    grid = np.array(tokens[:end], dtype=object).reshape(-1, _FACET_TOKENS)
    for col, word in _KEYWORDS.items():
        if not all(t.lower() == word for t in grid[:, col]):
            return None
    try:
        nums = np.array(grid[:, _NUMBER_COLUMNS[3:]].ravel(), dtype=np.float64)
        np.array(grid[:, _NUMBER_COLUMNS[:3]].ravel(), dtype=np.float64)
    except ValueError:
        return None
    return nums.reshape(-1, 3, 3)


def _ascii_checked(p: Path, text: str) -> np.ndarray:
    """Line by line, naming the first line that breaks the ASCII STL grammar."""
    tri: list[list[float]] = []
    vertex: list[float] = []
    state = "solid"  # solid -> facet|endsolid -> loop -> vertex x3 -> endloop -> endfacet -> facet|endsolid
    last = 0
    lines = text.split("\n")
    last_text = max((k for k, ln in enumerate(lines, start=1) if ln.strip()), default=0)
    for no, raw in enumerate(lines, start=1):
        words = raw.split()
        if not words:
            continue
        last = no
        head = words[0].lower()
        where = f"{p} line {no}" + (" (the last line: a truncated file?)" if no == last_text else "")
        if state == "solid":
            if head != "solid":
                raise InputError(f"{where}: expected 'solid', got {raw.strip()[:40]!r}")
            state = "facet"
        elif state == "facet":
            if head == "endsolid":
                state = "solid"
            elif head == "facet":
                if len(words) != 5 or words[1].lower() != "normal" or not _numbers(words[2:]):
                    raise InputError(f"{where}: expected 'facet normal nx ny nz', got {raw.strip()[:60]!r}")
                state = "loop"
            else:
                raise InputError(f"{where}: expected 'facet normal' or 'endsolid', got {raw.strip()[:40]!r}")
        elif state == "loop":
            if [w.lower() for w in words] != ["outer", "loop"]:
                raise InputError(f"{where}: expected 'outer loop', got {raw.strip()[:40]!r}")
            state, vertex = "vertex", []
        elif state == "vertex":
            if head == "vertex":
                xyz = _numbers(words[1:])
                if len(words) != 4 or xyz is None:
                    raise InputError(f"{where}: expected 'vertex x y z' with three numbers, got "
                                     f"{raw.strip()[:60]!r}")
                vertex.extend(xyz)
                if len(vertex) == 9:
                    state = "endloop"
            else:
                raise InputError(f"{where}: expected 'vertex x y z' ({len(vertex) // 3} of 3 vertices read), "
                                 f"got {raw.strip()[:40]!r}")
        elif state == "endloop":
            if head != "endloop":
                raise InputError(f"{where}: expected 'endloop' after three vertices, got {raw.strip()[:40]!r}")
            state = "endfacet"
        elif state == "endfacet":
            if head != "endfacet":
                raise InputError(f"{where}: expected 'endfacet', got {raw.strip()[:40]!r}")
            tri.append(vertex)
            state = "facet"
    if state != "solid":
        raise InputError(f"{p} line {last}: the file ends inside a solid (no 'endsolid' after it): "
                         f"a truncated ASCII STL")
    return np.asarray(tri, np.float64).reshape(-1, 3, 3)


def _numbers(words: list[str]) -> list[float] | None:
    """The words as floats (non-finite values are refused later, naming the facet), or None."""
    try:
        return [float(w) for w in words]
    except ValueError:
        return None


def _other_format(data: bytes) -> str | None:
    """A few formats people hand over instead of STL, by their first bytes."""
    head = data[:512]
    if head.startswith(b"PK\x03\x04"):
        return "a ZIP archive (3MF, AMF or zipped files)"
    if head.startswith(b"glTF"):
        return "a binary glTF (GLB) file"
    if head.lstrip().startswith(b"ply"):
        return "a PLY mesh"
    if head.lstrip()[:3] in (b"OFF", b"COF") or head.lstrip()[:4] == b"NOFF":
        return "an OFF mesh"
    if head.lstrip().startswith(b"<?xml") or head.lstrip().startswith(b"<"):
        return "an XML file (AMF, 3MF model or X3D)"
    if head.lstrip().startswith(b"{"):
        return "a JSON file (glTF or a job?)"
    try:
        text = head.decode("ascii")
    except UnicodeDecodeError:
        return None
    first = [ln.split()[0] for ln in text.splitlines() if ln.split() and not ln.lstrip().startswith("#")]
    if first and set(first[:20]) <= {"v", "vn", "vt", "f", "o", "g", "s", "mtllib", "usemtl", "l", "vp"}:
        return "a Wavefront OBJ mesh"
    if first and first[0][:1].upper() in ("G", "M", ";", "N"):
        return "G-code (name it .gcode)"
    if len(data) < HEADER_BYTES and b"\0" not in data:
        return "a text file that is not ASCII STL (no 'solid' at the start)"
    return None
