"""Cold and warm start of the first commands a user runs (issue 13 item 2).

Cold: a fresh numba cache (NUMBA_CACHE_DIR pointing at an empty directory), as on a new machine before
`pneuctl warm`; warm: the same cache afterwards. Each is the wall time of the whole process, start-up
included, median of --repeat runs (cold once per command: it warms the cache):

- `pneuctl plan sample:cuboid -o job.json`
- `pneuctl sim sample:circle --report r.json` (5 s of plant time)
- `pneud --hal sim --clock virtual` until it answers a ping (READY to systemd comes just before)

    .venv/bin/python bench/bench_first_run.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _timed(cmd, env) -> tuple[float, str]:
    t0 = time.perf_counter()
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=REPO, timeout=900)
    took = time.perf_counter() - t0
    if out.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({out.returncode}): {out.stderr[-2000:]}")
    return took, out.stderr


def _pneud_ready(env, tmp: Path) -> float:
    sys.path.insert(0, str(REPO))
    from pneu.daemon.client import Client, DaemonError

    run = tmp / f"run-{time.monotonic_ns()}"
    run.mkdir()
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "pneu.daemon.main", "--hal", "sim", "--clock", "virtual",
                             "--start", "home", "--runtime-dir", str(run), "--state-dir", str(run / "state")],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env, cwd=REPO)
    client = Client(f"ipc://{run}/cmd.sock", 1.0)
    try:
        while True:
            if proc.poll() is not None:
                raise SystemExit(f"pneud exited {proc.returncode}")
            try:
                client.call("ping", timeout_s=0.2)
                return time.perf_counter() - t0
            except DaemonError:
                time.sleep(0.02)
    finally:
        try:
            client.call("shutdown", timeout_s=2.0)
        except Exception:
            pass
        proc.wait(30)
        client.close()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="pneu-first-run-") as d:
        tmp = Path(d)
        rows = []
        commands = {
            "pneuctl plan sample:cuboid": [sys.executable, "-m", "pneu.cli.main", "plan", "sample:cuboid",
                                           "-o", str(tmp / "job.json")],
            "pneuctl sim sample:circle": [sys.executable, "-m", "pneu.cli.main", "sim", "sample:circle",
                                          "--report", str(tmp / "r.json")],
        }
        warm_cmd = [sys.executable, "-m", "pneu.cli.main", "warm", "--quiet"]
        for name, cmd in commands.items():
            env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp / f"cache-{len(rows)}"))
            cold, err = _timed(cmd, env)
            announced = "compiling for this CPU" in err
            warm = statistics.median(_timed(cmd, env)[0] for _ in range(args.repeat))
            # what a user meets after `make demo` / the installation: `pneuctl warm` ran, then the command
            env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp / f"cache-w{len(rows)}"))
            install_s = _timed(warm_cmd, env)[0]
            first = _timed(cmd, env)[0]
            rows.append((name, cold, install_s, first, warm, announced))
        env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp / "cache-pneud"))
        cold = _pneud_ready(env, tmp)
        warm = statistics.median(_pneud_ready(env, tmp) for _ in range(args.repeat))
        env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp / "cache-wpneud"))
        install_s = _timed(warm_cmd, env)[0]
        first = _pneud_ready(env, tmp)
        rows.append(("pneud --hal sim to READY", cold, install_s, first, warm, None))
    print("| command | cold s (no warm) | `pneuctl warm` s | first run after it s | warm s (median) | "
          "first / warm | cold run announced |")
    print("|---|---:|---:|---:|---:|---:|---|")
    for name, cold, install_s, first, warm, announced in rows:
        said = "- (logged)" if announced is None else ("yes" if announced else "NO")
        print(f"| {name} | {cold:.1f} | {install_s:.1f} | {first:.2f} | {warm:.2f} | {first / warm:.2f}x | {said} |")
    print(f"load average at the end: {os.getloadavg()[0]:.1f} ({os.cpu_count()} CPUs)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
