"""Headless runs of a job on a virtual-clock HAL, and what they produce, for `pneuctl sim`, the controller
tests and bench/bench_control.py.

There is one control loop, the daemon's (:class:`pneu.daemon.loop.RtLoop`: read HAL -> mailbox -> path
reference -> controller -> safety checks -> write HAL -> telemetry). :func:`run_virtual` runs a job through
it in-process (:func:`pneu.daemon.headless.run_headless`), so the tracking a report shows is the tracking
of the code that drives the rig. This module keeps the result types:

- :class:`Telemetry`: preallocated per-tick records (``arrays()``: t_s, dt_s, extrude, saturated, q_ref_mm,
  qd_ref_mm_s, q_mm, v_est_mm_s, valve_v, dp_bar, dp_ref_bar), read by pneu.control.report and plots;
- :class:`RunResult`: the trajectory (row k of the telemetry is its sample k), the telemetry, the
  simulated rig's true platform position per tick, and the faults that ended the run.
"""

from __future__ import annotations

import numpy as np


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


def run_virtual(job_or_traj, hal, cfg, kin, scheme: str = "best", record_truth: bool = True,
                speed_scale: float = 1.0, following_error: bool = True, features=None) -> RunResult:
    """Run a job (or a ready trajectory) on a virtual-clock HAL through the daemon's loop.

    See :func:`pneu.daemon.headless.run_headless`: the HAL comes up with its known encoder zero (no
    homing), a job gets an approach from the measured start pose (``trajectory.build(start_q_mm=...)``),
    faults end the run and are returned in ``result.faults`` (the HAL is already safe).
    ``following_error=False`` lets a measurement run finish past the following-error limit (to compare
    schemes that cannot hold it); ``features`` selects controller options (``Controller(features=...)``).
    """
    from pneu.daemon.headless import run_headless
    return run_headless(job_or_traj, hal, cfg, kin, scheme=scheme, speed_scale=speed_scale,
                        record_truth=record_truth, following_error=following_error, features=features)
