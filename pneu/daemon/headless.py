"""Headless runs: a job through the daemon's own loop (:class:`pneu.daemon.loop.RtLoop`), in-process, in
virtual time, on a virtual-clock HAL (normally the simulated rig). `pneuctl sim`, the controller tests and
bench/bench_control.py use this, so what they measure is the code that drives the rig.

What the daemon's processes do, done here in one process without sockets or forks:

1. the HAL comes up with its known encoder zero (a SimHal knows where y = 0 is), and the loop adopts it
   (:meth:`RtLoop.adopt_zero`: the end of homing, without homing), holding where the pistons are;
2. the trajectory is built from the measured start pose exactly as ``pneu.control.trajectory.build`` does
   for every headless run (approach + warm-up + job + final hold); a ready trajectory that starts
   elsewhere gets the API process's approach move (``trajectory.move_to``) in front;
3. the path is streamed into the shared path ring as the API process does (``CTL_TRAJ_TOTAL`` /
   ``CTL_TRAJ_WRITTEN`` / ``CTL_TRAJ_ID``, written ahead of the loop's index between ticks, never over
   the two samples it interpolates), and the start command goes through the same mailbox
   (``CTL_CMD_CODE`` / ``CTL_CMD_SEQ``, answered in ``CTL_CMD_RESULT`` / ``CTL_CMD_ACK``);
4. the loop is stepped (``RtLoop.step_virtual``: read -> mailbox -> path reference -> controller ->
   safety -> write -> telemetry) until the path ends (READY again) or the loop trips (FAULT).

Tick 0 is the loop holding at the start pose in READY (sample 0 of the path is that pose: the daemon's
start tick executes sample 1, the hold before it plays sample 0), ticks 1..n-1 execute samples 1..n-1 at
rate 1, so row k of the telemetry is sample k of ``RunResult.traj``. The telemetry rows have the keys of
:meth:`pneu.control.loop.Telemetry.arrays` and are copied from the loop's and the controller's attributes
right after each tick (no control logic here). A trip ends the run: its tick is not recorded (the HAL
was made safe in it), the fault is returned as ``{"kind", "message", "t_s"}`` with the daemon's fault
name and text. ``following_error=False`` gives the loop's SafetyMonitor an infinite following-error
allowance (measurement runs of a scheme that cannot hold the limit); every other check stays on.
"""

from __future__ import annotations

import math

import numpy as np

from pneu.daemon import shm as S
from pneu.daemon.states import Cmd, Fault, Refusal, State, fault_message

TRAJ_ID = 1
TEL_RING_N = 256            # the loop's telemetry ring: rows are read from attributes, the ring just turns
PATH_RING_SAMPLES = 1 << 16  # as the daemon's default (pneu.daemon.api.Api path_ring_samples)
_FEED_CHUNK = 4096


def virtual_hal(cfg, hal: str = "sim", profile: str = "nominal", seed: int = 0):
    """The HAL a headless run drives: the simulated rig (``hal="sim"``) or any third-party virtual-clock
    backend named ``module:Class`` (a plant model of its own, a recorded-data replay), constructed as
    SimHal is, ``Class(cfg, profile=..., seed=..., clock="virtual", start="home")``; keywords the class
    does not take are left out (a replay may take neither profile nor seed). Bad names are one-line
    UserErrors (pneu.hal.backend_class); a backend whose clock is not virtual is refused."""
    import inspect

    from pneu.errors import UserError
    from pneu.hal import backend_class
    cls = backend_class(hal)
    kwargs = {"profile": profile, "seed": int(seed), "clock": "virtual", "start": "home"}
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


class PathFeeder:
    """Streams a trajectory into the shared path ring ahead of the loop, as the API process does."""

    def __init__(self, sh: S.Shared, traj, traj_id: int):
        self.sh = sh
        self.traj = traj
        self.total = traj.n
        self.written = 0
        sh.ctl[S.CTL_TRAJ_TOTAL] = self.total
        sh.ctl[S.CTL_TRAJ_WRITTEN] = 0
        sh.ctl[S.CTL_TRAJ_ID] = traj_id

    def feed(self, read_index: int) -> None:
        sh, tr = self.sh, self.traj
        n = sh.traj_n
        limit = min(self.total, read_index + n - 4)  # never overwrite the two samples the loop interpolates
        while self.written < limit:
            w = self.written
            m = min(limit - w, _FEED_CHUNK, n - (w % n))  # stop at the ring's wrap
            dst = sh.traj[w % n: w % n + m]
            src = slice(w, w + m)
            S.write_path_rows(dst, tr, src)
            self.written = w + m
            sh.ctl[S.CTL_TRAJ_WRITTEN] = self.written  # publish after the rows are in place

    def needs_feed(self, read_index: int) -> bool:
        return self.written < self.total and self.written - read_index < self.sh.traj_n // 2


def post_command(sh: S.Shared, cmd: Cmd, *args: float) -> int:
    """Put a command into the loop's mailbox (the API process's protocol); returns its sequence number."""
    for i, a in enumerate(args):
        sh.args[i] = a
    sh.ctl[S.CTL_CMD_CODE] = int(cmd)
    seq = int(sh.ctl[S.CTL_CMD_SEQ]) + 1
    sh.ctl[S.CTL_CMD_SEQ] = seq
    return seq


def _fault_from_status(sh: S.Shared, t_s: float) -> dict:
    st = sh.status
    code = int(st[S.S["fault_code"]])
    msg = fault_message(code, int(st[S.S["fault_axis"]]), float(st[S.S["fault_value"]]),
                        float(st[S.S["fault_limit"]]))
    return {"kind": Fault(code).name.lower(), "message": msg, "t_s": float(t_s)}


def run_headless(job_or_traj, hal, cfg, kin, scheme: str = "best", speed_scale: float = 1.0,
                 record_truth: bool = True, following_error: bool = True, features=None,
                 path_ring_samples: int = PATH_RING_SAMPLES):
    """Run a job (or a ready :class:`~pneu.control.trajectory.Trajectory`) through ``RtLoop.step`` on a
    virtual-clock HAL; returns a :class:`pneu.control.loop.RunResult`. The HAL is left safe (valves
    centred, extruder off), not closed. ``path_ring_samples`` sizes the shared path ring (the daemon's
    default; smaller rings exercise the streaming)."""
    from pneu.control.controller import Controller
    from pneu.control.loop import RunResult, Telemetry
    from pneu.control.trajectory import Trajectory, build, move_to
    from pneu.daemon.loop import RtLoop

    if getattr(hal, "clock", "virtual") != "virtual":
        raise ValueError(f"run_headless steps in virtual time: the HAL's clock is {hal.clock!r}")
    bring_up(hal)
    try:
        fb = hal.read()
        start_q = fb.pistons_mm.copy()
        if isinstance(job_or_traj, Trajectory):
            traj = job_or_traj
            if np.abs(traj.q_mm[0] - start_q).max() > 1e-3:  # the API process's approach (api._start_run)
                traj = move_to(start_q, traj.q_mm[0], cfg, kin).concat(traj)
        else:
            traj = build(job_or_traj, cfg, kin, speed_scale=speed_scale, start_q_mm=start_q)
        approach = np.flatnonzero(traj.layer >= 0)
        approach_end = int(approach[0]) if approach.size else 0

        controller = Controller(cfg, kin, scheme, features=features)
        ring_n = max(16, min(int(path_ring_samples), traj.n + 4))
        sh = S.Shared(TEL_RING_N, ring_n)
        sh.status[S.S["fault_axis"]] = -1
        loop = RtLoop(cfg, kin, sh, hal, controller, virtual=True)
        if not following_error:
            loop.safety.fe_min_mm = math.inf  # the FERROR allowance; soft limits and sensor checks stay
        loop.adopt_zero(hal.zero_counts.copy())
        feeder = PathFeeder(sh, traj, TRAJ_ID)
        feeder.feed(0)

        n = traj.n
        tm = Telemetry(n + 1)
        truth = np.full((n, 3), np.nan) if record_truth and hasattr(hal, "platform_mm") else None
        truth_into = getattr(hal, "platform_mm_into", None)  # the allocation-free accessor, if the HAL has it
        faults: list[dict] = []
        fbk = hal.feedback
        ctrl = controller
        start_seq = 0
        k = 0
        while True:
            loop.step_virtual()
            if loop.state is State.FAULT or loop.state is State.ESTOP:
                faults.append(_fault_from_status(sh, fbk.t_s))
                break
            # one row of RunResult telemetry from what this tick computed and wrote
            tm.t_s[k] = fbk.t_s
            tm.dt_s[k] = loop.period_s
            tm.extrude[k] = loop.extrude
            tm.q_ref_mm[k] = loop.q_ref
            tm.qd_ref_mm_s[k] = loop.qd_ref
            tm.q_mm[k] = fbk.pistons_mm
            tm.v_est_mm_s[k] = ctrl.velocity_mm_s
            tm.valve_v[k] = loop.u
            tm.saturated[k] = ctrl.saturated
            tm.dp_bar[k] = ctrl.dp_bar
            tm.dp_ref_bar[k] = ctrl.dp_ref_bar
            tm.count = k + 1
            if truth is not None:
                if truth_into is not None:
                    truth_into(truth[k])
                else:
                    truth[k] = hal.platform_mm()
            k += 1
            if start_seq == 0:  # tick 0 held the start pose (sample 0): now start the path
                start_seq = post_command(sh, Cmd.START, float(TRAJ_ID))
                continue
            if k == 2 and sh.ctl[S.CTL_CMD_ACK] == start_seq and sh.ctl[S.CTL_CMD_RESULT] != Refusal.OK:
                res = Refusal(int(sh.ctl[S.CTL_CMD_RESULT]))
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
        truth = truth[:tel["t_s"].shape[0]]
    return RunResult(traj, tel, truth, faults, approach_end, scheme)
