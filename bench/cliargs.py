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


def positive_int(text: str) -> int:
    """A count of at least 1 (argparse type: anything else is one error line, exit 2)."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"{n}: needs at least 1")
    return n
