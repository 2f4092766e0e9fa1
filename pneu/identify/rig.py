"""Where the experiments run: an in-process loop in virtual time (:class:`HeadlessRig`), or a running
pneud through its ``program`` API command (:class:`DaemonRig`). The experiments only need ``cfg``,
``kin``, ``pistons_mm()``, ``elapsed_s`` and ``run(program) -> Recording`` (and ``controller`` for the
verification step; docs/identify.md).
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

    def use_values(self, ident) -> None:
        """The controller takes the values of ``ident`` (None: the config's nominal ones), in place."""
        from pneu.identify.verify import use_in_controller
        use_in_controller(self.controller, self.cfg, self.kin, ident)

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


class ProgramAborted(RuntimeError):
    """The program was aborted (pneuctl abort, Ctrl-C): the loop holds, the identification stops."""


class DaemonRig:
    """The same experiments through a running pneud (its `program` API command, docs/protocol.md): each
    program is validated by pneud, played by its loop under every check of a job (homed, soft limits,
    following-error watch on the closed-loop axes, the program's window and speed bound), abortable with
    `pneuctl abort`; the recording comes back after it ends. The verification step switches the loop's
    controller values through the controller_values command."""

    def __init__(self, client, cfg, kin, supply_confirmed: bool, poll_s: float = 0.05, out=None):
        self.client, self.cfg, self.kin = client, cfg, kin
        self.supply_confirmed = bool(supply_confirmed)
        self.poll_s = poll_s
        self.out = out
        st = client.call("status")
        if not st.get("homed"):
            from pneu.errors import UserError
            raise UserError("identify: the rig is not homed: run `pneuctl home` first")
        if st.get("state") != "READY":
            from pneu.errors import UserError
            raise UserError(f"identify: pneud is {st.get('state')}, the programs need READY (`pneuctl enable`)")

    def pistons_mm(self):
        import numpy as np
        return np.asarray(self.client.call("status")["pistons_mm"], dtype=float)

    @property
    def elapsed_s(self) -> float:
        return float(self.client.call("program_status")["elapsed_s"])

    def run(self, program):
        import time
        import numpy as np
        from pneu.rt.program import (ABORTED, FAULTED, REC_COLUMNS, RESULT_NAMES, TRAVEL, DONE, Recording)
        table = np.column_stack([program.q_ref_mm, program.open_loop.astype(float), program.valve_v])
        args = {"name": program.name, "window_lo_mm": program.window_lo_mm.tolist(),
                "window_hi_mm": program.window_hi_mm.tolist(), "max_speed_mm_s": program.max_speed_mm_s,
                "stop_axis": program.stop_axis, "needs_supply": program.needs_supply,
                "supply_confirmed": self.supply_confirmed}
        if np.isfinite(program.stop_travel_mm):
            args["stop_travel_mm"] = program.stop_travel_mm
        if np.isfinite(program.release_slack_mm):
            args["release_slack_mm"] = program.release_slack_mm
            args["release_mm_per_n"] = program.release_mm_per_n
        started = self.client.call("program", args, [np.ascontiguousarray(table, dtype="<f8").tobytes()])
        seq = started["seq"]
        while True:
            st = self.client.call("program_status")
            if st["seq"] == seq and not st["active"]:
                break
            time.sleep(self.poll_s)
        info, frames = self.client.call_frames("program_record")
        rows = np.frombuffer(frames[0], dtype="<f8").reshape(-1, info["columns"]) if frames and frames[0] else \
            np.zeros((0, REC_COLUMNS))
        codes = {v: k for k, v in RESULT_NAMES.items()}
        result = codes.get(info["result"], FAULTED)
        if result == FAULTED:
            raise ExperimentFault(f"{program.name}: {info.get('fault') or 'the loop left READY'}")
        if result == ABORTED:
            raise ProgramAborted(f"{program.name}: aborted")
        if result not in (DONE, TRAVEL):
            raise ExperimentFault(f"{program.name}: ended {info['result']}")
        return Recording.from_rows(rows, result)

    def use_values(self, ident) -> None:
        """pneud's controller takes the values of ``ident`` (None: nominal) between programs."""
        from pneu.identify.run import _plain
        args = {} if ident is None else {"identified": _plain({k: v for k, v in ident.items() if k != "meta"})}
        self.client.call("controller_values", args)

    def close(self) -> None:
        pass  # pneud holds where the program ended; its loop centres the valves on any fault or exit
