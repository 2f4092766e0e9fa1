"""A real pneud on the simulated rig for the timing benchmarks (bench_daemon.py, bench_web.py): the
relaxed configuration they measure under, start-up, homing and shut-down."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from pneu import config  # noqa: E402
from pneu.daemon.client import Client, DaemonError  # noqa: E402

NOTE = ("daemon.watchdog_max_gap_s 5 s, limits.following_error_min_mm 30 mm (a timing run: a descheduled VM "
        "shows in the numbers instead of ending the run)")


def timing_config(tmp: Path, **daemon_keys) -> tuple[Path, dict]:
    """The default rig.yaml with the two limits a timing measurement must not trip on, written to tmp.

    A descheduled VM (seen here: SCHED_FIFO woken 40-120 ms late) must show up in the numbers, not end the
    run through the gap watchdog, and a stall of tens of ms with the valves open would end a print by a
    following-error trip (two 10-minute runs ended after 111 and 119 s that way); ``daemon_keys`` override
    further keys of the daemon section."""
    doc = yaml.safe_load(open(config.default_path()))
    doc["daemon"]["watchdog_max_gap_s"] = 5.0
    doc["limits"]["following_error_min_mm"] = 30.0
    doc["daemon"].update(daemon_keys)
    path = tmp / "rig.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path, doc


def start_pneud(tmp: Path, cfg_path: Path, *extra: str):
    """pneud --hal sim on cfg_path with its sockets and state in tmp; (process, log file, client)."""
    log = open(tmp / "pneud.log", "w")
    proc = subprocess.Popen([sys.executable, "-m", "pneu.daemon.main", "--hal", "sim", "--config", str(cfg_path),
                             "--runtime-dir", str(tmp), "--state-dir", str(tmp / "state"), *extra],
                            stdout=log, stderr=subprocess.STDOUT, cwd=REPO)
    return proc, log, Client(f"ipc://{tmp}/cmd.sock", 10.0)


def wait_homed(client: Client, tries: int = 900) -> None:
    """Wait for pneud to answer (its loop warms its kernels first), home, and wait for READY."""
    for _ in range(tries):
        try:
            client.call("ping", timeout_s=0.5)
            break
        except DaemonError:
            time.sleep(0.1)
    client.call("home")
    while True:
        st = client.call("status")
        if st["homed"] and st["state"] == "READY":
            return
        if st["state"] == "FAULT":
            raise SystemExit(f"homing failed: {st['fault']}")
        time.sleep(0.2)


def stop_pneud(client: Client, proc, log) -> None:
    """Ask pneud to shut down; kill it if it has not ended within 10 s."""
    try:
        client.call("shutdown", timeout_s=2)
    except DaemonError:
        pass
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        proc.kill()
    log.close()


def circles_job(name: str, layers: int, points_per_layer: int, radius_mm: float, z0_mm: float, dz_mm: float) -> dict:
    """A job of stacked circles, each layer's travel starting where the previous print ended."""
    out = []
    for k in range(layers):
        z = z0_mm + k * dz_mm
        a = np.linspace(0.0, 2 * np.pi, points_per_layer)
        pts = np.stack([radius_mm * np.cos(a), radius_mm * np.sin(a), np.full_like(a, z)], axis=1)
        travel = [[radius_mm, 0.0, z - dz_mm if k else z], [radius_mm, 0.0, z]] if k else None
        segs = []
        if travel:
            segs.append({"kind": "travel", "points": travel})
        segs.append({"kind": "print", "points": np.round(pts, 6).tolist()})
        out.append({"z": z, "segments": segs})
    for k in range(1, layers):  # chain: each layer's travel starts where the previous print ended
        out[k]["segments"][0]["points"][0] = out[k - 1]["segments"][-1]["points"][-1]
    return {"format": "pneu-job", "version": 1, "units": "mm", "name": name, "grid": None, "layers": out}
