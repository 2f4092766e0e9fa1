"""A one-line progress bar on stderr for long plans (only on big inputs, never in a pipe's data)."""

from __future__ import annotations

import sys
import time

MIN_POINTS = 100_000


class Progress:
    def __init__(self, total_points: int, stream=None, label: str = "planning", min_interval_s: float = 0.2):
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = total_points >= MIN_POINTS
        self.label = label
        self.min_interval_s = min_interval_s
        self._last = 0.0
        self._t0 = time.monotonic()

    def __call__(self, done: int, total: int, layer: int, layers: int) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if now - self._last < self.min_interval_s and layer < layers:
            return
        self._last = now
        frac = done / total if total else 1.0
        bar = "#" * int(30 * frac)
        rate = done / max(now - self._t0, 1e-9)
        self.stream.write(f"\r{self.label} [{bar:<30}] {100 * frac:5.1f}%  layer {layer}/{layers}  "
                          f"{done}/{total} points  {rate:,.0f} points/s")
        if layer >= layers:
            self.stream.write("\n")
        self.stream.flush()
