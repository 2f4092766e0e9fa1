"""pneuctl commands that talk to pneud: print, status, home, pause, resume, abort, estop, reset, override,
jobs, monitor. The command endpoint follows pneu.daemon.endpoints (same default as pneud; --endpoint or
$PNEU_ENDPOINT overrides). A daemon that does not answer is one error line and exit code 2.

Exit codes of ``print``: 0 the job reached its end; 1 it was aborted, failed or faulted; 2 bad input or no
daemon; 130 interrupted by Ctrl-C (the job is aborted first: it decelerates and holds).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from pneu.cli.cmd_warm import planner_kernels
from pneu.cli.common import load_config
from pneu.errors import UserError


def KERNELS(args):  # noqa: N802  (pneu.cli.main reads it)
    if args.func is not run_print:
        return ()
    # print --sim: the embedded pneud loads the loop's kernels from the cache warmed here
    return planner_kernels(args.job) + (("loop",) if args.sim else ())

FINISHED = ("done", "aborted", "failed", "interrupted", "cancelled")


def _endpoint(args) -> str:
    from pneu.daemon.endpoints import endpoints
    return endpoints(load_config(args), getattr(args, "endpoint", None), None,
                     getattr(args, "runtime_dir", None))[0]


def _curve(args):
    """CURVE credentials from --key/--server-key (or $PNEU_CLIENT_KEY/$PNEU_SERVER_KEY), else None."""
    key = getattr(args, "key", None) or os.environ.get("PNEU_CLIENT_KEY")
    server = getattr(args, "server_key", None) or os.environ.get("PNEU_SERVER_KEY")
    if not key and not server:
        return None
    if not (key and server):
        raise UserError("CURVE access needs both --key (the client's .key_secret) and --server-key (server.key)")
    from pneu.daemon.auth import client_curve
    return client_curve(key, server)


def _client(args, timeout_s: float = 5.0):
    from pneu.daemon.client import Client
    return Client(_endpoint(args), timeout_s, curve=_curve(args))


def _common(p) -> None:
    p.add_argument("--endpoint", help="pneud command endpoint (default: the local ipc socket; also $PNEU_ENDPOINT)")
    p.add_argument("--runtime-dir", help="runtime directory of the default ipc sockets")
    p.add_argument("--key", help="remote access: this client's CURVE secret key file (pneuctl keys add-client)")
    p.add_argument("--server-key", help="remote access: the daemon's public key file (server.key)")


def register(sub) -> None:
    p = sub.add_parser("print", help="print a job on the rig through pneud (progress, waits, summary)")
    p.add_argument("job", help="job.json, or anything `pneuctl plan` takes (sample:NAME, STL, CSV, G-code)")
    p.add_argument("--sim", action="store_true", help="start an embedded pneud on the simulated rig for this print")
    p.add_argument("--fast", action="store_true", help="with --sim: virtual clock, as fast as the plant computes")
    p.add_argument("--sim-dir", metavar="DIR", help="with --sim: keep the embedded daemon's sockets, log, journal and "
                   "telemetry here (default: a new temporary directory)")
    p.add_argument("--speed-scale", type=float, default=None, help="scale every feed by this factor (0.05-1)")
    p.add_argument("--start-layer", type=int, default=None, help="begin at this layer (1-based)")
    p.add_argument("--no-wait", action="store_true", help="submit and return the job id")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _common(p)
    p.set_defaults(func=run_print)

    p = sub.add_parser("status", help="state, job progress, loop statistics of pneud")
    p.add_argument("--json", action="store_true", help="the full status object as JSON")
    _common(p)
    p.set_defaults(func=run_status)

    for name, help_ in (("home", "home the rig (find the encoder zeros), then park"),
                        ("pause", "decelerate along the path and hold"), ("resume", "continue a paused job"),
                        ("abort", "decelerate, stop extruding and hold; the job ends as aborted"),
                        ("estop", "emergency stop: valves centred at once, latched until reset"),
                        ("reset", "clear a latched FAULT or ESTOP (lands in SAFE)"),
                        ("enable", "SAFE -> READY (bumpless hold), if homed"),
                        ("disable", "centre the valves (SAFE)")):
        p = sub.add_parser(name, help=help_)
        if name == "home":
            p.add_argument("--no-wait", action="store_true", help="return at once instead of waiting for READY")
        _common(p)
        p.set_defaults(func=run_simple, daemon_cmd=name)

    p = sub.add_parser("override", help="speed override of the running job (0.05-1), ramped smoothly")
    p.add_argument("factor", type=float)
    _common(p)
    p.set_defaults(func=run_override)

    p = sub.add_parser("jobs", help="the job queue and history (journal); --resume an interrupted job")
    p.add_argument("--resume", type=int, metavar="ID", help="queue job ID again from its interrupted layer")
    p.add_argument("--layer", type=int, help="with --resume: start at this layer instead (1-based)")
    p.add_argument("--json", action="store_true")
    _common(p)
    p.set_defaults(func=run_jobs)

    p = sub.add_parser("monitor", help="live terminal view of pneud")
    p.add_argument("--count", type=int, default=0, help="stop after this many refreshes (0 = until Ctrl-C)")
    p.add_argument("--rate-hz", type=float, default=5.0)
    _common(p)
    p.set_defaults(func=run_monitor)


# ---------------------------------------------------------------------- helpers
def _fmt_s(s) -> str:
    if s is None:
        return "--:--"
    s = int(round(s))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"


def _job_bytes(ref: str, cfg) -> tuple[bytes, str]:
    """A job file is sent as it is (pneud validates it); anything else `pneuctl plan` takes (samples,
    STL, CSV, G-code) is planned here first and sent as a job."""
    path = Path(ref)
    if not ref.startswith("sample:") and path.suffix.lower() == ".json":
        try:
            return path.read_bytes(), path.stem
        except FileNotFoundError:
            raise UserError(f"{ref}: no such file") from None
        except OSError as exc:
            raise UserError(f"{ref}: cannot read: {exc.strerror}") from None
    from pneu import job as jobmod
    from pneu.planning.inputs import load_job
    job = load_job(ref, cfg)
    name = ref[len("sample:"):] if ref.startswith("sample:") else path.stem
    return jobmod.dumps(job).encode(), name


def _refuse_if_faulted(st: dict) -> None:
    if st["state"] in ("FAULT", "ESTOP"):
        msg = (st.get("fault") or {}).get("message") or st["state"]
        raise UserError(f"pneud is in {st['state']} ({msg}): check the rig, then `pneuctl reset`")


def _wait_homed(client, quiet: bool) -> dict:
    st = client.call("status")
    _refuse_if_faulted(st)
    if st["homed"]:
        return st
    if not quiet:
        print("homing (each axis in turn to its upper end stop)...", file=sys.stderr, flush=True)
    if st["state"] != "HOMING":
        client.call("home")
    while True:
        time.sleep(0.1)
        st = client.call("status")
        if st["homed"] and st["state"] in ("READY", "PRINTING"):
            return st
        if st["state"] in ("FAULT", "ESTOP", "SAFE") and not st["homed"]:
            if st["state"] == "SAFE" and st["homing"]["step"] < 0 and st.get("fault") is None:
                raise UserError("homing was cancelled")
            msg = (st.get("fault") or {}).get("message") or st["state"]
            raise UserError(f"homing failed: {msg}")


def _progress(st, rec, tty: bool, last: list) -> None:
    job = st.get("job") or {}
    pct = job.get("percent", rec.get("percent", 0.0)) or 0.0
    layer, layers = job.get("layer", rec.get("layer", 0)), job.get("layers", rec.get("layers", 0))
    eta = job.get("eta_s")
    state = st["state"]
    if tty:
        width = 30
        fill = int(width * pct / 100.0)
        line = (f"\r[{'#' * fill}{'.' * (width - fill)}] {pct:5.1f}%  layer {layer}/{layers}  "
                f"ETA {_fmt_s(eta)}  {state:<8}")
        sys.stderr.write(line)
        sys.stderr.flush()
    elif time.monotonic() - last[0] >= 5.0 or int(pct // 10) != last[1]:
        last[0], last[1] = time.monotonic(), int(pct // 10)
        print(f"{pct:5.1f}%  layer {layer}/{layers}  ETA {_fmt_s(eta)}  {state}", file=sys.stderr, flush=True)


def _summary(rec: dict) -> str:
    s = rec.get("summary") or {}
    lines = [f"job {rec['id']} ({rec['name']}): {rec['state']}" + (f" - {rec['message']}" if rec.get("message") else "")]
    if s:
        fe = s.get("following_error_max_mm", [0, 0, 0])
        rms = s.get("following_error_rms_mm", [0, 0, 0])
        pe = s.get("printing_error_max_mm", [0, 0, 0])
        lines.append(f"  layers {rec.get('start_layer', 1)}..{rec.get('layer')} of {rec.get('layers')}, "
                     f"{s.get('samples', 0)} samples, planned {s.get('planned_s', 0):.1f} s, wall {s.get('wall_s', 0):.1f} s")
        lines.append("  piston tracking error max A/B/C " + " / ".join(f"{v:.3f}" for v in fe) + " mm, rms "
                     + " / ".join(f"{v:.3f}" for v in rms) + " mm")
        lines.append("  while extruding max " + " / ".join(f"{v:.3f}" for v in pe) + " mm")
        m = s.get("plausibility_margins")
        if m:
            worst = sorted(m, key=m.get, reverse=True)[:2]
            lines.append("  plausibility: closest to a trip " + ", ".join(f"{k} {m[k]:.2f}" for k in worst)
                         + " of 1 (docs/security.md)")
        lines.append(f"  telemetry {rec.get('telemetry')} (drops {s.get('telemetry_drops', 0)})")
    return "\n".join(lines)


# ---------------------------------------------------------------------- print
class EmbeddedDaemon:
    """`pneuctl print --sim`: a private pneud on the simulated rig, stopped when the print ends."""

    def __init__(self, args, fast: bool):
        if getattr(args, "sim_dir", None):
            self.dir = Path(args.sim_dir).resolve()
            self.dir.mkdir(parents=True, exist_ok=True)
        else:
            self.dir = Path(tempfile.mkdtemp(prefix="pneu-sim-"))
        cmd = [sys.executable, "-m", "pneu.daemon.main", "--hal", "sim", "--clock", "virtual" if fast else "realtime",
               "--best-effort", "--runtime-dir", str(self.dir), "--state-dir", str(self.dir / "state")]
        if getattr(args, "config", None):
            cmd += ["--config", args.config]
        self.log = open(self.dir / "pneud.log", "w")
        self.proc = subprocess.Popen(cmd, stdout=self.log, stderr=subprocess.STDOUT)
        self.endpoint = f"ipc://{self.dir}/cmd.sock"

    def wait_ready(self, timeout_s: float = 60.0):
        from pneu.daemon.client import Client, DaemonError
        client = Client(self.endpoint, 1.0)
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            if self.proc.poll() is not None:
                raise UserError(f"the embedded pneud exited ({self.proc.returncode}); log: {self.dir / 'pneud.log'}")
            try:
                client.call("ping", timeout_s=0.5)
                return client
            except DaemonError:
                time.sleep(0.1)
        raise UserError(f"the embedded pneud did not start; log: {self.dir / 'pneud.log'}")

    def stop(self, client) -> None:
        try:
            client.call("shutdown", timeout_s=2.0)
        except UserError:
            pass
        try:
            self.proc.wait(10.0)
        except subprocess.TimeoutExpired:
            self.proc.terminate()
            self.proc.wait(5.0)
        self.log.close()


def run_print(args) -> int:
    cfg = load_config(args)
    data, name = _job_bytes(args.job, cfg)
    embedded = None
    if args.sim:
        embedded = EmbeddedDaemon(args, args.fast)
        client = embedded.wait_ready()
    else:
        client = _client(args)
    try:
        return _print(client, data, name, args)
    finally:
        if embedded is not None:
            embedded.stop(client)
        client.close()


def _print(client, data: bytes, name: str, args) -> int:
    quiet = args.quiet
    _refuse_if_faulted(client.call("status"))
    sub_args = {"name": name}
    if args.speed_scale is not None:
        sub_args["speed_scale"] = args.speed_scale
    if args.start_layer is not None:
        sub_args["start_layer"] = args.start_layer
    # submit first: pneud validates the whole job against the rig before it replies, and a job never starts
    # before the rig is homed, so a refused job leaves the rig where it was (homing is motion too)
    res = client.call("submit", sub_args, frames=[data], timeout_s=300.0)
    job_id = res["job_id"]
    if not quiet:
        print(f"job {job_id} accepted: {res['points']} points, {res['layers']} layers", file=sys.stderr, flush=True)
    try:
        _wait_homed(client, quiet)
    except (UserError, KeyboardInterrupt):
        # a job left waiting would start by itself at the next successful homing, when nobody expects it
        client.call("cancel", {"job_id": job_id})
        raise
    if args.no_wait:
        print(job_id)
        return 0
    tty = sys.stderr.isatty() and not quiet
    last = [0.0, -1]
    rec = {}
    try:
        while True:
            time.sleep(0.2)
            st = client.call("status")
            recs = {r["id"]: r for r in client.call("jobs")["jobs"]}
            rec = recs.get(job_id, {})
            if rec.get("state") in FINISHED:
                break
            if st["state"] in ("FAULT", "ESTOP") and rec.get("state") in ("validating", "preparing", "queued"):
                client.call("cancel", {"job_id": job_id})
                why = (st.get("fault") or {}).get("message") or st["state"]
                print(f"pneuctl: job {job_id} cancelled before it started: pneud is in {st['state']} ({why})",
                      file=sys.stderr)
                return 1
            if not quiet and rec.get("state") in ("running", "paused"):
                _progress(st, rec, tty, last)
    except KeyboardInterrupt:
        client.call("abort")
        print("\npneuctl: interrupted: job aborted (decelerating, holding)", file=sys.stderr)
        return 130
    if tty:
        sys.stderr.write("\n")
    print(_summary(rec))
    return 0 if rec.get("state") == "done" else 1


# ---------------------------------------------------------------------- small commands
def run_status(args) -> int:
    st = _client(args).call("status")
    if args.json:
        print(json.dumps(st, indent=2))
        return 0
    loop = st["loop"]
    lat, comp = loop["lateness_us"], loop["compute_us"]
    print(f"state {st['state']}  homed {'yes' if st['homed'] else 'no'}  override {st['override']:.2f}")
    if st.get("fault"):
        print(f"fault: {st['fault']['message']}")
    if st.get("job"):
        j = st["job"]
        print(f"job {j['id']} {j['name']}: {j['percent']:.1f}%  layer {j['layer']}/{j['layers']}  ETA {_fmt_s(j['eta_s'])}")
    print("pistons " + " ".join(f"{v:8.3f}" for v in st["pistons_mm"]) + " mm   valves "
          + " ".join(f"{v:5.2f}" for v in st["valves_v"]) + " V")
    print(f"loop {loop['clock']} {loop['period_s'] * 1e3:g} ms, ticks {loop['ticks']}, late {loop['late_ticks']}, "
          f"missed {loop['missed_ticks']}; lateness p50/p99/p99.9/max {lat['p50']}/{lat['p99']}/{lat['p99.9']}/"
          f"{lat['max']} us; compute p99 {comp['p99']} us")
    for w in st["rt"]["warnings"]:
        print(w)
    fe = st.get("following_error")
    if fe and fe["min_mm"] > 0.0:  # 0 until the loop process has published its monitor's value
        print(f"following-error watch {fe['min_mm']:.2f} mm at standstill + {fe['per_mm_s']:g} s x reference speed"
              + (" (auto: a held piston's breakaway lag, from the rig quantities)" if fe["derived"] else ""))
    print(f"endpoints command {st['endpoints']['command']} telemetry {st['endpoints']['telemetry']}")
    return 0


def run_simple(args) -> int:
    client = _client(args)
    res = client.call(args.daemon_cmd)
    if args.daemon_cmd == "home" and not getattr(args, "no_wait", False):
        _wait_homed(client, False)
        print("homed; moving to the park pose")
        return 0
    print(f"{args.daemon_cmd}: ok, state {res.get('state')}")
    return 0


def run_override(args) -> int:
    res = _client(args).call("override", {"factor": args.factor})
    print(f"override {args.factor:g}: ok, state {res.get('state')}")
    return 0


def run_jobs(args) -> int:
    client = _client(args)
    if args.resume is not None:
        a = {"job_id": args.resume}
        if args.layer is not None:
            a["layer"] = args.layer
        res = client.call("resume_job", a, timeout_s=300.0)
        print(f"job {args.resume} queued again as job {res['job_id']} from layer {res['start_layer']}")
        return 0
    jobs = client.call("jobs")["jobs"]
    if args.json:
        print(json.dumps(jobs, indent=2))
        return 0
    if not jobs:
        print("no jobs")
    for r in jobs:
        print(f"{r['id']:4d}  {r['state']:<11} {r['name'][:24]:<24} layer {r['layer']}/{r['layers']}  "
              f"{r['percent']:5.1f}%  {r['message']}")
        trip = r.get("trip")
        if trip:  # the last ~200 ms before the fault (docs/security.md, "Trip snapshot")
            print(f"      trip snapshot: {trip.get('ticks', '?')} ticks up to the fault, "
                  f"`pneuctl plot-run {trip.get('file')}` draws it")
    return 0


def run_monitor(args) -> int:
    client = _client(args)
    n = 0
    tty = sys.stdout.isatty()
    try:
        while True:
            st = client.call("status")
            out = []
            j = st.get("job")
            loop = st["loop"]
            out.append(f"pneud {st['endpoints']['command']}   state {st['state']}   homed {st['homed']}   "
                       f"override {st['override']:.2f}")
            if st.get("fault"):
                out.append(f"FAULT: {st['fault']['message']}")
            if j:
                out.append(f"job {j['id']} {j['name']}  {j['percent']:5.1f}%  layer {j['layer']}/{j['layers']}  "
                           f"ETA {_fmt_s(j['eta_s'])}")
            for i, ax in enumerate("ABC"):
                out.append(f"  {ax}: y {st['pistons_mm'][i]:8.3f}  ref {st['reference_mm'][i]:8.3f} mm   "
                           f"P1 {st['pressures_bar'][0][i]:5.2f}  P2 {st['pressures_bar'][1][i]:5.2f} bar   "
                           f"u {st['valves_v'][i]:5.2f} V")
            lat = loop["lateness_us"]
            out.append(f"loop ticks {loop['ticks']}  late {loop['late_ticks']}  lateness p99 {lat['p99']} us  "
                       f"max {lat['max']} us  compute p99 {loop['compute_us']['p99']} us")
            out += st["rt"]["warnings"]
            if tty:
                sys.stdout.write("\x1b[H\x1b[2J")
            print("\n".join(out), flush=True)
            n += 1
            if args.count and n >= args.count:
                return 0
            time.sleep(1.0 / args.rate_hz)
    except KeyboardInterrupt:
        return 0
