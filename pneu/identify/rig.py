"""Where the experiments run: an in-process loop in virtual time (:class:`HeadlessRig`).

The experiments only need ``cfg``, ``kin``, ``pistons_mm()`` and ``run(program) -> Recording``; pneud's
``identify_step`` API command offers the same through the daemon (see docs/identify.md).
"""

from __future__ import annotations

from pneu.rt import shm
from pneu.rt.headless import TEL_RING_N, bring_up
from pneu.rt.program import FAULTED, run_virtual
from pneu.rt.states import State


class ExperimentFault(RuntimeError):
    """A program tripped the loop (valves centred): the identification stops."""


class HeadlessRig:
    """The daemon's loop (:class:`pneu.rt.loop.RtLoop`) stepped in-process on a virtual-clock HAL, holding
    its known zero (no homing, as pneu.rt.headless). ``controller`` defaults to the best scheme on ``cfg``."""

    def __init__(self, cfg, kin, hal, controller=None):
        from pneu.control.controller import Controller
        from pneu.rt.loop import RtLoop
        if getattr(hal, "clock", "virtual") != "virtual":
            raise ValueError(f"a headless identification steps in virtual time: the HAL's clock is {hal.clock!r}")
        self.cfg, self.kin, self.hal = cfg, kin, hal
        bring_up(hal)
        self.controller = controller or Controller(cfg, kin, "best")
        self.sh = shm.Shared(TEL_RING_N, 16)
        self.sh.status[shm.STATUS_SLOT["fault_axis"]] = -1
        self.loop = RtLoop(cfg, kin, self.sh, hal, self.controller, virtual=True)
        self.loop.adopt_zero(hal.zero_counts.copy())
        self.ticks = 0

    def pistons_mm(self):
        return self.hal.feedback.pistons_mm.copy()

    @property
    def elapsed_s(self) -> float:
        return self.loop.t_s

    def run(self, program):
        rec = run_virtual(self.loop, program)
        if rec.result == FAULTED or self.loop.state is not State.READY:
            raise ExperimentFault(f"{program.name}: {rec.fault or 'the loop left READY'}")
        return rec

    def close(self) -> None:
        self.hal.safe()
