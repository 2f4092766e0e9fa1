#!/usr/bin/env python3
"""`make demo`: the main job, end to end, as data flows on the rig.

1. plan   sample:cuboid (thesis 6.1.3) -> job.json, and draw the plan (thesis Figs. 6.14-6.16)
2. print  job.json through pneud on the simulated rig (`pneuctl print --sim`): homing from an unknown
          encoder offset, the 1 kHz loop, progress and a summary; telemetry recorded
3. plots  of that run (thesis Figs. 6.70-6.73) from the telemetry file
4. report `pneuctl sim` headless: tracking errors against the thesis, with figures 6.44-6.47

Everything lands in --out (default out/demo). Any stage failing stops the demo with its exit code.
With --web (`make demo DEMO_ARGS=--web`), a pneud on the simulated rig in real time and the dashboard
(pneu-web, docs/web.md) are started afterwards, its URL printed, and the job printed there to watch;
Ctrl-C stops both.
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
    ap.add_argument("--web", action="store_true", help="then start pneud + the web dashboard, print its URL, print the "
                    "job there in real time (Ctrl-C stops)")
    ap.add_argument("--web-port", type=int, default=8780)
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
    if args.web:
        return web_demo(out, job, args.web_port)
    return 0


def web_demo(out: Path, job: Path, port: int) -> int:
    import time
    run = out / "web-rig"
    run.mkdir()
    procs = [subprocess.Popen([sys.executable, "-m", "pneu.daemon.main", "--hal", "sim", "--best-effort",
                               "--runtime-dir", str(run), "--state-dir", str(run / "state")],
                              stdout=open(run / "pneud.log", "w"), stderr=subprocess.STDOUT)]
    procs.append(subprocess.Popen([sys.executable, "-m", "pneu.web.main", "--runtime-dir", str(run), "--port", str(port)],
                                  stdout=open(run / "pneu-web.log", "w"), stderr=subprocess.STDOUT))
    try:
        from pneu.daemon.client import Client, DaemonError
        client = Client(f"ipc://{run}/cmd.sock", 1.0)
        for _ in range(120):
            try:
                client.call("ping", timeout_s=1.0)
                break
            except DaemonError:
                if procs[0].poll() is not None:
                    print(f"demo: pneud exited; see {run / 'pneud.log'}", file=sys.stderr)
                    return 1
        client.close()
        print(f"\ndemo: dashboard at http://127.0.0.1:{port}/ (pneud log {run / 'pneud.log'}); printing "
              f"{job.name} there in real time; Ctrl-C stops", flush=True)
        subprocess.call([sys.executable, "-m", "pneu.cli.main", "print", "--endpoint", f"ipc://{run}/cmd.sock", str(job)])
        print("demo: the job has ended; the dashboard stays up until Ctrl-C", flush=True)
        while all(p.poll() is None for p in procs):
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.send_signal(2)  # SIGINT: pneud centres the valves and stops; pneu-web closes its sockets
                try:
                    p.wait(15)
                except subprocess.TimeoutExpired:
                    p.kill()
    return 0


if __name__ == "__main__":
    sys.exit(main())
