"""Command-line value types shared by the bench scripts."""

from __future__ import annotations

import argparse


def seeds(text: str) -> list[int]:
    """A seed list as ``1-8``, ``1,3,5`` or ``1-3,7`` (argparse type: a bad word is one error line, exit 2)."""
    out: list[int] = []
    for word in text.split(","):
        lo, sep, hi = word.strip().partition("-")
        try:
            a = int(lo)
            b = int(hi) if sep else a
        except ValueError:
            raise argparse.ArgumentTypeError(f"{word!r} is not a seed or a range like 1-8") from None
        if b < a:
            raise argparse.ArgumentTypeError(f"{word!r}: the range runs backwards")
        out.extend(range(a, b + 1))
    return out
