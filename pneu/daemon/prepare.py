"""Job preparation in its own process: parse, validate, then stream the path into a spool as it is built.

Why a process and not a thread: parsing and building a big job holds the GIL for seconds, which would
stall the API process's socket. Here the API process only writes the received bytes to the state directory
and sends the path; this process parses and validates the whole job up front (a refusal still comes before
any motion), then builds its path one group of moves at a time (pneu.control.trajectory.JobPath) into the
job's spool (pneu.daemon.spool), as far ahead as the spool has room: back-pressure, so a job of any length
costs the spool's memory. Several jobs stream at once (the one printing and those queued behind it), each
a piece at a time in turn, and a new task is answered between pieces. Results come back as small messages
on a pipe:

    ("valid", job_id, points, layers, estimate_s)  the job passed every check; it is stored in jobs/<id>.json
    ("invalid", job_id, message)                   refused; message names the layer / segment / point
    ("prepared", job_id, spool_path)               the path's first rows are in the spool: it can start
    ("complete", job_id, samples, duration_s)      every row is in the spool
    ("failed", job_id, message)                    valid job, but its path could not be built
"""

from __future__ import annotations

import os
import pickle
import shutil
import signal
import sys
import tempfile
import time
from pathlib import Path

from pneu.daemon import spool as spool_mod


def shm_dir() -> Path:
    d = Path("/dev/shm")
    return d if d.is_dir() and os.access(d, os.W_OK) else Path(tempfile.gettempdir())


SPOOL_ROWS = 1 << 16  # rows a job's spool holds ahead of the loop: 65 s of path (6.3 MB), with the path ring 130 s
_PIECE_ROWS = 1 << 14  # rows written per turn, so no job waits long behind another's group


def duration_estimate_s(job, cfg) -> float:
    """Path length over feed, summed over segments: the job's time before its path is built (a lower bound:
    acceleration, corners and stops add to it)."""
    lim = cfg.limits
    total = 0.0
    for layer in job.layers:
        for seg in layer.segments:
            if len(seg.points) > 1:
                feed = seg.feed_mm_s or (lim.print_speed_mm_s if seg.kind == "print" else lim.travel_speed_mm_s)
                total += seg.length_mm / min(feed, lim.max_speed_mm_s)
    return total


class _Stream:
    """One job's path being written into its spool."""

    def __init__(self, job_id, spool, pieces, layer_offset: int):
        self.job_id = job_id
        self.spool = spool
        self.pieces = pieces
        self.layer_offset = layer_offset
        self.cur = None
        self.pos = 0
        self.announced = False
        self.done = False

    def step(self, conn, period_s: float) -> bool:
        """Write what fits of the next rows; returns True when it did some work."""
        sp = self.spool
        room = sp.room()
        if room <= 0:
            return False
        if self.cur is None or self.pos >= self.cur.n:
            self.cur = next(self.pieces, None)  # builds the next group (the work this process is for)
            self.pos = 0
            if self.cur is None:
                sp.finish()
                self.done = True
                if not self.announced:
                    conn.send(("prepared", self.job_id, sp.path))
                conn.send(("complete", self.job_id, sp.written, sp.written * period_s))
                return True
            if abs(self.cur.period_s - period_s) > 1e-12:
                raise ValueError(f"trajectory period {self.cur.period_s} s differs from the loop's {period_s} s")
        m = min(room, self.cur.n - self.pos, _PIECE_ROWS)
        sp.write(self.cur, slice(self.pos, self.pos + m), self.layer_offset)
        self.pos += m
        if not self.announced:  # its first row is known (the approach can be planned): it can start
            self.announced = True
            conn.send(("prepared", self.job_id, sp.path))
        return True


def worker_main(conn, cfg, api_pid: int, spool_rows: int = SPOOL_ROWS) -> None:
    """Entry point of the preparation process (forked by the API process before it opens sockets)."""
    from pneu.kinematics import DeltaKinematics
    from pneu.rt import linux

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # the API process's SIGTERM handler was inherited through fork: restore the default so that the
    # parent-death signal really ends this process (its pipe never reports EOF: the fork inherited the
    # API end of it too)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    linux.set_parent_death_signal(signal.SIGTERM)
    if os.getppid() != api_pid:
        return
    try:
        os.nice(5)  # below the API process: answering requests comes first
    except OSError:
        pass
    kin = DeltaKinematics.from_config(cfg)
    maxp = cfg.limits.max_job_points
    period = cfg.control.period_s
    out_dir = shm_dir()
    streams: list[_Stream] = []
    while True:
        # block only when no stream has room to fill: back-pressure
        busy = any(st.spool.room() > 0 for st in streams)
        try:
            ready = conn.poll(0 if busy else 0.02)
            task = conn.recv() if ready else False
        except (EOFError, OSError):
            return
        if task is None:
            return
        if task is not False:
            st = _accept(task, conn, cfg, kin, maxp, out_dir, api_pid, spool_rows)
            if st is not None:
                streams.append(st)
        for st in list(streams):
            if st.spool.cancelled:  # the API is done with it (cancelled, aborted, finished)
                streams.remove(st)
                continue
            try:
                st.step(conn, period)
            except Exception as exc:
                from pneu.errors import UserError
                msg = str(exc) if isinstance(exc, UserError) else f"{type(exc).__name__}: {exc}"
                st.spool.finish(spool_mod.FAILED)
                conn.send(("failed", st.job_id, msg))
                streams.remove(st)
                continue
            if st.done:
                streams.remove(st)


def log(msg: str) -> None:
    print(f"pneud[prepare]: {msg}", file=sys.stderr, flush=True)


def load_isolated(path, max_points: int, tag: str):
    """The job file at ``path`` parsed and validated (pneu.job.load), a big one in a child process.

    A big file takes pneu.job's compiled parser, and loading compiled code costs a process the JIT
    compiler's runtime (~60 MB here, bench/bench_stream.py) for as long as it lives; this process lives as
    long as the daemon and parses once per job. The child also takes the file's bytes and the parse's
    temporaries with it when it ends: what stays here is the job (its points arrays, passed back by pickle
    through a file in the spool directory). A small file is parsed here, without compiled code."""
    from pneu import job as jobmod
    from pneu.errors import UserError

    try:
        small = os.path.getsize(path) < jobmod.FAST_MIN_BYTES
    except OSError:
        small = True  # pneu.job.load names the file and what is wrong with it
    if small:
        return jobmod.load(path, max_points)
    out = shm_dir() / f"pneu-parse-{os.getpid()}-{tag}.pkl"
    t0 = time.monotonic()
    pid = os.fork()
    if pid == 0:  # the child: parse, hand the result over, leave without the parent's exit handlers
        code = 1
        try:
            try:
                result = ("ok", jobmod.load(path, max_points))
            except UserError as exc:
                result = ("refused", str(exc))
            except Exception as exc:
                result = ("internal", f"{type(exc).__name__}: {exc}")
            with open(out, "wb") as f:
                pickle.dump(result, f, protocol=pickle.HIGHEST_PROTOCOL)
            code = 0
        finally:
            os._exit(code)
    _, status, usage = os.wait4(pid, 0)
    try:
        if not os.WIFEXITED(status) or os.WEXITSTATUS(status) != 0:
            how = f"signal {os.WTERMSIG(status)}" if os.WIFSIGNALED(status) else f"status {os.waitstatus_to_exitcode(status)}"
            raise RuntimeError(f"the parser process ended by {how}")
        with open(out, "rb") as f:
            kind, value = pickle.load(f)
    finally:
        out.unlink(missing_ok=True)
    if kind == "refused":
        raise UserError(value)
    if kind == "internal":
        raise RuntimeError(value)
    log(f"job {tag}: {value.point_count} points parsed in a child process in {time.monotonic() - t0:.2f} s "
        f"(its peak RSS {usage.ru_maxrss / 1024:.0f} MB, returned when it ended)")
    return value


def _accept(task, conn, cfg, kin, maxp, out_dir, api_pid, spool_rows: int):
    """Parse and validate one job; on success its stream, else None (the reply is sent either way)."""
    from pneu import job as jobmod
    from pneu.control import trajectory
    from pneu.errors import UserError

    job_id, source, owned, dest, speed_scale, start_layer = task
    try:
        if isinstance(source, dict):
            job = jobmod.from_dict(source, f"job {job_id}", maxp)
        else:
            job = load_isolated(source, maxp, f"{job_id}")
        if start_layer > len(job.layers):
            raise UserError(f"job {job_id}: start layer {start_layer} beyond its {len(job.layers)} layers")
        first = start_layer - 1
        part = jobmod.Job(job.name, job.layers[first:], job.cell_mm) if first else job
        path = trajectory.JobPath(part, cfg, kin, speed_scale=speed_scale)  # checks it against the rig
        if isinstance(source, dict):
            jobmod.save(job, dest)
        elif owned:
            os.replace(source, dest)  # the received bytes become the stored job (same directory)
        elif str(source) != str(dest):
            shutil.copyfile(source, dest)  # a user's file (or a stored job being resumed): copy
        conn.send(("valid", job_id, job.point_count, len(job.layers), duration_estimate_s(part, cfg)))
    except (UserError, ValueError, OSError) as exc:
        if owned and os.path.exists(source):
            os.unlink(source)
        conn.send(("invalid", job_id, str(exc)))
        return None
    except Exception as exc:
        conn.send(("invalid", job_id, f"internal error: {type(exc).__name__}: {exc}"))
        return None
    spool = spool_mod.Spool.create(str(out_dir / f"pneu-path-{api_pid}-{job_id}.f64"), spool_rows)
    return _Stream(job_id, spool, path.pieces(), first)
