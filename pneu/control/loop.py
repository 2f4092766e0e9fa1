"""The per-tick control code shared by `pneuctl sim` and the daemon: read HAL -> controller -> write HAL.

``ControlLoop(cfg, kin, hal, controller)``:

- ``start()`` reads one sample and resets the controller from it (bumpless take-over).
- ``tick(ref)`` with ``ref = (q_ref_mm, qd_ref_mm_s, qdd_ref_mm_s2, extrude)``: one control period. The
  elapsed time handed to the controller is the real one, from the feedback timestamps.
- ``tick_trajectory(traj, index, rate, rate_dot)``: the same with the reference taken from a
  :class:`~pneu.control.trajectory.Trajectory` at a fractional index advanced at ``rate``.

Safety: a following error beyond ``limits.following_error_min_mm + following_error_per_mm_s * |q_d'|``
(LinuxCNC's MIN_FERROR/FERROR), a non-finite controller output, or any exception inside a tick puts the
HAL in its safe state (valves centred, extruder off) before :class:`ControlFault` or the original error
propagates. Telemetry goes into a preallocated ring (:class:`Telemetry`); nothing is allocated per tick
except what the HAL backend itself does.
"""

from __future__ import annotations

import numpy as np

from pneu.hal.base import HalFault


class ControlFault(RuntimeError):
    """The loop stopped the machine: following error, bad controller output. ``kind`` names which."""

    def __init__(self, kind: str, message: str, t_s: float):
        super().__init__(message)
        self.kind = kind
        self.t_s = t_s


class Telemetry:
    """A preallocated ring of per-tick records. ``arrays()`` returns them in time order."""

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

    def arrays(self) -> dict[str, np.ndarray]:
        n = min(self.count, self.capacity)
        start = self.count % self.capacity if self.count > self.capacity else 0
        order = (np.arange(n) + start) % self.capacity
        out = {"t_s": self.t_s[order], "dt_s": self.dt_s[order], "extrude": self.extrude[order],
               "saturated": self.saturated[order]}
        for f in self.FIELDS3:
            out[f] = getattr(self, f)[order]
        return out


class ControlLoop:
    def __init__(self, cfg, kin, hal, controller, telemetry_capacity: int = 60_000, following_error: bool = True):
        self.hal = hal
        self.kin = kin
        self.controller = controller
        self.period_s = cfg.control.period_s
        self.ferror_min_mm = cfg.limits.following_error_min_mm
        self.ferror_per_mm_s = cfg.limits.following_error_per_mm_s
        self.check_following_error = following_error
        self.telemetry = Telemetry(telemetry_capacity)
        self._t_prev = None
        self._err = np.zeros(3)
        self.last_feedback = None

    def start(self):
        """Read the current state and hand it to the controller (bumpless). Returns the feedback."""
        fb = self.hal.read()
        self.controller.reset(fb)
        self._t_prev = fb.t_s - self.period_s
        self.last_feedback = fb
        return fb

    def tick(self, ref) -> None:
        q_ref, qd_ref, qdd_ref, extrude = ref
        try:
            fb = self.hal.read()
            dt = fb.t_s - self._t_prev if self._t_prev is not None else self.period_s
            if not dt > 0.0:
                dt = self.period_s
            self._t_prev = fb.t_s
            volts = self.controller.step(fb, q_ref, qd_ref, qdd_ref, dt)
            if not np.isfinite(volts).all():
                raise ControlFault("controller_output", f"controller produced non-finite valve volts {volts}",
                                   fb.t_s)
            np.subtract(q_ref, fb.pistons_mm, out=self._err)
            limit = self.ferror_min_mm + self.ferror_per_mm_s * np.abs(qd_ref)
            if self.check_following_error and (np.abs(self._err) > limit).any():
                axis = int(np.argmax(np.abs(self._err) - limit))
                raise ControlFault("following_error",
                                   f"following error on axis {'ABC'[axis]}: {self._err[axis]:+.3f} mm exceeds "
                                   f"{limit[axis]:.3f} mm at t = {fb.t_s:.3f} s", fb.t_s)
            self.hal.write(volts, extrude)
            self.last_feedback = fb
            self._record(fb, q_ref, qd_ref, extrude, dt)
        except BaseException:
            self.safe()
            raise

    def tick_trajectory(self, traj, index: float, rate: float = 1.0, rate_dot_per_s: float = 0.0) -> None:
        q, qd, qdd = traj.scaled(index, rate, rate_dot_per_s)
        self.tick((q, qd, qdd, traj.extrude_at(index) and rate > 0.0))

    def safe(self) -> None:
        try:
            self.hal.safe()
        except HalFault:
            pass

    def _record(self, fb, q_ref, qd_ref, extrude, dt):
        tm = self.telemetry
        k = tm.count % tm.capacity
        tm.t_s[k] = fb.t_s
        tm.dt_s[k] = dt
        tm.extrude[k] = extrude
        tm.q_ref_mm[k] = q_ref
        tm.qd_ref_mm_s[k] = qd_ref
        tm.q_mm[k] = fb.pistons_mm
        tm.v_est_mm_s[k] = self.controller.velocity_mm_s
        tm.valve_v[k] = self.controller.valve_v
        tm.saturated[k] = self.controller.saturated
        tm.dp_bar[k] = self.controller.dp_bar
        tm.dp_ref_bar[k] = self.controller.dp_ref_bar
        tm.count += 1


class RunResult:
    """What a headless run produced: the trajectory, the telemetry, ground truth (if any) and faults."""

    def __init__(self, traj, telemetry: dict, truth_platform_mm, faults: list[dict], approach_end: int,
                 scheme: str):
        self.traj = traj
        self.telemetry = telemetry
        self.truth_platform_mm = truth_platform_mm
        self.faults = faults
        self.approach_end = approach_end
        self.scheme = scheme

    @property
    def ticks(self) -> int:
        return int(self.telemetry["t_s"].shape[0])


def prepare_sim_hal(hal) -> None:
    """Bring a SimHal up with its known encoder zero (no homing needed in a headless run)."""
    from pneu.hal.base import HalState
    if hal.state in (HalState.UNCONFIGURED, HalState.CLOSED):
        hal.open()
    if hal.state == HalState.INACTIVE:
        hal.configure()
    if hasattr(hal, "known_zero_counts"):
        hal.set_zero(hal.known_zero_counts())
    if hal.state == HalState.CONFIGURED:
        hal.activate()


def run_virtual(job_or_traj, hal, cfg, kin, scheme: str = "best", record_truth: bool = True,
                speed_scale: float = 1.0, following_error: bool = True, features=None) -> RunResult:
    """Run a job (or a ready trajectory) on a virtual-clock HAL through :class:`ControlLoop`.

    A job gets an approach from the measured start pose (``trajectory.build(start_q_mm=...)``).
    Faults are caught and returned (the HAL is already safe), so a report can name them.
    ``following_error=False`` lets a measurement run finish past the following-error limit (to compare
    schemes that cannot hold it); ``features`` selects controller options (``Controller(features=...)``).
    """
    from pneu.control.controller import Controller
    from pneu.control.trajectory import Trajectory, build

    prepare_sim_hal(hal)
    controller = Controller(cfg, kin, scheme, features=features)
    fb = hal.read()
    if isinstance(job_or_traj, Trajectory):
        traj = job_or_traj
    else:
        traj = build(job_or_traj, cfg, kin, speed_scale=speed_scale, start_q_mm=fb.pistons_mm.copy())
    approach = np.flatnonzero(traj.layer >= 0)
    approach_end = int(approach[0]) if approach.size else 0
    loop = ControlLoop(cfg, kin, hal, controller, telemetry_capacity=traj.n + 1, following_error=following_error)
    truth = np.full((traj.n, 3), np.nan) if record_truth and hasattr(hal, "truth") else None
    faults: list[dict] = []
    loop.start()
    try:
        for k in range(traj.n):
            loop.tick((traj.q_mm[k], traj.qd_mm_s[k], traj.qdd_mm_s2[k], bool(traj.extrude[k])))
            if truth is not None:
                truth[k] = hal.truth()["platform_mm"]
    except ControlFault as exc:
        faults.append({"kind": exc.kind, "message": str(exc), "t_s": exc.t_s})
    except HalFault as exc:
        faults.append({"kind": "hal", "message": str(exc), "t_s": float(loop.last_feedback.t_s)
                       if loop.last_feedback is not None else 0.0})
    finally:
        loop.safe()
    tel = loop.telemetry.arrays()
    if truth is not None:
        truth = truth[:tel["t_s"].shape[0]]
    return RunResult(traj, tel, truth, faults, approach_end, scheme)
