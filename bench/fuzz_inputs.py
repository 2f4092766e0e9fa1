#!/usr/bin/env python3
"""A bigger fuzz of `pneuctl plan`'s inputs than CI runs (tests/planning/test_fuzz_inputs.py: 3000 cases).

Mutated STL (binary, ASCII), points CSV and G-code files through the planning entry in-process; each must
exit 0 or 2 with one error line, within the time bound. Failing files are kept in --out for replay
(tests/planning/fuzzing.make_case(seeds, k, base_seed) rebuilds case k).

    .venv/bin/python bench/fuzz_inputs.py --count 50000 [--base-seed 13] [--out out/fuzz] [--time-bound 30]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "planning"))
import fuzzing  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=20000)
    ap.add_argument("--base-seed", type=int, default=13)
    ap.add_argument("--time-bound", type=float, default=30.0, help="seconds per file (default 30)")
    ap.add_argument("--out", default=str(ROOT / "out" / "fuzz"))
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    failures, counts, times = fuzzing.fuzz(out, args.count, args.time_bound, args.base_seed)
    wall = time.perf_counter() - t0
    print(f"{args.count} cases (base seed {args.base_seed}) in {wall:.1f} s: exit 0: {counts[0]}, exit 2: {counts[2]}, "
          f"failures: {len(failures)}; per file median {statistics.median(times) * 1e3:.1f} ms, "
          f"max {max(times) * 1e3:.0f} ms")
    for k, seed, mutation, path, why in failures[:50]:
        print(f"  case {k} ({seed}, {mutation}): {why} -> {path}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
