"""The job lifecycle in the API process: submit -> validating -> preparing -> queued -> running/paused ->
done | aborted | failed (| cancelled, interrupted), pneu.daemon.jobs.JobState.

- ``submit`` / ``resume_job`` hand the job to the preparation process (pneu.daemon.prepare); the reply
  is deferred until it answers valid or invalid (:meth:`JobRunner.drain_worker`);
- a queued job whose path has its first rows in its spool (pneu.daemon.spool: the preparation process
  keeps building it ahead) starts once the rig is homed, READY and not moving (:meth:`JobRunner.supervise`):
  an approach, when needed, and the spool's rows are streamed into the path ring (pneu.rt.path) and the
  loop is told to start;
- the telemetry rows of the path go to the job's telemetry file and its statistics (:meth:`account`);
- the loop's end-of-path result (CTL_DONE_ID / CTL_DONE_RESULT) finishes the record with a summary.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from pneu.daemon import protocol
from pneu.daemon.jobs import RESUMABLE, WAITING, JobQueue, JobState
from pneu.daemon.spool import Spool
from pneu.daemon.telemetry import TelemetryWriter
from pneu.rt import shm, snapshot
from pneu.rt.path import Chain, PathStreamer, Pieces, approach
from pneu.rt.states import MARGIN_NAMES, Cmd, PathResult, Refusal, State, fault_text

MAX_WAITING = 16  # jobs validating, preparing or queued at once


def margins(sh: shm.Shared) -> dict:
    """Each plausibility check's worst statistic / threshold over the current path (>= 1 trips)."""
    s = sh.status
    return {name: round(float(s[shm.STATUS_SLOT["margin_" + name]]), 3) for name in MARGIN_NAMES}


class Run:
    """The job being executed: its path streamer, telemetry file and tracking statistics."""

    def __init__(self, rec, stream: PathStreamer, spool, writer: TelemetryWriter):
        self.rec = rec
        self.stream = stream
        self.spool = spool
        self.traj_id = stream.traj_id
        self.build_failed = ""  # the preparation process could not build the rest of the path
        self.writer = writer
        self.t_start = None
        self.err_max = np.zeros(3)
        self.err_sq = np.zeros(3)
        self.err_n = 0
        self.print_err_max = np.zeros(3)
        self.last_layer = -1
        self.last_segment = -1

    @property
    def total(self) -> int | None:
        """Samples in the path, once the preparation process has built it all (None before)."""
        return self.stream.total

    def remaining_s(self, index: float, period_s: float) -> float:
        """Path time left after sample ``index``: exact once the path is built, else from the estimate."""
        if self.total is not None:
            return max(0.0, (self.total - 1 - index) * period_s)
        return max(0.0, (self.rec.duration_s or 0.0) - index * period_s)


class JobRunner:
    """The queue of one daemon and the job it runs. ``daemon`` gives the shared memory (``sh``), the
    mailbox (``send_cmd``, ``state``), the preparation pipe (``prep_conn``), the command socket for
    deferred replies (``cmd``), ``cfg``, ``kin`` and ``log``."""

    def __init__(self, daemon, state_dir: Path):
        self.daemon = daemon
        self.queue = JobQueue(state_dir)
        self.prepared: dict[int, tuple] = {}
        self.pending: dict[int, tuple] = {}  # job id -> (record, client identity, request id) of a deferred reply
        self.run: Run | None = None
        self.traj_seq = 0

    @property
    def waiting(self) -> int:
        return sum(r.state in WAITING for r in self.queue.records)

    # ------------------------------------------------------------------ requests
    def submit(self, ident, rid, args, extra):
        sources = [k for k in ("path", "job") if k in args] + (["frame"] if extra else [])
        if len(sources) != 1:
            raise protocol.ProtocolError("bad_args", "submit: give exactly one of args.path, args.job or a "
                                                     "second frame")
        if self.waiting >= MAX_WAITING:
            raise protocol.ProtocolError("queue_full", f"submit: {MAX_WAITING} jobs are already waiting")
        name = args.get("name") or (Path(args["path"]).stem if "path" in args else "job")
        rec = self.queue.new(name)
        if "start_layer" in args:
            rec.start_layer = int(args["start_layer"])
        rec.speed_scale = float(args.get("speed_scale", 1.0))
        if extra:
            part = self.queue.job_file(rec.id).with_suffix(".part")
            part.write_bytes(extra[0])  # one write; parsing happens in the preparation process
            self._send_task(rec, str(part), True, ident, rid)
        else:
            self._send_task(rec, args["job"] if "job" in args else args["path"], False, ident, rid)
        return None

    def resume(self, ident, rid, args):
        old = self._record(args["job_id"])
        if old.state not in RESUMABLE:
            raise protocol.ProtocolError("wrong_state", f"job {old.id} is {old.state}; only interrupted, failed "
                                                        "or aborted jobs resume")
        layer = int(args.get("layer", max(old.layer, 1)))
        if layer > old.layers:
            raise protocol.ProtocolError("bad_args", f"resume_job: job {old.id} has {old.layers} layers")
        path = self.queue.job_file(old.id)
        if not path.exists():
            raise protocol.ProtocolError("not_found", f"job {old.id}: its stored job file is gone")
        rec = self.queue.new(old.name)
        rec.start_layer = layer
        rec.resumed_from = old.id
        rec.speed_scale = old.speed_scale
        self._send_task(rec, str(path), False, ident, rid)
        return None

    def cancel(self, args) -> dict:
        rec = self._record(args["job_id"])
        if rec.state not in WAITING:
            raise protocol.ProtocolError("wrong_state", f"job {rec.id} is {rec.state}; abort a running job "
                                                        "instead")
        self.queue.update(rec, state=JobState.CANCELLED, finished_utc=time.time())
        self._release_prepared(rec.id)
        return {"job_id": rec.id, "state": rec.state}

    def reorder(self, args) -> dict:
        """Move a waiting job to ``position`` among the waiting jobs (they start in that order)."""
        rec = self._record(args["job_id"])
        if rec.state not in WAITING:
            raise protocol.ProtocolError("wrong_state", f"job {rec.id} is {rec.state}; only waiting jobs move")
        return {"job_id": rec.id, "position": self.queue.move_waiting(rec, args["position"])}

    def _record(self, job_id):
        rec = self.queue.get(job_id)
        if rec is None:
            raise protocol.ProtocolError("not_found", f"no job {job_id}")
        return rec

    def _send_task(self, rec, source: str, owned: bool, ident, rid) -> None:
        self.pending[rec.id] = (rec, ident, rid)
        self.daemon.prep_conn.send((rec.id, source, owned, str(self.queue.job_file(rec.id)), rec.speed_scale,
                                    rec.start_layer))

    def _release_prepared(self, job_id: int) -> None:
        entry = self.prepared.pop(job_id, None)
        if entry:
            entry[0].release()

    # ------------------------------------------------------------------ preparation results
    def drain_worker(self) -> None:
        reply = self.daemon.cmd.send_multipart
        while self.daemon.prep_conn.poll(0):
            msg = self.daemon.prep_conn.recv()
            kind, job_id = msg[0], msg[1]
            rec, ident, rid = self.pending.get(job_id, (self.queue.get(job_id), None, None))
            if rec is None:
                continue
            if kind == "valid":
                self.pending.pop(job_id, None)
                self.queue.update(rec, state=JobState.PREPARING, points=msg[2], layers=msg[3],
                                  duration_s=round(msg[4], 1))
                reply([ident, b"", protocol.reply_ok(rid, {"job_id": rec.id, "state": rec.state,
                                                           "points": rec.points, "layers": rec.layers,
                                                           "start_layer": rec.start_layer})])
            elif kind == "invalid":
                self.pending.pop(job_id, None)
                self.queue.update(rec, state=JobState.FAILED, message=msg[2], finished_utc=time.time())
                reply([ident, b"", protocol.reply_error(rid, "job_invalid", msg[2])])
            elif kind == "prepared":
                sp = Spool.attach(msg[2])
                if rec.state == JobState.CANCELLED:
                    sp.release()
                    continue
                self.prepared[rec.id] = (sp,)
                self.queue.update(rec, state=JobState.QUEUED)
            elif kind == "complete":
                self.queue.update(rec, duration_s=round(msg[3], 3))
            elif kind == "failed":
                run = self.run
                if run is not None and run.rec is rec:  # its path ends early: stop where it is, in order
                    run.build_failed = msg[2]
                    self.daemon.send_cmd(Cmd.ABORT)
                    continue
                self._release_prepared(rec.id)
                self.queue.update(rec, state=JobState.FAILED, message=msg[2], finished_utc=time.time())

    # ------------------------------------------------------------------ running
    def supervise(self) -> None:
        """Finish the running job when the loop reports its path's end; start the next queued one when the
        rig is homed, READY and still."""
        if self.run is not None:
            self._follow_run()
            return
        rec = self.queue.next_queued()
        if rec is None or rec.id not in self.prepared:
            return
        status = self.daemon.sh.status
        if status[shm.STATUS_SLOT["homed"]] != 1.0:
            if rec.message != "waiting for homing":
                self.queue.update(rec, message="waiting for homing")
            return
        st = self.daemon.state()
        if st is State.SAFE:
            self.daemon.send_cmd(Cmd.ENABLE)
            return
        if st is not State.READY or status[shm.STATUS_SLOT["moving"]] == 1.0:
            return  # wait until the park (or any internal) move has ended
        try:
            self._start_run(rec)
        except Exception as exc:  # a bug or an unreachable approach must fail the job, not the daemon
            self.daemon.log(f"job {rec.id}: cannot start: {type(exc).__name__}: {exc}")
            if self.run is not None and self.run.rec is rec:
                self.run.writer.close()
                self.run = None
            self._release_prepared(rec.id)
            self.queue.update(rec, state=JobState.FAILED, message=f"cannot start: {exc}", finished_utc=time.time())

    def _follow_run(self) -> None:
        sh, run = self.daemon.sh, self.run
        st = self.daemon.state()
        if int(sh.ctl[shm.CTL_DONE_ID]) == run.traj_id:
            result = PathResult(int(sh.ctl[shm.CTL_DONE_RESULT]))
            where = f"at layer {run.rec.layer} of {run.rec.layers}"
            if result is PathResult.REACHED_END:
                self.finish("done", "")
            elif result is PathResult.ABORTED and run.build_failed:
                self.finish("failed", f"path build failed {where}: {run.build_failed}")
            elif result is PathResult.ABORTED:
                self.finish("aborted", f"aborted {where}")
            else:
                # the loop ends the path inside its trip, before it enters FAULT and writes the trip tick's
                # row: finish on a later poll, once both are there (the ring holds daemon.telemetry_ring_s)
                fault_row = int(sh.status[shm.STATUS_SLOT["fault_seq"]])
                if st not in (State.FAULT, State.ESTOP) or (
                        st is State.FAULT and int(sh.ctl[shm.CTL_TEL_HEAD]) <= fault_row):
                    return
                why = "emergency stop" if st is State.ESTOP else fault_text(sh.status_dict())
                trip = snapshot.take(sh, self.daemon.cfg) if st is State.FAULT else None
                self.finish("failed", f"{why} {where}", trip)
            return
        want = JobState.PAUSED if st is State.PAUSED else JobState.RUNNING
        if run.rec.state != want:
            self.queue.update(run.rec, state=want)

    def _start_run(self, rec) -> None:
        d = self.daemon
        (sp,) = self.prepared[rec.id]
        sp.hold = True  # nothing leaves the spool for good until the loop has accepted the start
        q_now = np.clip(d.sh.status[shm.STATUS_SLOT["hold_a"]:shm.STATUS_SLOT["hold_c"] + 1], 0.0, d.cfg.cylinders.stroke_mm)
        source = Chain([Pieces(approach(q_now, sp.first_q_mm(), d.cfg, d.kin)), sp])
        self.traj_seq += 1
        tel_path = self.queue.telemetry_file(rec.id)
        writer = TelemetryWriter(tel_path, d.period_s, {"id": rec.id, "name": rec.name,
                                                       "start_layer": rec.start_layer, "layers": rec.layers})
        # prepared layers already count from the job's first: no layer offset
        run = Run(rec, PathStreamer(d.sh, source, self.traj_seq), sp, writer)
        self.run = run
        self.feed(read_index=0)
        res = d.send_cmd(Cmd.START, float(run.traj_id))
        if res != Refusal.OK:
            writer.close()
            self.run = None
            sp.rewind()
            if res != Refusal.NOT_AT_START:  # still settling from a move: try again next pass
                self._release_prepared(rec.id)
                self.queue.update(rec, state=JobState.FAILED,
                                  message=f"the loop refused to start ({Refusal(res).name})")
            return
        sp.commit()
        run.t_start = time.monotonic()
        self.prepared.pop(rec.id, None)  # now owned by the run; released when it ends
        self.queue.update(rec, state=JobState.RUNNING, started_utc=time.time(), message="",
                          telemetry=str(tel_path), layer=rec.start_layer)
        d.log(f"job {rec.id} ({rec.name}) started: about {rec.duration_s or 0.0:.1f} s planned, streamed")

    def finish(self, state: str, message: str, trip: dict | None = None) -> None:
        """End the running job's record with ``state`` and its summary; its telemetry file is complete.
        ``trip``: the fault's snapshot (pneu.rt.snapshot), kept in the record and beside the telemetry."""
        run = self.run
        self.daemon.pump_telemetry()  # the rows up to the end (or the trip) into the file while run is set
        self.run = None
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
            "planned_s": round(run.stream.written * self.daemon.period_s, 3),  # streamed so far (all, if done)
            # each plausibility check's worst statistic / threshold over the path (>= 1 trips): how close
            # this print came to a false trip (docs/bring-up.md: check these on a rig's first prints)
            "plausibility_margins": margins(self.daemon.sh),
        }
        percent = 100.0 if state == JobState.DONE else rec.percent
        if trip is not None:
            self.queue.store_trip(rec, trip)
        self.queue.update(rec, state=JobState(state), message=message, finished_utc=time.time(),
                          summary=summary, percent=percent)
        run.spool.release()
        self.daemon.log(f"job {rec.id} {state}" + (f": {message}" if message else ""))

    def interrupt(self) -> None:
        """The daemon stops: the running job becomes interrupted (resumable), prepared paths are freed."""
        if self.run is not None:
            rec = self.run.rec
            self.finish("interrupted", f"interrupted at layer {rec.layer} of {rec.layers} (daemon stopped); "
                                       f"resume with: pneuctl jobs --resume {rec.id}")
        for entry in self.prepared.values():
            entry[0].release()
        self.prepared.clear()

    def feed(self, read_index: int | None = None) -> None:
        """Top up the path ring ahead of the loop's index (the index of the status block while on a path)."""
        run = self.run
        if run is None or run.stream.done:
            return
        if read_index is None:
            on_path = self.daemon.state() in (State.PRINTING, State.PAUSED)
            read_index = int(self.daemon.sh.status[shm.STATUS_SLOT["traj_index"]]) if on_path else 0
        run.stream.feed(read_index)

    def account(self, rows: np.ndarray) -> None:
        """Telemetry rows of the running job's path: into its file, its error statistics and progress."""
        run = self.run
        if run is None:
            return
        col = shm.TEL_COLUMN
        active = rows[rows[:, col["index"]] >= 0]
        if len(active) == 0:
            return
        run.writer.append(active)
        err = np.abs(active[:, col["q_ref_a"]:col["q_ref_c"] + 1] - active[:, col["y_a"]:col["y_c"] + 1])
        run.err_max = np.maximum(run.err_max, err.max(axis=0))
        run.err_sq += (err ** 2).sum(axis=0)
        run.err_n += len(err)
        printing = active[:, col["extrude"]] > 0.5
        if printing.any():
            run.print_err_max = np.maximum(run.print_err_max, err[printing].max(axis=0))
        last = active[-1]
        layer, seg = int(last[col["layer"]]), int(last[col["segment"]])
        rec = run.rec
        if run.total is not None:
            rec.percent = round(100.0 * last[col["index"]] / max(run.total - 1, 1), 2)
        elif rec.duration_s:
            rec.percent = round(min(99.0, 100.0 * last[col["index"]] * self.daemon.period_s / rec.duration_s), 2)
        if layer >= 0 and (layer != run.last_layer or seg != run.last_segment):
            run.last_layer, run.last_segment = layer, seg
            self.queue.update(rec, layer=layer + 1, segment=seg + 1)  # journal: progress is durable
