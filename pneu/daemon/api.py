"""The API process of pneud: ZeroMQ command and telemetry sockets, job queue, preparation, journal.

It owns everything that may be slow (JSON, validation, trajectory building, files, sockets) and talks to
the loop process only through shared memory (:mod:`pneu.daemon.shm`): commands through the mailbox,
the prepared path streamed into the path ring ahead of the loop's index, and the loop's samples pulled
from the telemetry ring into the job's telemetry file. Job parsing, validation and trajectory building
run in a worker thread so the command socket keeps answering meanwhile; the reply to ``submit`` is
sent when validation ends (ROUTER sockets allow a late reply to one client while answering others).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import zmq

from pneu.daemon import auth
from pneu.daemon import protocol as P
from pneu.daemon import rt
from pneu.daemon import shm as S
from pneu.daemon.endpoints import ipc_path
from pneu.daemon.jobs import JobQueue
from pneu.daemon.states import MARGIN_NAMES, Cmd, Fault, Refusal, State, fault_message
from pneu.daemon.telemetry import TelemetryWriter
from pneu.errors import UserError

REFUSAL_TEXT = {
    Refusal.WRONG_STATE: ("wrong_state", "not allowed in state {state}"),
    Refusal.NOT_HOMED: ("not_homed", "the rig is not homed: run `pneuctl home`"),
    Refusal.BAD_ARGS: ("bad_args", "the loop refused the arguments"),
    Refusal.NOT_AT_START: ("wrong_state", "the rig is still moving"),
}
CHUNK = 8192  # path samples streamed per top-up


def log(msg: str) -> None:
    print(f"pneud: {msg}", file=sys.stderr, flush=True)


def _clean(o):
    """JSON-safe copy: NaN/inf -> None, numpy scalars -> Python."""
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    if isinstance(o, np.generic):
        o = o.item()
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o


class LoopGone(RuntimeError):
    pass


class Run:
    """The job being executed: its path pieces, telemetry file and tracking statistics."""

    def __init__(self, rec, pieces, traj_id, layer_offset, writer):
        self.rec = rec
        self.pieces = pieces
        self.offsets = np.cumsum([0] + [p.n for p in pieces])
        self.total = int(self.offsets[-1])
        self.traj_id = traj_id
        self.layer_offset = layer_offset
        self.writer = writer
        self.written = 0
        self.t_start = None
        self.err_max = np.zeros(3)
        self.err_sq = np.zeros(3)
        self.err_n = 0
        self.print_err_max = np.zeros(3)
        self.last_layer = -1
        self.last_segment = -1


class Daemon:
    def __init__(self, cfg, hal_name: str, hal_options: dict, virtual: bool, command_ep: str,
                 telemetry_ep: str, state_dir: Path, runtime_dir: Path, scheme: str = "best",
                 path_ring_samples: int = 1 << 16, keys_dir=None, config_path=None):
        self.cfg = cfg
        self.config_path = config_path
        # access rules first (docs/security.md): a public tcp endpoint without keys never gets bound
        self.curve = auth.check_endpoints([command_ep, telemetry_ep], keys_dir)
        self.access = auth.Access(keys_dir) if self.curve else None
        self.hal_name = hal_name
        self.hal_options = hal_options
        self.scheme = scheme
        self.virtual = virtual
        self.command_ep = command_ep
        self.telemetry_ep = telemetry_ep
        self.runtime_dir = Path(runtime_dir)
        self.period_s = cfg.control.period_s
        ring_n = int(round(cfg.daemon.telemetry_ring_s / self.period_s))
        self.sh = S.Shared(ring_n, int(path_ring_samples))
        self.queue = JobQueue(state_dir)
        self.prepared: dict[int, tuple] = {}
        self.run: Run | None = None
        self.traj_seq = 0
        self.tel_read = 0
        self.tel_drops = 0
        self.last_row = np.zeros(len(S.TEL_FIELDS))
        self.stream = False
        self.stop = False
        self.proc = None
        self.pending: dict[int, tuple] = {}
        self.validating = 0
        self.kin = None
        self.requests = 0
        self.errors = 0

    # ------------------------------------------------------------------ start / stop
    def start(self) -> None:
        import multiprocessing as mp
        from pneu.daemon.loop import rt_main
        from pneu.kinematics import DeltaKinematics

        self.kin = DeltaKinematics.from_config(self.cfg)
        # fork before any socket or thread exists in this process (zmq contexts do not survive a fork)
        ctx = mp.get_context("fork")
        self.proc = ctx.Process(target=rt_main, name="pneud-loop",
                                args=(self.cfg, self.sh, self.hal_name, self.hal_options, self.virtual, os.getpid(),
                                      self.scheme))
        self.proc.start()
        if self.cfg.daemon.rt_cpu >= 0 and not self.virtual:
            ok, msg = rt.avoid_cpu(self.cfg.daemon.rt_cpu)  # after the fork: the loop keeps its own affinity
            log(msg if ok else "WARNING: " + msg)
        # the loop process compiles its kernels before it runs (a cold cache: ~40 s on a 2-core VM, more
        # under load; pneuctl warm at install makes it a cache load); READY is reported only after it
        t_end = time.monotonic() + 600.0
        while self.sh.ctl[S.CTL_RT_RUNNING] != 1:
            if not self.proc.is_alive():
                raise UserError(f"the loop process failed to start (hal {self.hal_name!r}); see the log above")
            if time.monotonic() > t_end:
                raise UserError("the loop process did not start within 600 s")
            time.sleep(0.01)
        from pneu.daemon.prepare import shm_dir, worker_main
        for stale in shm_dir().glob("pneu-path-*-*.f64"):  # left by a daemon that was killed
            pid = stale.name.split("-")[2]
            if pid.isdigit() and not Path(f"/proc/{pid}").exists():
                stale.unlink(missing_ok=True)
        self.prep_conn, child_conn = ctx.Pipe(duplex=True)
        self.prep = ctx.Process(target=worker_main, name="pneud-prepare", args=(child_conn, self.cfg, os.getpid()))
        self.prep.start()
        child_conn.close()
        self.zctx = zmq.Context()
        if self.access is not None:
            self.access.start(self.zctx)  # the ZAP handler thread (after the forks: threads do not survive them)
        self.cmd = self.zctx.socket(zmq.ROUTER)
        self.cmd.setsockopt(zmq.MAXMSGSIZE, self.cfg.daemon.max_message_bytes)
        self.cmd.setsockopt(zmq.LINGER, 0)
        self.cmd.setsockopt(zmq.ROUTER_HANDOVER, 1)
        self.pub = self.zctx.socket(zmq.PUB)
        self.pub.setsockopt(zmq.LINGER, 0)
        self.pub.setsockopt(zmq.SNDHWM, 2000)
        for sock, ep in ((self.cmd, self.command_ep), (self.pub, self.telemetry_ep)):
            if self.access is not None and ep.startswith("tcp://"):
                self.access.make_server(sock)
            path = ipc_path(ep)
            if path is not None:
                path.parent.mkdir(parents=True, exist_ok=True, mode=0o770)
                if path.exists():
                    self._check_not_running(path)
                    path.unlink()
            try:
                sock.bind(ep)
            except zmq.ZMQError as exc:
                raise UserError(f"cannot listen on {ep}: {exc}") from None
            if path is not None:
                os.chmod(path, 0o660)  # owner and group (e.g. "pneu") only
        rt.sd_notify("READY=1\nSTATUS=listening on " + self.command_ep)
        log(f"listening on {self.command_ep} (telemetry {self.telemetry_ep}), state dir {self.queue.dir}")

    def _check_not_running(self, path: Path) -> None:
        probe = self.zctx.socket(zmq.REQ)
        probe.setsockopt(zmq.LINGER, 0)
        probe.setsockopt(zmq.RCVTIMEO, 300)
        probe.connect(f"ipc://{path}")
        try:
            probe.send(P.request("ping"))
            probe.recv()
            raise UserError(f"another pneud already answers on ipc://{path}")
        except zmq.Again:
            pass  # a stale socket file from a crashed daemon
        finally:
            probe.close()

    def close(self) -> None:
        if self.run is not None:
            rec = self.run.rec
            self._finish_run("interrupted", f"interrupted at layer {rec.layer} of {rec.layers} (daemon stopped); "
                                            f"resume with: pneuctl jobs --resume {rec.id}")
        for entry in self.prepared.values():
            entry[0].release()
        self.prepared.clear()
        if getattr(self, "prep", None) is not None:
            try:
                self.prep_conn.send(None)
            except OSError:
                pass
            self.prep.join(2.0)
            if self.prep.is_alive():
                self.prep.terminate()
        if self.proc is not None:
            self.sh.ctl[S.CTL_STOP] = 1
            self.proc.join(5.0)
            if self.proc.is_alive():
                self.proc.terminate()
                self.proc.join(2.0)
        for name in ("cmd", "pub"):
            sock = getattr(self, name, None)
            if sock is not None:
                sock.close()
        if self.access is not None:
            self.access.stop()
        if getattr(self, "zctx", None) is not None:
            self.zctx.term()
        for ep in (self.command_ep, self.telemetry_ep):
            path = ipc_path(ep)
            if path is not None and path.exists():
                path.unlink()
        rt.sd_notify("STOPPING=1")

    # ------------------------------------------------------------------ mailbox
    def send_cmd(self, cmd: Cmd, *args: float, timeout_s: float = 2.0) -> int:
        sh = self.sh
        for i, a in enumerate(args):
            sh.args[i] = a
        sh.ctl[S.CTL_CMD_CODE] = int(cmd)
        seq = int(sh.ctl[S.CTL_CMD_SEQ]) + 1
        sh.ctl[S.CTL_CMD_SEQ] = seq
        t_end = time.monotonic() + timeout_s
        while sh.ctl[S.CTL_CMD_ACK] != seq:
            if time.monotonic() > t_end or not self.proc.is_alive():
                raise LoopGone("the loop did not take the command")
            time.sleep(0.0001)
        return int(sh.ctl[S.CTL_CMD_RESULT])

    def state(self) -> State:
        return State(int(self.sh.status[S.S["state"]]))

    # ------------------------------------------------------------------ serving
    def serve(self) -> int:
        poller = zmq.Poller()
        poller.register(self.cmd, zmq.POLLIN)
        next_status = time.monotonic()
        status_dt = 1.0 / self.cfg.daemon.status_rate_hz
        wd = rt.watchdog_interval_s()
        next_wd = time.monotonic()
        last_tick = -1
        rc = 0
        while not self.stop:
            events = dict(poller.poll(2))
            if self.cmd in events:
                for _ in range(64):  # drain a burst, but keep servicing the rings
                    try:
                        parts = self.cmd.recv_multipart(zmq.NOBLOCK, copy=False)
                    except zmq.Again:
                        break
                    role = auth.OPERATOR
                    if self.access is not None:
                        try:
                            role = self.access.role(parts[0].get("User-Id"))
                        except zmq.ZMQError:  # no ZAP on this connection (ipc)
                            role = auth.OPERATOR
                    self._handle([f.bytes for f in parts], role)
            try:
                self._drain_worker()
                self._pump_telemetry()
                self._feed_path()
                self._supervise_jobs()
            except LoopGone:
                pass  # handled below by the liveness check
            except Exception as exc:  # keep answering; the loop's own safety does not depend on us
                self._internal_error(exc)
            now = time.monotonic()
            if now >= next_status:
                next_status = now + status_dt
                self.pub.send_multipart([b"status", json.dumps(_clean(self.status()), separators=(",", ":")).encode()])
            if not self.prep.is_alive():
                log("FATAL: the preparation process died")
                rc = 1
                break
            if not self.proc.is_alive():
                log("FATAL: the loop process died; outputs were made safe by its exit path")
                self._emergency_safe()
                rc = 1
                break
            if wd is not None and now >= next_wd:
                tick = int(self.sh.status[S.S["tick"]])
                if tick != last_tick:  # ping systemd only while the loop is really ticking
                    rt.sd_notify("WATCHDOG=1")
                    last_tick = tick
                next_wd = now + wd
        return rc

    def _emergency_safe(self) -> None:
        """The loop died: on the PCI cards (or their emulators) run the independent safe-state helper as
        well, on the same configuration (channel map, calibration) as this daemon."""
        from pneu.hal import backend_class
        from pneu.drivers.pcihal import PciHal
        try:
            pci = issubclass(backend_class(self.hal_name), PciHal)
        except Exception:
            pci = False
        exe = shutil.which("pneu-safe") or shutil.which("pneu-safe", path=str(Path(sys.executable).parent))
        if not pci or exe is None:
            return
        cmd = [exe] + (["--config", str(self.config_path)] if self.config_path else [])
        if "state_file" in self.hal_options:
            cmd += ["--emulator", str(self.hal_options["state_file"])]
        log("running " + " ".join(cmd))
        subprocess.call(cmd)

    def _handle(self, frames: list[bytes], role: str = auth.OPERATOR) -> None:
        self.requests += 1
        if len(frames) < 3 or frames[1] != b"":
            # a DEALER without the empty delimiter, or junk: answer on the same route if we can
            if len(frames) >= 2:
                self.cmd.send_multipart([frames[0], b"", P.reply_error(None, "bad_envelope",
                                                                     "expected [empty delimiter, request]")])
            self.errors += 1
            return
        ident, body, extra = frames[0], frames[2], frames[3:]
        rid = None
        try:
            rid, cmd, args = P.parse_request(body)
            if not auth.allowed(role, cmd):
                raise P.RequestError(rid, "forbidden", f"{cmd}: observers may not {cmd}: this needs an operator key "
                                                       "(docs/security.md)")
            result = self._dispatch(ident, rid, cmd, args, extra)
            if result is None:  # reply deferred (submit)
                return
            reply = P.reply_ok(rid, _clean(result))
        except P.ProtocolError as exc:
            self.errors += 1
            # the request's id is echoed on every reply (docs/protocol.md): a client with many requests in
            # flight (pneu-web's DEALER) matches replies by it
            reply = P.reply_error(getattr(exc, "rid", rid), exc.code, exc.message)
        except LoopGone as exc:
            reply = P.reply_error(rid, "internal", str(exc))
        except Exception as exc:
            self._internal_error(exc)
            reply = P.reply_error(rid, "internal", f"{type(exc).__name__}: {exc}")
        self.cmd.send_multipart([ident, b"", reply])

    def _internal_error(self, exc: Exception) -> None:
        import traceback
        self.errors += 1
        log(f"internal error: {type(exc).__name__}: {exc}")
        traceback.print_exc(file=sys.stderr)

    def _motion(self, cmd: Cmd, *args) -> dict:
        res = self.send_cmd(cmd, *args)
        if res != Refusal.OK:
            code, text = REFUSAL_TEXT[Refusal(res)]
            raise P.ProtocolError(code, f"{cmd.name.lower()}: " + text.format(state=self.state().name))
        return {"state": self.state().name}

    def _dispatch(self, ident, rid, cmd: str, args: dict, extra: list[bytes]):
        if cmd == "ping":
            return {"pong": True, "pid": os.getpid()}
        if cmd == "status":
            return self.status()
        if cmd == "jobs":
            return {"jobs": self.queue.listing()}
        if cmd == "submit":
            return self._submit(ident, rid, args, extra)
        if cmd == "resume_job":
            return self._resume_job(ident, rid, args)
        if cmd == "cancel":
            rec = self.queue.get(args["job_id"])
            if rec is None:
                raise P.ProtocolError("not_found", f"no job {args['job_id']}")
            if rec.state not in ("queued", "preparing", "validating"):
                raise P.ProtocolError("wrong_state", f"job {rec.id} is {rec.state}; abort a running job instead")
            self.queue.update(rec, state="cancelled", finished_utc=time.time())
            entry = self.prepared.pop(rec.id, None)
            if entry:
                entry[0].release()
            return {"job_id": rec.id, "state": rec.state}
        if cmd == "reorder":
            rec = self.queue.get(args["job_id"])
            if rec is None:
                raise P.ProtocolError("not_found", f"no job {args['job_id']}")
            if rec.state not in ("queued", "preparing", "validating"):
                raise P.ProtocolError("wrong_state", f"job {rec.id} is {rec.state}; only waiting jobs move")
            return {"job_id": rec.id, "position": self.queue.move_waiting(rec, args["position"])}
        if cmd == "home":
            if self.run is not None:
                raise P.ProtocolError("wrong_state", "home: a job is running")
            return self._motion(Cmd.HOME)
        if cmd == "enable":
            return self._motion(Cmd.ENABLE)
        if cmd == "disable":
            return self._motion(Cmd.DISABLE)
        if cmd == "pause":
            return self._motion(Cmd.PAUSE)
        if cmd == "resume":
            return self._motion(Cmd.RESUME)
        if cmd == "abort":
            return self._motion(Cmd.ABORT)
        if cmd == "estop":
            return self._motion(Cmd.ESTOP)
        if cmd == "reset":
            return self._motion(Cmd.RESET)
        if cmd == "override":
            return self._motion(Cmd.OVERRIDE, float(args["factor"]))
        if cmd == "move":
            y = np.asarray(args["y_mm"], dtype=float)
            lim = self.cfg.limits
            if (y < lim.soft_min_y_mm).any() or (y > lim.soft_max_y_mm).any():
                raise P.ProtocolError("bad_args", f"move: y_mm must lie in [{lim.soft_min_y_mm:g}, "
                                                  f"{lim.soft_max_y_mm:g}] mm")
            if not self.kin.reachable(self.kin.forward_pistons(y, check=False)):
                raise P.ProtocolError("bad_args", "move: the target pose is not reachable")
            return self._motion(Cmd.MOVE, *y)
        if cmd == "stream":
            self.stream = bool(args["on"])
            return {"stream": self.stream, "endpoint": self.telemetry_ep}
        if cmd == "shutdown":
            self.stop = True
            return {"stopping": True}
        raise P.ProtocolError("unknown_command", cmd)

    # ------------------------------------------------------------------ jobs
    def _submit(self, ident, rid, args, extra):
        sources = [k for k in ("path", "job") if k in args] + (["frame"] if extra else [])
        if len(sources) != 1:
            raise P.ProtocolError("bad_args", "submit: give exactly one of args.path, args.job or a second frame")
        if len(self.queue.records) and sum(r.state in ("validating", "preparing", "queued")
                                           for r in self.queue.records) >= 16:
            raise P.ProtocolError("queue_full", "submit: 16 jobs are already waiting")
        name = args.get("name") or (Path(args["path"]).stem if "path" in args else "job")
        rec = self.queue.new(name)
        if "start_layer" in args:
            rec.start_layer = int(args["start_layer"])
        rec.speed_scale = float(args.get("speed_scale", 1.0))
        dest = self.queue.job_file(rec.id)
        if extra:
            part = dest.with_suffix(".part")
            part.write_bytes(extra[0])  # one write; parsing happens in the preparation process
            task = (rec.id, str(part), True)
        elif "job" in args:
            task = (rec.id, args["job"], False)
        else:
            task = (rec.id, args["path"], False)
        self._send_task(rec, task, ident, rid)
        return None

    def _send_task(self, rec, task, ident, rid) -> None:
        self.validating += 1
        self.pending[rec.id] = (rec, ident, rid)
        job_id, source, owned = task
        self.prep_conn.send((job_id, source, owned, str(self.queue.job_file(rec.id)), rec.speed_scale,
                             rec.start_layer))

    def _resume_job(self, ident, rid, args):
        old = self.queue.get(args["job_id"])
        if old is None:
            raise P.ProtocolError("not_found", f"no job {args['job_id']}")
        if old.state not in ("interrupted", "failed", "aborted"):
            raise P.ProtocolError("wrong_state", f"job {old.id} is {old.state}; only interrupted, failed or "
                                                 "aborted jobs resume")
        layer = int(args.get("layer", max(old.layer, 1)))
        if layer > old.layers:
            raise P.ProtocolError("bad_args", f"resume_job: job {old.id} has {old.layers} layers")
        path = self.queue.job_file(old.id)
        if not path.exists():
            raise P.ProtocolError("not_found", f"job {old.id}: its stored job file is gone")
        rec = self.queue.new(old.name)
        rec.start_layer = layer
        rec.resumed_from = old.id
        rec.speed_scale = old.speed_scale
        self._send_task(rec, (rec.id, str(path), False), ident, rid)
        return None

    def _drain_worker(self) -> None:
        from pneu.daemon.prepare import PreparedPath

        while self.prep_conn.poll(0):
            msg = self.prep_conn.recv()
            kind, job_id = msg[0], msg[1]
            rec, ident, rid = self.pending.get(job_id, (self.queue.get(job_id), None, None))
            if rec is None:
                continue
            if kind == "valid":
                self.validating -= 1
                self.pending.pop(job_id, None)
                self.queue.update(rec, state="preparing", points=msg[2], layers=msg[3])
                self.cmd.send_multipart([ident, b"", P.reply_ok(rid, {"job_id": rec.id, "state": rec.state,
                                                                      "points": rec.points, "layers": rec.layers,
                                                                      "start_layer": rec.start_layer})])
            elif kind == "invalid":
                self.validating -= 1
                self.pending.pop(job_id, None)
                self.queue.update(rec, state="failed", message=msg[2], finished_utc=time.time())
                self.cmd.send_multipart([ident, b"", P.reply_error(rid, "job_invalid", msg[2])])
            elif kind == "prepared":
                path = PreparedPath(msg[2], msg[3], msg[4])
                if rec.state == "cancelled":
                    path.release()
                    continue
                self.prepared[rec.id] = (path,)
                self.queue.update(rec, state="queued", duration_s=path.duration_s)
            elif kind == "failed":
                self.queue.update(rec, state="failed", message=msg[2], finished_utc=time.time())

    def _supervise_jobs(self) -> None:
        sh = self.sh
        st = self.state()
        run = self.run
        if run is not None:
            if int(sh.ctl[S.CTL_DONE_ID]) == run.traj_id:
                result = int(sh.ctl[S.CTL_DONE_RESULT])
                if result == 1:
                    self._finish_run("done", "")
                elif result == 2:
                    self._finish_run("aborted", f"aborted at layer {run.rec.layer} of {run.rec.layers}")
                else:
                    s = sh.status
                    why = "emergency stop" if st is State.ESTOP else fault_message(
                        int(s[S.S["fault_code"]]), int(s[S.S["fault_axis"]]), s[S.S["fault_value"]], s[S.S["fault_limit"]])
                    self._finish_run("failed", f"{why} at layer {run.rec.layer} of {run.rec.layers}")
                return
            want = "paused" if st is State.PAUSED else "running"
            if run.rec.state != want:
                self.queue.update(run.rec, state=want)
            return
        rec = self.queue.next_queued()
        if rec is None or rec.id not in self.prepared:
            return
        homed = self.sh.status[S.S["homed"]] == 1.0
        if not homed:
            if rec.message != "waiting for homing":
                self.queue.update(rec, message="waiting for homing")
            return
        if st is State.SAFE:
            self.send_cmd(Cmd.ENABLE)
            return
        if st is not State.READY or self.sh.status[S.S["moving"]] == 1.0:
            return  # wait until the park (or any internal) move has ended
        try:
            self._start_run(rec)
        except Exception as exc:  # a bug or an unreachable approach must fail the job, not the daemon
            log(f"job {rec.id}: cannot start: {type(exc).__name__}: {exc}")
            if self.run is not None and self.run.rec is rec:
                self.run.writer.close()
                self.run = None
            entry = self.prepared.pop(rec.id, None)
            if entry:
                entry[0].release()
            self.queue.update(rec, state="failed", message=f"cannot start: {exc}", finished_utc=time.time())

    def _start_run(self, rec) -> None:
        from pneu.control import trajectory

        (traj,) = self.prepared[rec.id]
        q_now = np.clip(self.sh.status[S.S["hold_a"]:S.S["hold_c"] + 1], 0.0, self.cfg.cylinders.stroke_mm)
        if np.abs(q_now - traj.q_mm[0]).max() > 1e-3:
            pieces = [trajectory.move_to(q_now, traj.q_mm[0], self.cfg, self.kin), traj]
        else:
            pieces = [traj]
        self.traj_seq += 1
        tel_path = self.queue.telemetry_file(rec.id)
        writer = TelemetryWriter(tel_path, self.period_s, {"id": rec.id, "name": rec.name,
                                                          "start_layer": rec.start_layer, "layers": rec.layers})
        run = Run(rec, pieces, self.traj_seq, 0, writer)  # prepared layers already count from the job's first
        sh = self.sh
        sh.ctl[S.CTL_TRAJ_TOTAL] = run.total
        sh.ctl[S.CTL_TRAJ_WRITTEN] = 0
        sh.ctl[S.CTL_TRAJ_ID] = run.traj_id
        self.run = run
        self._feed_path(read_index=0)
        res = self.send_cmd(Cmd.START, float(run.traj_id))
        if res != Refusal.OK:
            writer.close()
            self.run = None
            if res != Refusal.NOT_AT_START:  # still settling from a move: try again next pass
                self.queue.update(rec, state="failed", message=f"the loop refused to start ({Refusal(res).name})")
            return
        run.t_start = time.monotonic()
        self.prepared.pop(rec.id, None)  # now owned by the run; released when it ends
        self.queue.update(rec, state="running", started_utc=time.time(), message="", telemetry=str(tel_path),
                          layer=rec.start_layer)
        log(f"job {rec.id} ({rec.name}) started: {run.total} samples, {run.total * self.period_s:.1f} s planned")

    def _finish_run(self, state: str, message: str) -> None:
        run = self.run
        self._pump_telemetry()  # the tail of the job into its file (while self.run still names it: issue 8
        self.run = None         # found the last ticks before a trip missing from the file)
        run.writer.close()
        rec = run.rec
        n = max(run.err_n, 1)
        summary = {
            "samples": run.writer.rows,
            "telemetry_drops": run.writer.drops,
            "following_error_max_mm": run.err_max.round(4).tolist(),
            "following_error_rms_mm": np.sqrt(run.err_sq / n).round(4).tolist(),
            "printing_error_max_mm": run.print_err_max.round(4).tolist(),
            "wall_s": round(time.monotonic() - (run.t_start or time.monotonic()), 3),
            "planned_s": round(run.total * self.period_s, 3),
            # each plausibility check's worst statistic / threshold over the path (>= 1 trips): how close
            # this print came to a false trip (docs/bring-up.md: check these on a rig's first prints)
            "plausibility_margins": self._margins(),
        }
        percent = 100.0 if state == "done" else rec.percent
        self.queue.update(rec, state=state, message=message, finished_utc=time.time(), summary=summary,
                          percent=percent)
        for piece in run.pieces:
            if hasattr(piece, "release"):
                piece.release()
        log(f"job {rec.id} {state}" + (f": {message}" if message else ""))

    # ------------------------------------------------------------------ rings
    def _feed_path(self, read_index: int | None = None) -> None:
        run = self.run
        if run is None or run.written >= run.total:
            return
        sh = self.sh
        n = sh.traj_n
        if read_index is None:
            read_index = int(sh.status[S.S["traj_index"]]) if self.state() in (State.PRINTING, State.PAUSED) else 0
        limit = min(run.total, read_index + n - 4)  # never overwrite the two samples the loop interpolates
        while run.written < limit:
            w = run.written
            m = min(limit - w, CHUNK, n - (w % n))  # stop at the ring's wrap
            k = int(np.searchsorted(run.offsets, w, side="right")) - 1
            piece = run.pieces[k]
            local = w - int(run.offsets[k])
            m = min(m, piece.n - local)
            dst = sh.traj[w % n: w % n + m]
            src = slice(local, local + m)
            S.write_path_rows(dst, piece, src, run.layer_offset)
            run.written = w + m
            sh.ctl[S.CTL_TRAJ_WRITTEN] = run.written  # publish after the rows are in place

    def _pump_telemetry(self) -> None:
        sh = self.sh
        head = int(sh.ctl[S.CTL_TEL_HEAD])
        start = self.tel_read
        if head <= start:
            return
        ring = sh.ring_n
        if head - start > ring:
            self.tel_drops += head - start - ring
            start = head - ring
        idx = np.arange(start, head) % ring
        rows = sh.tel[idx]  # a copy
        ok = rows[:, 0] == np.arange(start, head)  # rows overwritten while copying are dropped, not misfiled
        if not ok.all():
            self.tel_drops += int((~ok).sum())
            rows = rows[ok]
        self.tel_read = head
        if len(rows) == 0:
            return
        self.last_row[:] = rows[-1]
        if self.stream:
            hdr = json.dumps({"first_seq": int(rows[0, 0]), "n": len(rows), "fields": list(S.TEL_FIELDS)}).encode()
            self.pub.send_multipart([b"samples", hdr, rows.astype("<f8").tobytes()])
        run = self.run
        if run is None:
            return
        active = rows[rows[:, S.T["index"]] >= 0]
        if len(active) == 0:
            return
        run.writer.append(active)
        err = np.abs(active[:, 3:6] - active[:, 9:12])
        run.err_max = np.maximum(run.err_max, err.max(axis=0))
        run.err_sq += (err ** 2).sum(axis=0)
        run.err_n += len(err)
        pr = active[:, S.T["extrude"]] > 0.5
        if pr.any():
            run.print_err_max = np.maximum(run.print_err_max, err[pr].max(axis=0))
        last = active[-1]
        layer, seg = int(last[S.T["layer"]]), int(last[S.T["segment"]])
        rec = run.rec
        rec.percent = round(100.0 * last[S.T["index"]] / max(run.total - 1, 1), 2)
        if layer >= 0 and (layer != run.last_layer or seg != run.last_segment):
            run.last_layer, run.last_segment = layer, seg
            self.queue.update(rec, layer=layer + 1, segment=seg + 1)  # journal: progress is durable

    def _newest_row(self) -> np.ndarray:
        sh = self.sh
        head = int(sh.ctl[S.CTL_TEL_HEAD])
        if head == 0:
            return self.last_row
        row = sh.tel[(head - 1) % sh.ring_n].copy()
        return row if row[0] == head - 1 else self.last_row  # overwritten while copied: the pump's copy

    def _margins(self) -> dict:
        s = self.sh.status
        return {name: round(float(s[S.S["margin_" + name]]), 3) for name in MARGIN_NAMES}

    # ------------------------------------------------------------------ status
    def status(self) -> dict:
        sh = self.sh
        # the newest row straight from the ring, then the status block: the reply's reference/pistons are at
        # most the one tick the loop may be writing behind its state and "moving" flag (last_row, from the
        # pump, can be a whole poll of this loop older). Not the pump itself: it writes the job's file
        # (fsync at layer ends), which must not delay a reply
        row = self._newest_row()
        s = sh.status_dict()
        st = State(int(s["state"]))
        lat = S.percentiles_us(sh.hist_late)
        comp = S.percentiles_us(sh.hist_compute)
        warnings = []
        if not self.virtual:
            if s["rt_fifo"] != 1.0 and not self.cfg.daemon.rt_fifo:
                warnings.append("note: best effort (daemon.rt_fifo false): the loop does not ask for SCHED_FIFO")
            elif s["rt_fifo"] != 1.0:
                warnings.append("WARNING: the loop is NOT running with SCHED_FIFO: ticks may be late "
                                "(grant LimitRTPRIO / CAP_SYS_NICE)")
            if s["rt_mlock"] != 1.0:
                warnings.append("WARNING: the loop's memory is NOT locked (mlockall failed: raise LimitMEMLOCK)")
        job = None
        if self.run is not None:
            rec = self.run.rec
            remaining = max(0.0, (self.run.total - 1 - s["traj_index"]) * self.period_s / max(s["override"], 0.05))
            job = {"id": rec.id, "name": rec.name, "state": rec.state, "layer": rec.layer, "layers": rec.layers,
                   "segment": rec.segment, "percent": rec.percent, "eta_s": round(remaining, 1),
                   "start_layer": rec.start_layer}
            m = self._margins()
            worst = max(m, key=m.get)
            job["plausibility_worst"] = {"check": worst, "margin": m[worst]}
        fault = None
        if s["fault_code"]:
            fault = {"code": Fault(int(s["fault_code"])).name.lower(),
                     "message": fault_message(int(s["fault_code"]), int(s["fault_axis"]), s["fault_value"],
                                              s["fault_limit"])}
        return {
            "state": st.name, "homed": s["homed"] == 1.0, "moving": s["moving"] == 1.0, "fault": fault,
            "override": s["override"], "rate": round(s["rate"], 4),
            "pistons_mm": row[9:12].round(4).tolist(), "reference_mm": row[3:6].round(4).tolist(),
            "pressures_bar": [row[12:15].round(3).tolist(), row[15:18].round(3).tolist()],
            "valves_v": row[18:21].round(3).tolist(), "extrude": bool(row[21] > 0.5),
            "job": job,
            "queue": {"waiting": sum(r.state in ("validating", "preparing", "queued") for r in self.queue.records)},
            "homing": {"step": int(s["homing_step"]), "stroke_mm": [s["stroke_a"], s["stroke_b"], s["stroke_c"]]},
            "loop": {"period_s": s["period_s"], "clock": "virtual" if self.virtual else "realtime",
                     "ticks": int(s["tick"]), "elapsed_s": round(s["elapsed_s"], 3),
                     "late_ticks": int(s["late_ticks"]), "late_run_max": int(s["late_run_max"]),
                     "missed_ticks": int(s["missed_ticks"]),
                     "lateness_us": dict(lat, max=round(s["max_late_us"], 1)),
                     "compute_us": dict(comp, max=s["max_compute_us"]),
                     "max_gap_us": round(s["max_gap_us"], 1),
                     "faults": int(s["fault_count"]), "estops": int(s["estop_count"])},
            "rt": {"sched_fifo": s["rt_fifo"] == 1.0, "mlockall": s["rt_mlock"] == 1.0, "warnings": warnings,
                   "loop_pid": int(sh.ctl[S.CTL_RT_PID]), "api_pid": os.getpid(),
                   "spin_us": round(self.cfg.daemon.spin_s * 1e6, 1), "cpu": self.cfg.daemon.rt_cpu},
            "telemetry": {"drops": self.tel_drops, "stream": self.stream},
            "endpoints": {"command": self.command_ep, "telemetry": self.telemetry_ep},
            "protocol": P.VERSION,
        }


def install_signals(daemon: Daemon) -> None:
    def on_signal(signum, frame):
        daemon.stop = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
