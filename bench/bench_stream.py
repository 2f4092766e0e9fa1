"""Streaming jobs (issue 18): a job at the configured maximum (2 M points) through a real pneud on the
simulated rig, side by side with the whole-job build in the same run.

    python bench/bench_stream.py [--points 2000000] [--print-s 60]

Measured:
1. validation (parse + structural checks + reach test) of the job file: the fast path (pneu.jobparse) and
   the full JSON parse it replaces, each in a fresh subprocess (time, peak RSS);
2. the whole-job build of the same job's first 50 k and 100 k points in fresh subprocesses (time, peak
   RSS), extrapolated to the whole job (time in proportion, memory along the two sizes' slope): what the
   daemon did before it streamed;
3. a real pneud (sim, real clock), homed and idle: the job submitted as one frame; time to the reply
   (validated), to the first motion (PRINTING: the loop plays the path), the API and preparation
   processes' RSS while it prints (--print-s), the preparation rate (spool rows per CPU second of the
   preparation process) against the 1,000 samples per second the loop plays;
4. the loop's tick lateness and compute from the telemetry: a small job printing alone before the big job and
   again after it (their spread is the machine's own), and the first --print-s seconds of the big job, while its
   path streams.

The synthetic job: layers of 4,900 points (70 x 70 rows, 1 mm apart), alternately a serpentine raster (few
long moves) and a zig-zag (a corner at every point, so as many moves as points), rounded as the planner
writes them. Timing of the rig's loop is relaxed as in bench_daemon.py (a descheduled VM must show in the
numbers, not end the run: bench/pneud_run.py).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from pneu import config  # noqa: E402
from pneu.daemon import telemetry  # noqa: E402
from pneud_run import start_pneud, stop_pneud, timing_config, wait_homed  # noqa: E402

PER_LAYER = 4900  # 70 x 70 cells


def layer_points(li: int, z: float) -> np.ndarray:
    """Even layers a serpentine raster (few long moves), odd layers the same rows as a zig-zag of half-cell
    teeth (a corner at every point: as many moves as points)."""
    side = int(np.sqrt(PER_LAYER))
    rows = []
    for r in range(side):
        x = np.arange(side) if r % 2 == 0 else np.arange(side)[::-1]
        y = np.full(side, float(r)) + (0.5 * (x % 2) if li % 2 else 0.0)
        rows.append(np.stack([x, y], 1))
    p = np.zeros((side * side, 3))
    p[:, :2] = np.concatenate(rows) - side / 2.0
    p[:, 2] = z
    return np.round(p, 9)


def job_doc(points: int, z0: float) -> dict:
    layers = []
    for li in range(max(1, points // PER_LAYER)):
        z = round(z0 + 0.3 * li, 9)
        layers.append({"z": z, "segments": [{"kind": "print", "points": layer_points(li, z).tolist()}]})
    return {"format": "pneu-job", "version": 1, "units": "mm", "name": "synthetic-stream", "layers": layers}


def child(code: str) -> dict:
    """Run ``code`` (which prints one JSON line) in a fresh interpreter; its result and peak RSS (MB)."""
    # VmHWM, not ru_maxrss: the latter keeps the forking parent's high-water mark across exec
    wrapper = code + "\nhwm = [int(x.split()[1]) for x in open('/proc/self/status') if x.startswith('VmHWM')][0]" \
                     "\nprint(json.dumps(dict(RESULT, hwm_mb=hwm / 1024)))\n"
    out = subprocess.run([sys.executable, "-c", wrapper], capture_output=True, text=True, cwd=REPO, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


PREAMBLE = """
import json, sys, time
sys.path.insert(0, {repo!r})
from pneu import config, job as jobmod
from pneu.kinematics import DeltaKinematics
cfg = config.default(); kin = DeltaKinematics.from_config(cfg)
"""


def validation(path: Path, fast: bool) -> dict:
    load = ("jobmod.load(p, cfg.limits.max_job_points)" if fast else
            "jobmod.from_dict(json.loads(open(p).read()), 'job', cfg.limits.max_job_points)")
    warm = "jobmod.warm_fast_path()" if fast else "pass"  # the compiled parser loaded, as in pneud
    code = PREAMBLE.format(repo=str(REPO)) + f"""
p = {str(path)!r}
{warm}
t0, c0 = time.perf_counter(), time.process_time()
job = {load}
t1 = time.perf_counter()
jobmod.check_against_rig(job, kin, cfg.limits)
t2, c2 = time.perf_counter(), time.process_time()
RESULT = dict(points=job.point_count, parse_s=t1 - t0, check_s=t2 - t1, cpu_s=c2 - c0)
"""
    return child(code)


def whole_build(path: Path, points: int) -> dict:
    code = PREAMBLE.format(repo=str(REPO)) + f"""
from pneu.control import trajectory
job = jobmod.load({str(path)!r})
keep, n = [], 0
for layer in job.layers:
    if n >= {points}:
        break
    keep.append(layer); n += sum(len(s.points) for s in layer.segments)
part = jobmod.Job(job.name, keep)
del job
t0 = time.perf_counter()
traj = trajectory.build(part, cfg, kin)
RESULT = dict(points=n, build_s=time.perf_counter() - t0, samples=traj.n)
"""
    return child(code)


def proc_status(pid: int) -> dict:
    """VmRSS, VmHWM and Pss (MB). The preparation process is a fork of the API process: RSS counts the
    libraries they share (numpy, numba, zmq; ~75 MB idle) in both, PSS splits them."""
    out = {}
    try:
        for line in open(f"/proc/{pid}/status"):
            if line.startswith(("VmRSS", "VmHWM")):
                k, v = line.split(":")
                out[k] = int(v.split()[0]) / 1024
        for line in open(f"/proc/{pid}/smaps_rollup"):
            if line.startswith("Pss:"):
                out["Pss"] = int(line.split()[1]) / 1024
    except OSError:
        pass
    return out


def cpu_s(pid: int) -> float:
    f = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


def children(pid: int) -> list[int]:
    try:
        return [int(x) for x in open(f"/proc/{pid}/task/{pid}/children").read().split()]
    except OSError:
        return []


def pct(x, qs=(50, 99, 99.9)):
    x = np.asarray(x, dtype=float)
    return " / ".join(f"{np.percentile(x, q):.0f}" for q in qs) + f" / max {x.max():.0f}" if x.size else "-"


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=int, default=2_000_000)
    ap.add_argument("--print-s", type=float, default=60.0, help="seconds of the big job's print measured")
    ap.add_argument("--clock", choices=("realtime", "virtual"), default="realtime",
                    help="virtual: the loop runs as fast as it can (no VM stall can trip it; the preparation "
                         "then has to keep up with a faster consumer; lateness is not measured)")
    args = ap.parse_args()
    if args.points < 120_000:
        ap.error("--points: at least 120000 (the whole-job build is measured on 50 k and 100 k of them)")
    cfg = config.load()
    tmp = Path(tempfile.mkdtemp(prefix="pneu-stream-"))
    doc = job_doc(args.points, cfg.bed.z_mm)
    job_path = tmp / "big.json"
    job_path.write_text(json.dumps(doc))
    n_points = sum(len(s["points"]) for layer in doc["layers"] for s in layer["segments"])
    del doc
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}; job {n_points} points, "
          f"{job_path.stat().st_size / 1e6:.1f} MB")

    fast = validation(job_path, True)
    slow = validation(job_path, False)
    for name, r in (("fast path", fast), ("full JSON parse", slow)):
        total = r["parse_s"] + r["check_s"]
        print(f"validation, {name}: parse {r['parse_s']:.2f} s + reach {r['check_s']:.2f} s = {total:.2f} s "
              f"({r['cpu_s']:.2f} s CPU), {r['points'] / total / 1e6:.2f} M points/s "
              f"({r['points'] / r['cpu_s'] / 1e6:.2f} per CPU second), peak RSS {r['hwm_mb']:.0f} MB")
    print(f"validation speed-up: {(slow['parse_s'] + slow['check_s']) / (fast['parse_s'] + fast['check_s']):.1f}x")

    builds = [whole_build(job_path, k) for k in (50_000, 100_000)]
    (a, b) = builds
    slope_mb = (b["hwm_mb"] - a["hwm_mb"]) / (b["points"] - a["points"])
    for r in builds:
        print(f"whole-job build, first {r['points']} points: {r['build_s']:.1f} s, {r['samples']} samples, "
              f"peak RSS {r['hwm_mb']:.0f} MB")
    est_s = b["build_s"] * n_points / b["points"]  # proportional: one timing on a shared machine is noisy
    est_mb = b["hwm_mb"] + slope_mb * (n_points - b["points"])
    est_samples = b["samples"] * n_points / b["points"]
    print(f"whole-job build of all {n_points} points (extrapolated): ~{est_s:.0f} s before the first "
          f"motion, ~{est_mb / 1024:.1f} GB, ~{est_samples / 1e6:.0f} M samples ({est_samples / 3.6e6:.1f} h)")

    cfg_path, _ = timing_config(tmp)
    proc, log, client = start_pneud(tmp, cfg_path, "--clock", args.clock)
    try:
        wait_homed(client, tries=3000)
        wait(client, lambda s: not s["moving"], 120)  # the park move
        loop_pid = client.call("status")["rt"]["loop_pid"]
        prep_pid = [p for p in children(proc.pid) if p != loop_pid][0]

        # a small job alone: the loop's numbers without a big job streaming
        small = {"format": "pneu-job", "version": 1, "units": "mm", "name": "small",
                 "layers": [{"z": cfg.bed.z_mm + 0.3 * k, "segments": [{"kind": "print", "points": np.round(
                     layer_points(0, cfg.bed.z_mm + 0.3 * k)[:600], 9).tolist()}]} for k in range(4)]}
        res = client.call("submit", {"name": "small"}, frames=[json.dumps(small).encode()], timeout_s=60)
        small_id = res["job_id"]
        wait(client, lambda s: job_state(client, small_id) in ("done", "failed", "aborted"), 600)

        data = job_path.read_bytes()
        base_api, base_prep = proc_status(proc.pid), proc_status(prep_pid)
        t0 = time.monotonic()
        res = client.call("submit", {"name": "big"}, frames=[data], timeout_s=600)
        t_valid = time.monotonic() - t0
        del data
        big_id = res["job_id"]
        st = wait(client, lambda s: s["state"] == "PRINTING", 120)  # the loop plays the path: it moves
        print(f"load average at first motion {os.getloadavg()[0]:.2f}")
        t_motion = time.monotonic() - t0
        cpu0, t_cpu0 = cpu_s(prep_pid), time.monotonic()
        spool = next(Path("/dev/shm").glob(f"pneu-path-{proc.pid}-{big_id}.f64"), None)
        head = np.memmap(spool, dtype=np.int64, mode="r", shape=(8,)) if spool else None
        w0 = int(head[0]) if head is not None else 0
        rss_api, rss_prep, pss = [], [], []
        t_end = time.monotonic() + args.print_s
        full_at = None
        while time.monotonic() < t_end:
            a, p = proc_status(proc.pid), proc_status(prep_pid)
            rss_api.append(a.get("VmRSS", 0))
            rss_prep.append(p.get("VmRSS", 0))
            pss.append(a.get("Pss", 0) + p.get("Pss", 0))
            if head is not None and full_at is None and int(head[0]) - int(head[2]) >= int(head[4]) - 1:
                full_at = (int(head[0]) - w0, cpu_s(prep_pid) - cpu0, time.monotonic() - t_cpu0)
            st = client.call("status")
            if st["state"] != "PRINTING":
                print(f"the big job stopped early: {st['state']} {st['fault']}")
                break
            time.sleep(0.5)
        hwm_api, hwm_prep = proc_status(proc.pid), proc_status(prep_pid)
        percent = st["job"]["percent"] if st.get("job") else 0.0
        if st["state"] == "PRINTING":
            client.call("abort")
        t_wait = time.monotonic() + 60
        while job_state(client, big_id) not in ("aborted", "failed", "done") and time.monotonic() < t_wait:
            time.sleep(0.1)
        print(f"pneud: submit -> validated reply {t_valid:.2f} s; -> first motion {t_motion:.2f} s "
              f"({t_motion - t_valid:.2f} s after acceptance)")
        print(f"pneud RSS while printing it {args.print_s:g} s: API {max(rss_api):.0f} MB (idle before "
              f"{base_api.get('VmRSS', 0):.0f}), preparation {max(rss_prep):.0f} MB (idle "
              f"{base_prep.get('VmRSS', 0):.0f}), sum {max(rss_api) + max(rss_prep):.0f} MB (PSS, shared pages "
              f"split: {max(pss):.0f} MB, idle {base_api.get('Pss', 0) + base_prep.get('Pss', 0):.0f}); peak (VmHWM, "
              f"validation included) API {hwm_api.get('VmHWM', 0):.0f} MB, preparation "
              f"{hwm_prep.get('VmHWM', 0):.0f} MB")
        parsed = [ln for ln in (tmp / "pneud.log").read_text().splitlines() if "parsed in a child process" in ln]
        if parsed:  # the big job's parse: its own process, ended before the printing (pneu.daemon.prepare)
            print(parsed[-1].replace("pneud[prepare]: ", "preparation: "))
        if full_at:
            rows, cpu, wall = full_at
            print(f"preparation: {rows} rows into the spool in {wall:.1f} s wall, {cpu:.2f} s CPU: "
                  f"{rows / max(cpu, 1e-3):.0f} samples per CPU second = {rows / max(cpu, 1e-3) / 1000:.0f}x the "
                  f"loop's 1,000/s (then back-pressure: the spool was full)")
        else:
            cpu = cpu_s(prep_pid) - cpu0
            print(f"preparation: spool not full within the window; {cpu:.2f} s CPU, {percent}% printed")
        if args.clock == "virtual":
            rec = job_record(client, big_id)
            tel = telemetry.read(rec["telemetry"])
            print(f"virtual clock: {len(tel['index'])} ticks of the big job played in {args.print_s:g} s wall "
                  f"({len(tel['index']) / args.print_s:.0f} samples/s consumed); job {rec['state']} "
                  f"{rec.get('message', '')}")
            return 0
        # the small job alone once more: the spread of two quiet windows is what "unchanged" is judged against
        res = client.call("submit", {"name": "small-after"}, frames=[json.dumps(small).encode()], timeout_s=60)
        after_id = res["job_id"]
        wait(client, lambda s: job_state(client, after_id) in ("done", "failed", "aborted"), 600)
        for name, jid in (("small job alone, before", small_id), ("big job streaming", big_id),
                          ("small job alone, after", after_id)):
            tel = telemetry.read(job_record(client, jid)["telemetry"])
            printing = tel["state"] == 3
            print(f"loop, {name}: {printing.sum()} ticks; lateness us p50/p99/p99.9 {pct(tel['late_us'][printing])}; "
                  f"compute us {pct(tel['compute_us'][printing])}")
        return 0
    finally:
        stop_pneud(client, proc, log)


def job_record(client, jid) -> dict:
    return {r["id"]: r for r in client.call("jobs")["jobs"]}[jid]


def job_state(client, jid) -> str:
    return job_record(client, jid)["state"]


def wait(client, pred, timeout_s: float) -> dict:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        st = client.call("status")
        if pred(st):
            return st
        if st["state"] in ("FAULT", "ESTOP"):
            raise SystemExit(f"pneud {st['state']}: {st['fault']}")
        time.sleep(0.05)
    raise SystemExit("timed out")


if __name__ == "__main__":
    sys.exit(main())
