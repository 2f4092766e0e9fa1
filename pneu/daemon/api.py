"""The API process of pneud: ZeroMQ command and telemetry sockets, job queue, preparation, journal.

It owns everything that may be slow (JSON, validation, trajectory building, files, sockets) and talks to
the loop process only through shared memory (:mod:`pneu.rt.shm`): commands through the mailbox,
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
from pneu.daemon import protocol
from pneu.rt import linux
from pneu.rt import shm
from pneu.daemon.endpoints import ipc_path
from pneu.daemon.jobrun import JobRunner, margins
from pneu.errors import UserError
from pneu.rt.shm import LoopGone
from pneu.rt.states import Cmd, Fault, Refusal, State, fault_text

# requests that are one mailbox command with no arguments, named as the command
MAILBOX_ONLY = (Cmd.ENABLE, Cmd.DISABLE, Cmd.PAUSE, Cmd.RESUME, Cmd.ABORT, Cmd.ESTOP, Cmd.RESET)

REFUSAL_TEXT = {
    Refusal.WRONG_STATE: ("wrong_state", "not allowed in state {state}"),
    Refusal.NOT_HOMED: ("not_homed", "the rig is not homed: run `pneuctl home`"),
    Refusal.BAD_ARGS: ("bad_args", "the loop refused the arguments"),
    Refusal.NOT_AT_START: ("wrong_state", "the rig is still moving"),
}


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


def _loop_entry(*args) -> None:
    """The loop process's entry, imported there and not here: the loop's modules (its compiled kernels, the
    backend's plant) would cost the API process the pages of the JIT compiler's LLVM, ~80 MB it never uses."""
    from pneu.daemon.loop_process import rt_main
    rt_main(*args)


class Daemon:
    log = staticmethod(log)

    def __init__(self, cfg, hal_name: str, hal_options: dict, virtual: bool, command_ep: str,
                 telemetry_ep: str, state_dir: Path, runtime_dir: Path, scheme: str = "best",
                 path_ring_samples: int = 1 << 16, keys_dir=None, config_path=None, spool_samples: int = 1 << 16,
                 hal_is_pci: bool = False):
        self.cfg = cfg
        self.hal_is_pci = bool(hal_is_pci)  # pneu.daemon.main.probe_backend: the API never imports the backend
        self.spool_samples = int(spool_samples)
        # the configuration as read: the HAL is made from it (a simulated rig draws its plant around these
        # nominal values; identified values are for the controller and the checks, never for the plant)
        self.rig_cfg = cfg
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
        from pneu.rt.program import MAX_PROGRAM_S
        # the identification program channel: one program of at most MAX_PROGRAM_S (10.6 MB at 1 kHz)
        self.sh = shm.Shared(ring_n, int(path_ring_samples), int(math.ceil(MAX_PROGRAM_S / self.period_s)) + 1)
        self.program_seq = 0
        self.jobs = JobRunner(self, state_dir)
        self._load_identified(Path(state_dir))
        self.handlers = self._handlers()
        self.tel_read = 0
        self.tel_drops = 0
        self.last_row = np.zeros(len(shm.TEL_FIELDS))
        self.stream = False
        self.stop = False
        self.proc = None
        self.kin = None
        self.requests = 0
        self.errors = 0

    def _load_identified(self, state_dir: Path) -> None:
        """identified.yaml (pneuctl identify, docs/identify.md): its values replace the config's nominal
        ones for the controller and the fault checks; a file that does not validate stops the start."""
        from pneu import identified
        self.identified_path = state_dir / identified.FILE_NAME
        self.identified = identified.load(self.identified_path) if self.identified_path.exists() else None
        self.null_offset_v = identified.null_offset_v(self.identified, self.cfg)
        self.dead_band = identified.dead_band(self.identified, self.cfg)
        self.identified_groups = {}
        if self.identified is None:
            log(f"no identification at {self.identified_path}: nominal rig values (run pneuctl identify)")
            return
        self.identified_groups = identified.decisions(self.identified, self.cfg)
        self.cfg = identified.apply(self.cfg, self.identified)
        meta = self.identified["meta"]
        log(f"identified values from {self.identified_path} (measured {meta['date']}, steps "
            f"{', '.join(meta['steps'])}) replace the nominal ones where trusted and verified:")
        for line in identified.summary(self.identified, self.rig_cfg if hasattr(self, "rig_cfg") else self.cfg):
            log("  " + line)
        if abs(meta["supply_bar_abs"] - self.cfg.pneumatics.supply_bar_abs) > 1.0:  # Festo's rule for a new run
            log(f"WARNING: identified at {meta['supply_bar_abs']:.2f} bar supply, configured "
                f"{self.cfg.pneumatics.supply_bar_abs:.2f} bar: run pneuctl identify again")

    # ------------------------------------------------------------------ start / stop
    def start(self) -> None:
        import multiprocessing as mp
        from pneu.kinematics import DeltaKinematics

        self.kin = DeltaKinematics.from_config(self.cfg)
        # fork before any socket or thread exists in this process (zmq contexts do not survive a fork)
        ctx = mp.get_context("fork")
        self.proc = ctx.Process(target=_loop_entry, name="pneud-loop",
                                args=(self.cfg, self.sh, self.hal_name, self.hal_options, self.virtual, os.getpid(),
                                      self.scheme, self.null_offset_v, self.dead_band, self.rig_cfg))
        self.proc.start()
        if self.cfg.daemon.rt_cpu >= 0 and not self.virtual:
            ok, msg = linux.avoid_cpu(self.cfg.daemon.rt_cpu)  # after the fork: the loop keeps its own affinity
            log(msg if ok else "WARNING: " + msg)
        # the loop process compiles its kernels before it runs (a cold cache: ~40 s on a 2-core VM, more
        # under load; pneuctl warm at install makes it a cache load); READY is reported only after it
        t_end = time.monotonic() + 600.0
        while self.sh.ctl[shm.CTL_RT_RUNNING] != 1:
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
        self.prep = ctx.Process(target=worker_main, name="pneud-prepare",
                                args=(child_conn, self.cfg, os.getpid(), self.spool_samples))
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
        linux.sd_notify("READY=1\nSTATUS=listening on " + self.command_ep)
        log(f"listening on {self.command_ep} (telemetry {self.telemetry_ep}), state dir {self.jobs.queue.dir}")

    def _check_not_running(self, path: Path) -> None:
        probe = self.zctx.socket(zmq.REQ)
        probe.setsockopt(zmq.LINGER, 0)
        probe.setsockopt(zmq.RCVTIMEO, 300)
        probe.connect(f"ipc://{path}")
        try:
            probe.send(protocol.request("ping"))
            probe.recv()
            raise UserError(f"another pneud already answers on ipc://{path}")
        except zmq.Again:
            pass  # a stale socket file from a crashed daemon
        finally:
            probe.close()

    def close(self) -> None:
        self.jobs.interrupt()
        if getattr(self, "prep", None) is not None:
            try:
                self.prep_conn.send(None)
            except OSError:
                pass
            self.prep.join(2.0)
            if self.prep.is_alive():
                self.prep.terminate()
        if self.proc is not None:
            self.sh.ctl[shm.CTL_STOP] = 1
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
        linux.sd_notify("STOPPING=1")

    # ------------------------------------------------------------------ mailbox
    def send_cmd(self, cmd: Cmd, *args: float, timeout_s: float = 2.0) -> int:
        seq = shm.post_command(self.sh, cmd, *args)
        return shm.wait_command(self.sh, seq, timeout_s, alive=self.proc.is_alive)

    def state(self) -> State:
        return State(int(self.sh.status[shm.STATUS_SLOT["state"]]))

    # ------------------------------------------------------------------ serving
    def serve(self) -> int:
        poller = zmq.Poller()
        poller.register(self.cmd, zmq.POLLIN)
        next_status = time.monotonic()
        status_dt = 1.0 / self.cfg.daemon.status_rate_hz
        wd = linux.watchdog_interval_s()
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
                    # the envelope and request as bytes; data frames (a job's file, a program's table) as
                    # views of zmq's own buffer: a 45 MB job is then held once, not twice
                    self._handle([f.bytes for f in parts[:3]] + [f.buffer for f in parts[3:]], role)
            try:
                self.jobs.drain_worker()
                self.pump_telemetry()
                self.jobs.feed()
                self.jobs.supervise()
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
                tick = int(self.sh.status[shm.STATUS_SLOT["tick"]])
                if tick != last_tick:  # ping systemd only while the loop is really ticking
                    linux.sd_notify("WATCHDOG=1")
                    last_tick = tick
                next_wd = now + wd
        return rc

    def _emergency_safe(self) -> None:
        """The loop died: on the PCI cards (or their emulators) run the independent safe-state helper as
        well, on the same configuration (channel map, calibration) as this daemon."""
        exe = shutil.which("pneu-safe") or shutil.which("pneu-safe", path=str(Path(sys.executable).parent))
        if not self.hal_is_pci or exe is None:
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
                self.cmd.send_multipart([frames[0], b"", protocol.reply_error(None, "bad_envelope",
                                                                     "expected [empty delimiter, request]")])
            self.errors += 1
            return
        ident, body, extra = frames[0], frames[2], frames[3:]
        rid = None
        try:
            rid, cmd, args = protocol.parse_request(body)
            if not auth.allowed(role, cmd):
                raise protocol.RequestError(rid, "forbidden", f"{cmd}: observers may not {cmd}: this needs an operator key "
                                                       "(docs/security.md)")
            result = self._dispatch(ident, rid, cmd, args, extra)
            if result is None:  # reply deferred (submit)
                return
            frames = []
            if isinstance(result, tuple):  # (result, binary frames after the reply: program_record)
                result, frames = result
            reply = protocol.reply_ok(rid, _clean(result))
            self.cmd.send_multipart([ident, b"", reply] + frames)
            return
        except protocol.ProtocolError as exc:
            self.errors += 1
            # the request's id is echoed on every reply (docs/protocol.md): a client with many requests in
            # flight (pneu-web's DEALER) matches replies by it
            reply = protocol.reply_error(getattr(exc, "rid", rid), exc.code, exc.message)
        except LoopGone as exc:
            reply = protocol.reply_error(rid, "internal", str(exc))
        except Exception as exc:
            self._internal_error(exc)
            reply = protocol.reply_error(rid, "internal", f"{type(exc).__name__}: {exc}")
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
            raise protocol.ProtocolError(code, f"{cmd.name.lower()}: " + text.format(state=self.state().name))
        return {"state": self.state().name}

    # ------------------------------------------------------------------ command handlers
    # every request name -> its handler(ident, rid, args, extra); a handler returning None defers the reply
    def _handlers(self) -> dict:
        jobs = self.jobs
        table = {
            "ping": lambda i, r, a, x: {"pong": True, "pid": os.getpid()},
            "status": lambda i, r, a, x: self.status(),
            "jobs": lambda i, r, a, x: {"jobs": jobs.queue.listing()},
            "submit": lambda i, r, a, x: jobs.submit(i, r, a, x),
            "resume_job": lambda i, r, a, x: jobs.resume(i, r, a),
            "cancel": lambda i, r, a, x: jobs.cancel(a),
            "reorder": lambda i, r, a, x: jobs.reorder(a),
            "home": lambda i, r, a, x: self._home(),
            "override": lambda i, r, a, x: self._motion(Cmd.OVERRIDE, float(a["factor"])),
            "move": lambda i, r, a, x: self._move(a),
            "stream": lambda i, r, a, x: self._stream(a),
            "shutdown": lambda i, r, a, x: self._shutdown(),
            "program": lambda i, r, a, x: self._program(a, x),
            "program_status": lambda i, r, a, x: self._program_status(),
            "program_record": lambda i, r, a, x: self._program_record(),
            "controller_values": lambda i, r, a, x: self._controller_values(a),
        }
        for cmd in MAILBOX_ONLY:
            table[cmd.name.lower()] = lambda i, r, a, x, cmd=cmd: self._motion(cmd)
        return table

    def _dispatch(self, ident, rid, cmd: str, args: dict, extra: list[bytes]):
        handler = self.handlers.get(cmd)
        if handler is None:
            raise protocol.ProtocolError("unknown_command", cmd)
        return handler(ident, rid, args, extra)

    def _home(self) -> dict:
        if self.jobs.run is not None:
            raise protocol.ProtocolError("wrong_state", "home: a job is running")
        return self._motion(Cmd.HOME)

    def _move(self, args) -> dict:
        y = np.asarray(args["y_mm"], dtype=float)
        lim = self.cfg.limits
        if (y < lim.soft_min_y_mm).any() or (y > lim.soft_max_y_mm).any():
            raise protocol.ProtocolError("bad_args", f"move: y_mm must lie in [{lim.soft_min_y_mm:g}, "
                                              f"{lim.soft_max_y_mm:g}] mm")
        if not self.kin.reachable(self.kin.forward_pistons(y, check=False)):
            raise protocol.ProtocolError("bad_args", "move: the target pose is not reachable")
        return self._motion(Cmd.MOVE, *y)

    # ------------------------------------------------------------------ identification programs
    def _program(self, args, extra) -> dict:
        """Validate an identification program (pneu.rt.program.Program: duration, window inside the soft
        limits, reference speeds and valve commands within the limits; a ConfigError is bad_args naming the
        tick and axis), write it into the shared channel and start it in the loop (homed, READY, nothing
        moving, its first references where the loop holds). Valve-opening programs need the supply confirmed."""
        from pneu.errors import ConfigError
        from pneu.rt.program import Program, write_shared
        if self.jobs.run is not None:
            raise protocol.ProtocolError("wrong_state", "program: a job is running")
        if self._program_status()["active"]:
            raise protocol.ProtocolError("wrong_state", "program: another program is playing")
        if self.sh.status[shm.STATUS_SLOT["homed"]] != 1.0:
            raise protocol.ProtocolError("not_homed", "program: the rig is not homed: run `pneuctl home`")
        if self.state() is not State.READY:
            raise protocol.ProtocolError("wrong_state", f"program: needs READY (state {self.state().name}): "
                                                        "`pneuctl enable` after homing")
        if len(extra) != 1 or len(extra[0]) == 0 or len(extra[0]) % (9 * 8):
            raise protocol.ProtocolError("bad_args", "program: the table goes in frame 2 as float64, n rows of 9")
        if args["needs_supply"] and not args.get("supply_confirmed", False):
            raise protocol.ProtocolError("supply_not_confirmed", "program: it opens the valves: confirm the air "
                                                                 "supply is on (pneuctl identify --supply-on)")
        table = np.frombuffer(extra[0], dtype="<f8").reshape(-1, 9)
        if not np.isin(table[:, 3:6], (0.0, 1.0)).all():
            raise protocol.ProtocolError("bad_args", "program: the open-loop columns hold 0 or 1")
        try:
            prg = Program(self.cfg, args["name"], table[:, 0:3], table[:, 3:6] > 0.5, table[:, 6:9],
                          args["window_lo_mm"], args["window_hi_mm"], float(args["max_speed_mm_s"]),
                          stop_axis=int(args.get("stop_axis", -1)),
                          stop_travel_mm=float(args.get("stop_travel_mm", math.inf)),
                          needs_supply=bool(args["needs_supply"]),
                          release_slack_mm=float(args.get("release_slack_mm", math.inf)),
                          release_mm_per_n=float(args.get("release_mm_per_n", 0.0)))
            write_shared(prg, self.sh.prog, self.sh.prog_hdr)
        except ConfigError as exc:
            raise protocol.ProtocolError("bad_args", str(exc)) from None
        self.program_seq += 1
        res = self.send_cmd(Cmd.PROGRAM, float(self.program_seq))
        if res != Refusal.OK:
            code, text = REFUSAL_TEXT[Refusal(res)]
            if Refusal(res) is Refusal.NOT_AT_START:
                text = "its first references are not where the rig holds (move there first)"
            raise protocol.ProtocolError(code, "program: " + text.format(state=self.state().name))
        log(f"program {args['name']!r}: {prg.n} ticks ({prg.duration_s:.1f} s)")
        return {"seq": self.program_seq, "n": prg.n, "duration_s": round(prg.duration_s, 3)}

    def _program_status(self) -> dict:
        from pneu.rt.program import FAULTED, RESULT_NAMES, RUNNING
        s = self.sh.status_dict()
        seq, res = int(s["program_seq"]), int(s["program_result"])
        active = seq > 0 and seq == self.program_seq and res == RUNNING
        return {"seq": seq, "active": active, "k": int(s["program_k"]), "n": int(s["program_n"]),
                "result": RESULT_NAMES.get(res, str(res)) if seq else None,
                "fault": fault_text(s) if seq and res == FAULTED else None,
                "elapsed_s": round(s["elapsed_s"], 4), "state": State(int(s["state"])).name}

    def _program_record(self):
        """The last program's recording: the reply, then its rows (float64, k x REC_COLUMNS: t_s, q_mm x3,
        p_bar A1 A2 B1 B2 C1 C2... row-major per axis, u_v x3, released bits) as frame 2."""
        from pneu.rt.program import REC_COLUMNS
        st = self._program_status()
        if st["seq"] == 0:
            raise protocol.ProtocolError("wrong_state", "program_record: no program has played")
        if st["active"]:
            raise protocol.ProtocolError("wrong_state", "program_record: the program is still playing")
        rows = np.ascontiguousarray(self.sh.prog_rec[:st["k"]], dtype="<f8")
        return {**st, "rows": st["k"], "columns": REC_COLUMNS}, [rows.tobytes()]

    def _controller_values(self, args) -> dict:
        """Put the values of an identification (its sections as in identified.yaml, validated; absent: the
        config's nominal ones) into the running controller, between programs (the verification step). The
        values are the ones pneu.identified applies at start (trust, the verification's kept groups), on
        the configuration as read."""
        from pneu import identified
        from pneu.control.controller import Controller
        from pneu.errors import ConfigError
        ident = args.get("identified")
        if ident is not None:
            try:
                meta = {"format": identified.FORMAT, "date": "", "config": "", "config_sha256": "", "hal": "",
                        "supply_bar_abs": float(self.rig_cfg.pneumatics.supply_bar_abs), "steps": [],
                        "rig_time_s": 0.0}
                ident = identified.validate({**ident, "meta": meta}, "controller_values.identified")
            except ConfigError as exc:
                raise protocol.ProtocolError("bad_args", str(exc)) from None
        if self.scheme == "fallback":
            raise protocol.ProtocolError("wrong_state", "controller_values: the fallback controller has no model values")
        ctrl = Controller(identified.apply(self.rig_cfg, ident), self.kin, self.scheme)
        n_par, n_pn = ctrl.params.shape[0], ctrl.model.pneumatics.shape[0]
        v = self.sh.ctrl_vals
        v[:n_par] = ctrl.params
        v[n_par:n_par + n_pn] = ctrl.model.pneumatics
        v[n_par + n_pn:n_par + n_pn + 3] = identified.null_offset_v(ident, self.rig_cfg)
        v[n_par + n_pn + 3:n_par + n_pn + 6] = identified.dead_band(ident, self.rig_cfg)
        res = self.send_cmd(Cmd.CONTROLLER_VALUES, float(n_par), float(n_pn))
        if res != Refusal.OK:
            code, text = REFUSAL_TEXT[Refusal(res)]
            raise protocol.ProtocolError(code, "controller_values: " + text.format(state=self.state().name))
        groups = [g for g, d in identified.decisions(ident, self.rig_cfg).items() if d["use"]] if ident else []
        log(f"controller values: {'identified (' + ', '.join(groups) + ')' if groups else 'nominal'}")
        return {"groups": groups}

    def _stream(self, args) -> dict:
        self.stream = bool(args["on"])
        return {"stream": self.stream, "endpoint": self.telemetry_ep}

    def _shutdown(self) -> dict:
        self.stop = True
        return {"stopping": True}

    # ------------------------------------------------------------------ rings
    def pump_telemetry(self) -> None:
        sh = self.sh
        head = int(sh.ctl[shm.CTL_TEL_HEAD])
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
            hdr = json.dumps({"first_seq": int(rows[0, 0]), "n": len(rows), "fields": list(shm.TEL_FIELDS)}).encode()
            self.pub.send_multipart([b"samples", hdr, rows.astype("<f8").tobytes()])
        self.jobs.account(rows)

    def _newest_row(self) -> np.ndarray:
        sh = self.sh
        head = int(sh.ctl[shm.CTL_TEL_HEAD])
        if head == 0:
            return self.last_row
        row = sh.tel[(head - 1) % sh.ring_n].copy()
        return row if row[0] == head - 1 else self.last_row  # overwritten while copied: the pump's copy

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
        lat = shm.percentiles_us(sh.hist_late)
        comp = shm.percentiles_us(sh.hist_compute)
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
        run = self.jobs.run
        if run is not None:
            rec = run.rec
            remaining = run.remaining_s(s["traj_index"], self.period_s) / max(s["override"], 0.05)
            job = {"id": rec.id, "name": rec.name, "state": rec.state, "layer": rec.layer, "layers": rec.layers,
                   "segment": rec.segment, "percent": rec.percent, "eta_s": round(remaining, 1),
                   "start_layer": rec.start_layer}
            m = margins(sh)
            worst = max(m, key=m.get)
            job["plausibility_worst"] = {"check": worst, "margin": m[worst]}
        fault = None
        if s["fault_code"]:
            fault = {"code": Fault(int(s["fault_code"])).name.lower(),
                     "message": fault_text(s)}
        return {
            "state": st.name, "homed": s["homed"] == 1.0, "moving": s["moving"] == 1.0, "fault": fault,
            "override": s["override"], "rate": round(s["rate"], 4),
            "pistons_mm": row[9:12].round(4).tolist(), "reference_mm": row[3:6].round(4).tolist(),
            "pressures_bar": [row[12:15].round(3).tolist(), row[15:18].round(3).tolist()],
            "valves_v": row[18:21].round(3).tolist(), "extrude": bool(row[21] > 0.5),
            "job": job,
            "queue": {"waiting": self.jobs.waiting},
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
                   "loop_pid": int(sh.ctl[shm.CTL_RT_PID]), "api_pid": os.getpid(),
                   "spin_us": round(self.cfg.daemon.spin_s * 1e6, 1), "cpu": self.cfg.daemon.rt_cpu},
            "telemetry": {"drops": self.tel_drops, "stream": self.stream},
            "endpoints": {"command": self.command_ep, "telemetry": self.telemetry_ep},
            "protocol": protocol.VERSION,
            "following_error": {"min_mm": round(s["fe_min_mm"], 3),
                                "per_mm_s": self.cfg.limits.following_error_per_mm_s,
                                "derived": self.cfg.limits.following_error_min_mm == "auto"},
            "identified": {"path": str(self.identified_path), "loaded": self.identified is not None,
                           "date": self.identified["meta"]["date"] if self.identified else None,
                           "groups": {g: ("identified" if d["use"] else "nominal") + ": " + d["why"]
                                      for g, d in self.identified_groups.items()}},
        }


def install_signals(daemon: Daemon) -> None:
    def on_signal(signum, frame):
        daemon.stop = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
