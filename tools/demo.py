#!/usr/bin/env python3
"""`make demo`: the main job, end to end, as data flows on the rig.

1. plan   sample:cuboid (thesis 6.1.3) -> job.json, and draw the plan (thesis Figs. 6.14-6.16)
2. print  job.json through pneud on the simulated rig (`pneuctl print --sim`): homing from an unknown
          encoder offset, the 1 kHz loop, progress and a summary; telemetry recorded
3. plots  of that run (thesis Figs. 6.70-6.73) from the telemetry file
4. report `pneuctl sim` headless: tracking errors against the thesis, with figures 6.44-6.47

Everything lands in --out (default out/demo). Any stage failing stops the demo with its exit code.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from pathlib import Path


def pneuctl(*args: str) -> None:
    print("\n$ pneuctl " + " ".join(args), flush=True)
    rc = subprocess.call([sys.executable, "-m", "pneu.cli.main", *args])
    if rc != 0:
        print(f"demo: `pneuctl {args[0]}` failed with exit code {rc}", file=sys.stderr)
        sys.exit(rc)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="out/demo")
    ap.add_argument("--sample", default="cuboid")
    ap.add_argument("--realtime", action="store_true", help="print in real time instead of the virtual clock")
    args = ap.parse_args()
    out = Path(args.out).resolve()
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    job = out / f"{args.sample}.json"
    rig = out / "rig"

    pneuctl("verify-kinematics", "sample:circle", "sample:sphere", f"sample:{args.sample}")
    pneuctl("plan", f"sample:{args.sample}", "-o", str(job))
    pneuctl("plot", str(job), "-o", str(out / "plan"))
    pneuctl("print", "--sim", *([] if args.realtime else ["--fast"]), "--sim-dir", str(rig), str(job))
    tel = sorted((rig / "state" / "telemetry").glob("*.tel"))
    if tel:
        pneuctl("plot-run", str(tel[-1]), "--out", str(out / "run-plots"))
    pneuctl("sim", str(job), "--report", str(out / "report.json"), "--plots", str(out / "sim-plots"))
    print(f"\ndemo: done. Job, plan figures, telemetry, run figures and the report are in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
