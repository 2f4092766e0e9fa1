"""Headless runs: a job through the daemon's own loop (:class:`pneu.rt.loop.RtLoop`), in-process, in
virtual time, on a virtual-clock HAL (normally the simulated rig), and what they produce. `pneuctl sim`,
the controller tests and bench/bench_control.py use this, so what they measure is the code that drives
the rig.

What the daemon's processes do, done here in one process without sockets or forks:

1. the HAL comes up with its known encoder zero (a SimHal knows where y = 0 is), and the loop adopts it
   (:meth:`RtLoop.adopt_zero`: the end of homing, without homing), holding where the pistons are;
2. the path is a job's pieces from the measured start pose (pneu.control.trajectory.JobPath: approach +
   warm-up + the job group by group + final hold, each group built when the ring has room for it, as the
   daemon's preparation process builds them into its spool); a ready trajectory that starts elsewhere gets
   the API process's approach move in front (:func:`pneu.rt.path.with_approach`);
3. the pieces are streamed into the shared path ring by the API process's streamer
   (:class:`pneu.rt.path.PathStreamer`, between ticks), and the start command goes through the same
   mailbox (:func:`pneu.rt.shm.post_command`);
4. the loop is stepped (``RtLoop.step_virtual``: read -> mailbox -> path reference -> controller ->
   safety -> write -> telemetry) until the path ends (READY again) or the loop trips (FAULT).

Tick 0 is the loop holding at the start pose in READY (sample 0 of the path is that pose: the daemon's
start tick executes sample 1, the hold before it plays sample 0), ticks 1..n-1 execute samples 1..n-1 at
rate 1, so row k of the telemetry is sample k of ``RunResult.traj`` (the pieces played, concatenated). The telemetry rows have the keys of
:meth:`Telemetry.arrays` and are copied from the loop's and the controller's attributes
right after each tick (no control logic here). A trip ends the run: its tick is not recorded (the HAL
was made safe in it), the fault is returned as ``{"kind", "message", "t_s"}`` with the daemon's fault
name and text, and the trip snapshot (pneu.rt.snapshot: the last 200 ticks of the loop's telemetry ring,
the trip tick last) as ``RunResult.trip_snapshot``. ``following_error=False`` gives the loop's
SafetyMonitor an infinite following-error allowance (measurement runs of a scheme that cannot hold the
limit); every other check stays on.

- :class:`Telemetry`: preallocated per-tick records (``arrays()``: t_s, dt_s, extrude, saturated, q_ref_mm,
  qd_ref_mm_s, q_mm, v_est_mm_s, valve_v, dp_bar, dp_ref_bar), read by pneu.control.report and plots;
- :class:`RunResult`: the trajectory (row k of the telemetry is its sample k), the telemetry, the
  simulated rig's true platform position per tick, and the faults that ended the run.
"""

from __future__ import annotations

import math

import numpy as np

from pneu.rt import shm, snapshot
from pneu.control.trajectory import concatenate
from pneu.rt.path import PathStreamer, Pieces, with_approach
from pneu.rt.states import Cmd, Fault, Refusal, State, fault_text

TRAJ_ID = 1
TEL_RING_N = 256            # the loop's telemetry ring: rows are read from attributes, the ring just turns
PATH_RING_SAMPLES = 1 << 16  # as the daemon's default (pneu.daemon.api.Daemon path_ring_samples)


def virtual_hal(cfg, hal: str = "sim", profile: str = "nominal", seed: int = 0, noise_seed: int | None = None):
    """The HAL a headless run drives: the simulated rig (``hal="sim"``) or any third-party virtual-clock
    backend named ``module:Class`` (a plant model of its own, a recorded-data replay), constructed as
    SimHal is, ``Class(cfg, profile=..., seed=..., clock="virtual", start="home")``; keywords the class
    does not take are left out (a replay may take neither profile nor seed; ``noise_seed``, another sensor
    noise realisation on the same draw, is passed only when given). Bad names are one-line
    UserErrors (pneu.hal.backend_class); a backend whose clock is not virtual is refused."""
    import inspect

    from pneu.errors import UserError
    from pneu.hal import backend_class
    cls = backend_class(hal)
    kwargs = {"profile": profile, "seed": int(seed), "clock": "virtual", "start": "home"}
    if noise_seed is not None:
        kwargs["noise_seed"] = int(noise_seed)
    try:
        params = inspect.signature(cls).parameters
    except (TypeError, ValueError):
        params = {}
    if params and not any(p.kind is p.VAR_KEYWORD for p in params.values()):
        kwargs = {k: v for k, v in kwargs.items() if k in params}
    try:
        made = cls(cfg, **kwargs)
    except (TypeError, ValueError) as exc:
        raise UserError(f"HAL backend {hal!r}: cannot construct it with {kwargs}: {exc}") from None
    if getattr(made, "clock", "virtual") != "virtual":
        raise UserError(f"HAL backend {hal!r}: a headless run needs a virtual clock, it has {made.clock!r}")
    return made


def bring_up(hal) -> None:
    """Open, configure and activate a HAL as far as needed, with its known encoder zero if it has one
    (``known_zero_counts()``, SimHal): no homing in a headless run."""
    from pneu.hal.base import HalState
    if hal.state in (HalState.UNCONFIGURED, HalState.CLOSED):
        hal.open()
    if hal.state == HalState.INACTIVE:
        hal.configure()
    if hasattr(hal, "known_zero_counts"):
        hal.set_zero(hal.known_zero_counts())
    if hal.state == HalState.CONFIGURED:
        hal.activate()


def _fault_from_status(sh: shm.Shared, t_s: float) -> dict:
    status = sh.status_dict()
    code = int(status["fault_code"])
    return {"kind": Fault(code).name.lower(), "message": fault_text(status), "t_s": float(t_s)}


def _source(job_or_traj, start_q, cfg, kin, speed_scale: float) -> Pieces:
    """What the loop plays from the measured start pose: a job's pieces as the daemon's preparation
    process streams them (pneu.control.trajectory.JobPath, built group by group as the ring has room), or a
    ready trajectory with the API process's approach in front (pneu.rt.path.with_approach)."""
    from pneu.control.trajectory import JobPath, Trajectory

    if isinstance(job_or_traj, Trajectory):
        return Pieces(with_approach(start_q, job_or_traj, cfg, kin))
    return Pieces(JobPath(job_or_traj, cfg, kin, speed_scale=speed_scale, start_q_mm=start_q).pieces())


def run_headless(job_or_traj, hal, cfg, kin, scheme: str = "best", speed_scale: float = 1.0,
                 record_truth: bool = True, following_error: bool = True, features=None,
                 path_ring_samples: int = PATH_RING_SAMPLES, null_offset_v=None, dead_band=None):
    """Run a job (or a ready :class:`~pneu.control.trajectory.Trajectory`) through ``RtLoop.step`` on a
    virtual-clock HAL; returns a :class:`pneu.rt.headless.RunResult`. The HAL is left safe (valves
    centred, extruder off), not closed. ``path_ring_samples`` sizes the shared path ring (the daemon's
    default; smaller rings exercise the streaming)."""
    from pneu.control.controller import Controller
    from pneu.rt.loop import RtLoop

    if getattr(hal, "clock", "virtual") != "virtual":
        raise ValueError(f"run_headless steps in virtual time: the HAL's clock is {hal.clock!r}")
    bring_up(hal)
    try:
        source = _source(job_or_traj, hal.read().pistons_mm.copy(), cfg, kin, speed_scale)

        controller = Controller(cfg, kin, scheme, features=features)
        if null_offset_v is not None:  # identified per-valve null offsets (pneu.identified.null_offset_v)
            controller.null_offset_v[:] = null_offset_v
        if dead_band is not None:  # identified per-valve dead bands (pneu.identified.dead_band)
            controller.dead_band[:] = dead_band
        sh = shm.Shared(TEL_RING_N, max(16, int(path_ring_samples)))
        sh.status[shm.STATUS_SLOT["fault_axis"]] = -1
        loop = RtLoop(cfg, kin, sh, hal, controller, virtual=True)
        if not following_error:
            loop.safety.fe_min_mm = math.inf  # the FERROR allowance; soft limits and sensor checks stay
        loop.adopt_zero(hal.zero_counts.copy())
        feeder = PathStreamer(sh, source, TRAJ_ID)
        feeder.feed(0)

        tm = Telemetry(1 << 14)
        truth = Rows(3) if record_truth and hasattr(hal, "platform_mm") else None
        truth_into = getattr(hal, "platform_mm_into", None)  # the allocation-free accessor, if the HAL has it
        faults: list[dict] = []
        trip = None
        fbk = hal.feedback
        ctrl = controller
        start_seq = 0
        k = 0
        while True:
            loop.step_virtual()
            if loop.state is State.FAULT or loop.state is State.ESTOP:
                faults.append(_fault_from_status(sh, fbk.t_s))
                trip = snapshot.take(sh, cfg)  # the trip tick's row is the ring's newest
                break
            tm.record(k, loop, fbk, ctrl)
            if truth is not None:
                if truth_into is not None:
                    truth_into(truth.next_row())
                else:
                    truth.next_row()[:] = hal.platform_mm()
            k += 1
            if start_seq == 0:  # tick 0 held the start pose (sample 0): now start the path
                start_seq = shm.post_command(sh, Cmd.START, float(TRAJ_ID))
                continue
            answer = shm.command_result(sh, start_seq) if k == 2 else None
            if answer is not None and answer != Refusal.OK:
                res = Refusal(answer)
                faults.append({"kind": "start_refused", "message": f"the loop refused to start the path "
                               f"({res.name})", "t_s": float(fbk.t_s)})
                break
            if not loop.traj_active:  # the path ended this tick (the loop is READY, holding its end)
                break
            index = int(loop.index)
            if feeder.needs_feed(index):
                feeder.feed(index)
    finally:
        hal.safe()
    tel = tm.arrays()
    if truth is not None:
        truth = truth.array()[:tel["t_s"].shape[0]]
    traj = concatenate(source.played)
    job = np.flatnonzero(traj.layer >= 0)
    return RunResult(traj, tel, truth, faults, int(job[0]) if job.size else 0, scheme, trip)


class Rows:
    """A growing (n, width) float array (doubling), for per-tick records of a run of unknown length."""

    def __init__(self, width: int, capacity: int = 1 << 14):
        self.data = np.full((capacity, width), np.nan)
        self.n = 0

    def next_row(self) -> np.ndarray:
        if self.n == self.data.shape[0]:
            grown = np.full((2 * self.n, self.data.shape[1]), np.nan)
            grown[:self.n] = self.data
            self.data = grown
        self.n += 1
        return self.data[self.n - 1]

    def array(self) -> np.ndarray:
        return self.data[:self.n]


class Telemetry:
    """Preallocated per-tick records of one run (``capacity`` ticks). ``arrays()`` returns the filled part."""

    FIELDS3 = ("q_ref_mm", "qd_ref_mm_s", "q_mm", "v_est_mm_s", "valve_v", "dp_bar", "dp_ref_bar")

    def __init__(self, capacity: int):
        self.capacity = int(capacity)
        self.count = 0
        self.t_s = np.zeros(self.capacity)
        self.dt_s = np.zeros(self.capacity)
        self.extrude = np.zeros(self.capacity, dtype=bool)
        self.saturated = np.zeros((self.capacity, 3), dtype=bool)
        for f in self.FIELDS3:
            setattr(self, f, np.zeros((self.capacity, 3)))

    def _grow(self) -> None:
        """Double the capacity (a streamed path's length is known only at its end)."""
        for f in ("t_s", "dt_s", "extrude", "saturated") + self.FIELDS3:
            old = getattr(self, f)
            new = np.zeros((2 * self.capacity,) + old.shape[1:], dtype=old.dtype)
            new[:self.capacity] = old
            setattr(self, f, new)
        self.capacity *= 2

    def record(self, k: int, loop, fb, ctrl) -> None:
        """Row ``k``: what the loop's tick just computed and wrote, and the controller's estimates."""
        if k >= self.capacity:
            self._grow()
        self.t_s[k] = fb.t_s
        self.dt_s[k] = loop.period_s
        self.extrude[k] = loop.extrude
        self.q_ref_mm[k] = loop.q_ref
        self.qd_ref_mm_s[k] = loop.qd_ref
        self.q_mm[k] = fb.pistons_mm
        self.v_est_mm_s[k] = ctrl.velocity_mm_s
        self.valve_v[k] = loop.u
        self.saturated[k] = ctrl.saturated
        self.dp_bar[k] = ctrl.dp_bar
        self.dp_ref_bar[k] = ctrl.dp_ref_bar
        self.count = k + 1

    def arrays(self) -> dict[str, np.ndarray]:
        n = self.count
        out = {"t_s": self.t_s[:n], "dt_s": self.dt_s[:n], "extrude": self.extrude[:n],
               "saturated": self.saturated[:n]}
        for f in self.FIELDS3:
            out[f] = getattr(self, f)[:n]
        return out


class RunResult:
    """What a headless run produced: the trajectory, the telemetry, ground truth (if any) and faults."""

    def __init__(self, traj, telemetry: dict, truth_platform_mm, faults: list[dict], approach_end: int,
                 scheme: str, trip_snapshot: dict | None = None):
        self.traj = traj
        self.telemetry = telemetry
        self.truth_platform_mm = truth_platform_mm
        self.faults = faults
        self.approach_end = approach_end
        self.scheme = scheme
        self.trip_snapshot = trip_snapshot  # pneu.rt.snapshot of the fault that ended the run, or None

    @property
    def ticks(self) -> int:
        return int(self.telemetry["t_s"].shape[0])


def run_virtual(job_or_traj, hal, cfg, kin, scheme: str = "best", record_truth: bool = True,
                speed_scale: float = 1.0, following_error: bool = True, features=None) -> RunResult:
    """Run a job (or a ready trajectory) on a virtual-clock HAL through the daemon's loop.

    See :func:`run_headless`: the HAL comes up with its known encoder zero (no
    homing), a job gets an approach from the measured start pose (``trajectory.build(start_q_mm=...)``),
    faults end the run and are returned in ``result.faults`` (the HAL is already safe).
    ``following_error=False`` lets a measurement run finish past the following-error limit (to compare
    schemes that cannot hold it); ``features`` selects controller options (``Controller(features=...)``).
    """
    return run_headless(job_or_traj, hal, cfg, kin, scheme=scheme, speed_scale=speed_scale,
                        record_truth=record_truth, following_error=following_error, features=features)
