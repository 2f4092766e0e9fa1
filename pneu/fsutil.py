"""Files that a crash never leaves half-written."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Iterable


def atomic_write(path: str | os.PathLike, data: str | bytes | Iterable[str | bytes]) -> None:
    """Write ``data`` (or each piece of an iterable of pieces, so a large file needs no single string) to a
    temporary file beside ``path``, fsync it, then rename it over ``path``.

    A reader (or a restart after a crash) sees either the old file or the new one, never a mix: rename
    within one directory is atomic on POSIX file systems. If the rename happened and the directory
    fsync fails, the new file stays (it is complete) and the error propagates.
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=p.parent, prefix=p.name + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            for piece in ((data,) if isinstance(data, (str, bytes, bytearray, memoryview)) else data):
                fh.write(piece.encode() if isinstance(piece, str) else piece)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, p)
        dfd = os.open(p.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)  # the rename itself must reach the disk, or a power cut can undo it
        finally:
            os.close(dfd)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
