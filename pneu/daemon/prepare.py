"""Job preparation in its own process: parse, validate, build the trajectory, hand it over in shared memory.

Why a process and not a thread: parsing a 5 MB job holds the GIL for ~150 ms (issue 6), which would
stall the API process's socket for that long. Here the API process only writes the received bytes to
the state directory and sends the path; this process does everything slow and writes the prepared
path as an (n, len(TRAJ_FIELDS)) float64 array into a file in /dev/shm (tmpfs, i.e. shared memory),
which the API process maps read-only and streams into the loop's path ring. Results come back as small
messages on a pipe:

    ("valid", job_id, points, layers)            the job passed every check; it is stored in jobs/<id>.json
    ("invalid", job_id, message)                 refused; message names the layer / segment / point
    ("prepared", job_id, path, n, duration_s)    trajectory ready in shared memory at ``path``
    ("failed", job_id, message)                  valid job, but no trajectory could be built
"""

from __future__ import annotations

import os
import shutil
import signal
import tempfile
from pathlib import Path

import numpy as np

from pneu.rt.shm import TRAJ_FIELDS

NF = len(TRAJ_FIELDS)


def shm_dir() -> Path:
    d = Path("/dev/shm")
    return d if d.is_dir() and os.access(d, os.W_OK) else Path(tempfile.gettempdir())


class PreparedPath:
    """A prepared trajectory mapped from shared memory, with the attribute names of
    :class:`pneu.control.trajectory.Trajectory` that the path streamer reads."""

    def __init__(self, path: str, n: int, duration_s: float):
        self.file = path
        self.data = np.memmap(path, dtype=np.float64, mode="r", shape=(n, NF))
        self.n = n
        self.duration_s = duration_s
        self.q_mm = self.data[:, 0:3]
        self.qd_mm_s = self.data[:, 3:6]
        self.qdd_mm_s2 = self.data[:, 6:9]
        self.extrude = self.data[:, 9]
        self.layer = self.data[:, 10]
        self.segment = self.data[:, 11]

    def release(self) -> None:
        try:
            os.unlink(self.file)
        except FileNotFoundError:
            pass


def worker_main(conn, cfg, api_pid: int) -> None:
    """Entry point of the preparation process (forked by the API process before it opens sockets)."""
    from pneu import job as jobmod
    from pneu.control import trajectory
    from pneu.rt import linux
    from pneu.errors import UserError
    from pneu.kinematics import DeltaKinematics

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
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            return
        if task is None:
            return
        job_id, source, owned, dest, speed_scale, start_layer = task
        try:
            if isinstance(source, dict):
                job = jobmod.from_dict(source, f"job {job_id}", maxp)
            else:
                job = jobmod.load(source, maxp)
            jobmod.check_against_rig(job, kin, cfg.limits)
            if start_layer > len(job.layers):
                raise UserError(f"job {job_id}: start layer {start_layer} beyond its {len(job.layers)} layers")
            if isinstance(source, dict):
                jobmod.save(job, dest)
            elif owned:
                os.replace(source, dest)  # the received bytes become the stored job (same directory)
            elif str(source) != str(dest):
                shutil.copyfile(source, dest)  # a user's file (or a stored job being resumed): copy
            conn.send(("valid", job_id, job.point_count, len(job.layers)))
        except (UserError, ValueError, OSError) as exc:
            if owned and os.path.exists(source):
                os.unlink(source)
            conn.send(("invalid", job_id, str(exc)))
            continue
        except Exception as exc:
            conn.send(("invalid", job_id, f"internal error: {type(exc).__name__}: {exc}"))
            continue
        try:
            first = start_layer - 1
            part = jobmod.Job(job.name, job.layers[first:], job.cell_mm) if first else job
            traj = trajectory.build(part, cfg, kin, speed_scale=speed_scale)
            if abs(traj.period_s - period) > 1e-12:
                raise UserError(f"trajectory period {traj.period_s} s differs from the loop's {period} s")
            path = str(out_dir / f"pneu-path-{api_pid}-{job_id}.f64")
            arr = np.memmap(path, dtype=np.float64, mode="w+", shape=(traj.n, NF))
            arr[:, 0:3] = traj.q_mm
            arr[:, 3:6] = traj.qd_mm_s
            arr[:, 6:9] = traj.qdd_mm_s2
            arr[:, 9] = traj.extrude
            lay = np.asarray(traj.layer)
            arr[:, 10] = np.where(lay >= 0, lay + first, -1)  # job layer numbering, also for resumed runs
            arr[:, 11] = traj.segment
            arr.flush()
            del arr
            conn.send(("prepared", job_id, path, traj.n, traj.duration_s))
        except Exception as exc:
            msg = str(exc) if isinstance(exc, UserError) else f"{type(exc).__name__}: {exc}"
            conn.send(("failed", job_id, msg))
