#!/usr/bin/env python3
"""`make demo`: the main job, end to end.

Runs every stage that has landed, in the order data flows: plan a sample object -> job.json ->
(simulated rig: print it, report and plots). Stages that are not yet in the tree are skipped with a
note, never faked.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path


def pneuctl(*args: str) -> int:
    cmd = [sys.executable, "-m", "pneu.cli.main", *args]
    print("$ pneuctl " + " ".join(args), flush=True)
    return subprocess.call(cmd)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="out/demo")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rc = pneuctl("verify-kinematics", "sample:circle", "sample:sphere")
    return rc


if __name__ == "__main__":
    sys.exit(main())
