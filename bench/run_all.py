#!/usr/bin/env python3
"""`make bench`: run every bench/bench_*.py in turn (each prints its own medians)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

here = Path(__file__).resolve().parent
only = sys.argv[1:]
rc = 0
for script in sorted(here.glob("bench_*.py")):
    if only and not any(o in script.name for o in only):
        continue
    print(f"== {script.name}", flush=True)
    rc |= subprocess.call([sys.executable, str(script)])
sys.exit(rc)
