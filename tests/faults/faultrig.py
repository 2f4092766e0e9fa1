"""The simulated rig (pneu.sim.SimHal) with a ground-truth recorder, for the fault tests.

pneud builds its HAL inside the loop process, so a test cannot look at the plant directly. This backend
(``--hal faultrig:FaultRig`` with tests/faults on PYTHONPATH) is the unmodified SimHal plus, on every
``read()``, one row of ground truth appended to a shared memory-mapped ring file named by
``$PNEU_TRUTH_FILE``. Faults come from ``--fault`` (forwarded by pneud as ``faults=``) or, for the same
spec syntax without the option, from ``$PNEU_TEST_FAULTS`` (words of ``pneu.sim.faults.parse_cli``
separated by spaces). With ``$PNEU_FAULT_ARM`` (a file path) set, the ``$PNEU_TEST_FAULTS`` onsets count
from the moment that file appears (plant time, looked at every 10 ticks): the test creates it once the
job prints, because the plant time at which printing starts (after homing) is not known in advance.
With ``$PNEU_FAULT_ARM_EXTRUDING`` = N instead, they count from the N-th tick with the extruder on: a
point of the printed path, the same in every run (a virtual clock and a fixed seed make the path and the
plant repeat), where the moment a test touches a file depends on its polling.

Row layout (float64), TRUTH_FIELDS below. The ring holds RING_N rows; ``header[0]`` is the number of
rows written so far (row k lives at k % RING_N).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from pneu.sim import faults as sim_faults
from pneu.sim import layout
from pneu.sim.backend import SimHal
from pneu.sim.plant import AUX_STOP

TRUTH_FIELDS = ("n", "t_s", "active", "y_a", "y_b", "y_c", "v_a", "v_b", "v_c",
                "meas_a", "meas_b", "meas_c", "code_a", "code_b", "code_c", "extruder", "safe_calls",
                "spool_a", "spool_b", "spool_c", "supply_pa", "stop_n",
                # what each pressure sensor would read without noise (bar, its gain and offset applied),
                # and what it did read (the HAL's value): (axis, chamber) row-major
                "live_a1", "live_a2", "live_b1", "live_b2", "live_c1", "live_c2",
                "read_a1", "read_a2", "read_b1", "read_b2", "read_c1", "read_c2")
TF = {k: i for i, k in enumerate(TRUTH_FIELDS)}
RING_N = 1 << 18
HEADER = 8


def open_ring(path, create: bool) -> np.memmap:
    shape = (HEADER + RING_N * len(TRUTH_FIELDS),)
    if create:
        mm = np.memmap(path, dtype=np.float64, mode="w+", shape=shape)
        mm[:] = 0.0
        return mm
    return np.memmap(path, dtype=np.float64, mode="r", shape=shape)


def read_truth(path) -> np.ndarray:
    """All rows still in the ring, oldest first, as an (n, len(TRUTH_FIELDS)) array."""
    mm = open_ring(path, False)
    n = int(mm[0])
    rows = mm[HEADER:].reshape(RING_N, len(TRUTH_FIELDS))
    if n <= RING_N:
        return np.array(rows[:n])
    k = n % RING_N
    return np.concatenate([rows[k:], rows[:k]])


class FaultRig(SimHal):
    name = "faultrig"

    def __init__(self, cfg, faults=None, clock: str = "virtual", start: str = "random", seed: int = 0,
                 profile: str = "nominal"):
        words = os.environ.get("PNEU_TEST_FAULTS", "").split()
        self._armed_specs = [sim_faults.parse_cli(w) for w in words]
        self._arm_file = os.environ.get("PNEU_FAULT_ARM")
        self._arm_extruding = int(os.environ.get("PNEU_FAULT_ARM_EXTRUDING", "0"))
        self._extruding = 0
        super().__init__(cfg, profile=profile, seed=seed, clock=clock, start=start, faults=faults)
        path = os.environ.get("PNEU_TRUTH_FILE")
        self._ring = open_ring(path, True) if path else None
        self._rows = self._ring[HEADER:].reshape(RING_N, len(TRUTH_FIELDS)) if path else None
        self._n = 0
        self.safe_calls = 0
        self._origin = self.params.scalars[layout.SC_ORIGIN]
        self._check_every = 0

    def _do_safe(self):
        self.safe_calls += 1
        super()._do_safe()

    def _arm_now(self):
        t = self.x[layout.X_T]
        for f in self._armed_specs:
            f.at_s += t
            self.faults.append(f)
        self._armed_specs = []

    def _arm(self):
        # the arm file is looked at every 10 ticks (a stat per tick would be wasted work)
        self._check_every += 1
        if self._check_every < 10:
            return
        self._check_every = 0
        if Path(self._arm_file).exists():
            self._arm_now()

    def _do_read(self):
        if self._armed_specs:
            if self._arm_extruding:
                self._extruding += 1 if self.extruder_on else 0
                if self._extruding >= self._arm_extruding:
                    self._arm_now()
            elif self._arm_file:
                self._arm()
        fb = super()._do_read()
        if self._rows is not None:
            x = self.x
            r = self._rows[self._n % RING_N]
            r[0] = self._n
            r[1] = x[layout.X_T]
            r[2] = 1.0 if any(f.active for f in self.faults) else 0.0
            r[3:6] = (x[layout.X_Q:layout.X_Q + 3] - self._origin) * 1e3
            r[6:9] = x[layout.X_V:layout.X_V + 3] * 1e3
            r[9:12] = fb.pistons_mm
            r[12:15] = self.applied_codes
            r[15] = 1.0 if self.extruder_on else 0.0
            r[16] = self.safe_calls
            r[17:20] = x[layout.X_S:layout.X_S + 3]
            r[20] = x[layout.X_PS]
            r[21] = np.abs(self.aux[AUX_STOP:AUX_STOP + 3]).max()
            self.pressures_noise_free_bar_into(r[22:28].reshape(3, 2))
            r[28:34] = fb.pressures_bar.ravel()
            self._n += 1
            self._ring[0] = self._n
        return fb
