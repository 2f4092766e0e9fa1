"""Reading a planner input file: one place that turns a missing, unreadable or directory path into the one
line a user gets (the format's own checks follow in each reader)."""

from __future__ import annotations

from pathlib import Path

from pneu.errors import InputError


def read_bytes(path: str | Path, kind: str) -> bytes:
    """The file's bytes, or an InputError naming the path and what is wrong (``kind``: "an STL", "a CSV")."""
    p = Path(path)
    if p.is_dir():
        raise InputError(f"{p}: a directory, not {kind} file")
    if not p.is_file():
        raise InputError(f"{p}: no such file")
    try:
        return p.read_bytes()
    except OSError as exc:
        raise InputError(f"{p}: cannot read: {exc.strerror or exc}") from None
