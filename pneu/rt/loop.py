"""The real-time loop process: one tick per control period, nothing else.

Per tick, in this order (thesis 2.2.1, 1 kHz):

1. sleep to the absolute deadline (``rt.sleep_until_ns``), measure the wake-up lateness;
2. ``hal.read()``;
3. take a command from the mailbox, if one is pending (a few array stores, never parsing);
4. the reference: homing loop, internal smooth move / hold, or the prepared path sampled at a
   fractional index that advances at rate r (pause, resume, abort and override ramp r, see ``_ramp``);
5. the controller (``Controller.step`` with the real elapsed time);
6. safety checks (:mod:`pneu.rt.safety`, the watchdog); a trip sets FAULT and calls ``hal.safe()``
   in this same tick;
7. ``hal.write()``, then one telemetry row into the shared ring and the status block.

Everything the tick touches is preallocated; the garbage collector is disabled and the heap frozen
after start-up (Klipper's habit), and collected only while SAFE and idle. A tick that wakes late is
counted (``late_ticks``, histogram), missed deadlines are skipped and counted (``missed_ticks``), never
replayed in a burst; ``watchdog_late_ticks`` late ticks in a row or one gap over ``watchdog_max_gap_s``
while the machine can move trips the watchdog.

In virtual-clock mode (tests, ``--clock virtual``) the loop does not sleep: time advances by exactly one
period per tick, so a 10-minute print runs as fast as the simulated plant allows and deterministically.
"""

from __future__ import annotations

import gc
import sys
import time

import numpy as np

from pneu.rt import linux
from pneu.rt import shm
from pneu.rt import kernels
from pneu.rt.homing import DONE, FAILED, Homing
from pneu.control.moves import SmoothMove
from pneu.rt.plausibility import Plausibility
from pneu.rt.program import ABORTED, FAULTED, ProgramPlayer, SharedProgram
from pneu.rt.safety import SafetyMonitor, watchdog_gap_bound_s
from pneu.rt.states import ALLOWED, LATCHED, MARGIN_NAMES, MOVING, TRANSITIONS, Cmd, Fault, PathResult, Refusal, State
from pneu.hal.base import HalFault
from pneu.errors import ConfigError

_ST = shm.STATUS_SLOT
IDLE_GC_S = 5.0
START_TOLERANCE_MM = 2.0
# virtual clock: wall time a path may wait for its next streamed samples before the underrun trips (the API
# streams ahead in ms; a silent streamer seconds long is stuck, and a test must end, not hang)
VIRTUAL_STREAM_WAIT_S = 5.0


def log(msg: str) -> None:
    print(f"pneud[loop]: {msg}", file=sys.stderr, flush=True)


class RtLoop:
    def __init__(self, cfg, kin, shared: shm.Shared, hal, controller, virtual: bool):
        self.cfg = cfg
        self.sh = shared
        self.hal = hal
        self.ctrl = controller
        self.virtual = virtual
        self.period_s = cfg.control.period_s
        self.period_ns = int(round(self.period_s * 1e9))
        self.spin_ns = min(int(round(cfg.daemon.spin_s * 1e9)), self.period_ns // 2)
        d = cfg.daemon
        self.late_ns = int(d.late_threshold_s * 1e9)
        self.watchdog_run = d.watchdog_late_ticks
        self.max_gap_ns = int(d.watchdog_max_gap_s * 1e9)
        if getattr(hal, "physical", False):
            # on the real cards the stall a piston may drift through is bounded by physics, whatever the
            # config says (docs/security-derivations.md, "Watchdog"); a simulated rig keeps the configured
            # gap, which a shared VM's descheduling needs
            bound_s, _ = watchdog_gap_bound_s(cfg)
            if bound_s < d.watchdog_max_gap_s:
                self.max_gap_ns = int(bound_s * 1e9)
                log(f"watchdog gap {bound_s * 1e3:.1f} ms on the real cards (the configured "
                    f"{d.watchdog_max_gap_s * 1e3:g} ms exceeds what a stalled piston may drift through)")
        self.plaus_max_dt_s = 1.5 * self.period_s
        self.dt_s = self.period_s
        self.ramp_s = cfg.motion.pause_ramp_s
        self.move_speed = cfg.motion.move_speed_mm_s
        self.centre_v = cfg.valves.centre_v
        self.safety = SafetyMonitor(cfg)
        shared.status[_ST["fe_min_mm"]] = self.safety.fe_min_mm
        self.plaus = Plausibility(cfg)  # fast sensor/valve plausibility on a job's path
        m0 = _ST["margin_" + MARGIN_NAMES[0]]
        self.plaus.worst = shared.status[m0:m0 + len(MARGIN_NAMES)]  # the path's worst margins, for the summary
        self.homing = Homing(cfg)
        self.move = SmoothMove()
        self.program = ProgramPlayer(cfg)  # identification programs (pneu.rt.program), READY only
        park_p = np.array([cfg.bed.centre_x_mm, cfg.bed.centre_y_mm, cfg.bed.z_mm + cfg.homing.park_height_mm])
        self.park_q = np.asarray(kin.inverse_pistons(park_p), dtype=float)
        self.backoff_q = np.zeros(3)
        self.backoff_lo_mm = cfg.limits.soft_min_y_mm + 5.0
        self.backoff_hi_mm = cfg.limits.soft_max_y_mm - 5.0
        self.backoff_speed = 0.25 * cfg.homing.speed_mm_s
        self.breakaway_mm = cfg.homing.lead_mm + 2.0  # FERROR allowance while easing off the stops
        self.centre = np.full(3, self.centre_v)
        self.u = np.full(3, self.centre_v)
        self.u_prev = np.full(3, self.centre_v)
        self.q_ref = np.zeros(3)
        self.qd_ref = np.zeros(3)
        self.qdd_ref = np.zeros(3)
        self.hold = np.zeros(3)
        self.last_compute_us = 0
        self.plaus_checked = False  # the plausibility checks ran this tick (their margins go to telemetry)
        self.state = State.SAFE  # the one assignment outside _enter: where every machine starts
        self._commands = self._command_table()
        self.homed = False
        self.post_home = False
        self.leaving_stop = False
        self.extrude = False
        self.stop = False
        # path following
        self.traj_active = False
        self.stream_wait_s = 0.0  # virtual clock: wall time waited for streamed samples (_awaiting_samples)
        self.traj_id = 0
        self.index = 0.0
        self.rate = 0.0
        self.rate_dot = 0.0
        self.override = 1.0
        self.aborting = False
        self.r0, self.r1, self.r_t, self.r_T = 0.0, 0.0, 0.0, 0.0
        self.layer = -1.0
        self.segment = -1.0
        # statistics
        self.tick = 0
        self.read_ns = 0
        self.late_run = 0
        self.t_s = 0.0
        self.idle_s = 0.0

    # ------------------------------------------------------------------ helpers
    def _status(self, name, value):
        self.sh.status[_ST[name]] = value

    def _trip(self, code: int, axis: int = -1, value: float = 0.0, limit: float = 0.0, rule: int = 0,
              chamber: int = -1) -> None:
        """FAULT: outputs safe in this very tick, cause kept in status, path (if any) ended as faulted."""
        try:
            self.hal.safe()
        finally:
            self.u[:] = self.centre_v
            self.extrude = False
            st = self.sh.status
            st[_ST["fault_code"]], st[_ST["fault_axis"]] = code, axis
            st[_ST["fault_value"]], st[_ST["fault_limit"]] = value, limit
            st[_ST["fault_rule"]], st[_ST["fault_chamber"]] = rule, chamber
            st[_ST["fault_count"]] += 1
            st[_ST["fault_seq"]] = self.sh.ctl[shm.CTL_TEL_HEAD]  # this tick's row, written after the trip
            if self.traj_active:
                self._end_path(PathResult.FAULTED)
            self.program.stop(FAULTED)
            self._enter(State.FAULT)
            if code in (Fault.ENCODER_JUMP, Fault.ENCODER_FROZEN, Fault.HAL, Fault.HOMING):
                self._set_homed(False)  # the zero can no longer be trusted
            from pneu.rt.states import fault_message
            log(f"FAULT: {fault_message(code, axis, value, limit, rule, chamber)} (tick {self.tick}, "
                f"{self.dt_s * 1e3:.2f} ms after the previous one)")

    def _enter(self, state: State) -> bool:
        """Every change of the machine state goes through here and the TRANSITIONS table; a change the
        table does not list is refused (False) and logged: a command's effect that arrives in a state it
        no longer fits (an emergency stop between the end of homing and the park move) never moves on."""
        if state not in TRANSITIONS[self.state]:
            log(f"refused state change {self.state.name} -> {state.name}")
            return False
        self.state = state
        return True

    def _set_homed(self, homed: bool) -> None:
        self.homed = homed
        self._status("homed", 1.0 if homed else 0.0)

    def _end_path(self, result: PathResult) -> None:
        self.traj_active = False
        self.aborting = False
        self.sh.ctl[shm.CTL_DONE_RESULT] = result
        self.sh.ctl[shm.CTL_DONE_ID] = self.traj_id

    def _ramp_to(self, target: float) -> None:
        """Start a smooth change of the path rate r to ``target`` (smoothstep, C1, duration ~ |dr|)."""
        self.r0, self.r1 = self.rate, target
        self.r_t = 0.0
        self.r_T = max(self.period_s, self.ramp_s * abs(target - self.rate))

    def _ramp(self, dt_s: float) -> None:
        if self.r_T <= 0.0:
            self.rate_dot = 0.0
            return
        self.r_t += dt_s
        s = self.r_t / self.r_T
        if s >= 1.0:
            self.rate, self.rate_dot, self.r_T = self.r1, 0.0, 0.0
            return
        dr = self.r1 - self.r0
        self.rate = self.r0 + dr * s * s * (3.0 - 2.0 * s)
        self.rate_dot = dr * 6.0 * s * (1.0 - s) / self.r_T

    def _hold_here(self, q) -> None:
        self.hold[:] = q
        self.q_ref[:] = q
        self.qd_ref[:] = 0.0
        self.qdd_ref[:] = 0.0
        self.move.active = False

    def adopt_zero(self, zero_counts) -> None:
        """Take a known encoder zero instead of homing (headless runs on a simulated rig whose zero is known,
        :mod:`pneu.rt.headless`): what the end of homing does, without the ease-off and park moves. Sets
        the zero, reads one sample, marks the loop homed, holds where the pistons are and resets the
        controller from that sample (bumpless), state READY. Only between ticks of an in-process loop."""
        self.hal.set_zero(zero_counts)
        fb = self.hal.read()
        self._set_homed(True)
        self.safety.reset()  # positions jump by the new zero: not an encoder jump
        self._hold_here(fb.pistons_mm)
        self.ctrl.reset(fb)
        self.u[:] = self.centre_v
        self._enter(State.READY)
        self._status("state", self.state)

    def start_program(self, program):
        """Start an identification program (pneu.rt.program) from READY, between ticks; returns its
        recording."""
        self.move.active = False
        return self.program.start(program, self.hal.feedback)

    def _program_reference(self, fb) -> int:
        code = self.program.reference(fb, self.q_ref, self.qd_ref, self.qdd_ref)
        if not self.program.active:  # ended on its stop travel: hold here
            self._program_ended(fb)
        return code

    def _program_drive(self, fb) -> None:
        self.program.drive(fb, self.u, self.t_s)
        if not self.program.active:  # its last tick: hold here from the next one
            self._program_ended(fb)

    def _program_ended(self, fb) -> None:
        """Hold where the pistons are; the controller restarts bumplessly only if some axis ran open loop
        (its integrators and filters saw commands it did not give); a closed-loop program chains on."""
        self._hold_here(fb.pistons_mm)
        if self.program.program.open_loop.any():
            self.ctrl.reset(fb)

    # ------------------------------------------------------------------ commands
    def _command(self, fb) -> None:
        ctl = self.sh.ctl
        seq = int(ctl[shm.CTL_CMD_SEQ])
        try:
            cmd = Cmd(int(ctl[shm.CTL_CMD_CODE]))
        except ValueError:
            ctl[shm.CTL_CMD_RESULT] = Refusal.BAD_ARGS
            ctl[shm.CTL_CMD_ACK] = seq
            return
        ctl[shm.CTL_CMD_RESULT] = self._apply(cmd, fb)
        self.sh.status[_ST["state"]] = self.state  # the reply reads the state the command produced
        ctl[shm.CTL_CMD_ACK] = seq

    def _apply(self, cmd: Cmd, fb) -> int:
        """Execute one mailbox command (its Refusal code). SHUTDOWN and ESTOP are taken in every state;
        any other command only where ALLOWED lists it for the present state."""
        if cmd is Cmd.SHUTDOWN:
            self.stop = True
            return Refusal.OK
        if cmd is Cmd.ESTOP:
            return self._cmd_estop()
        if cmd not in ALLOWED[self.state]:
            return Refusal.WRONG_STATE
        return self._commands[cmd](fb, self.sh.args)

    def _command_table(self) -> dict:
        return {Cmd.RESET: self._cmd_reset, Cmd.OVERRIDE: self._cmd_override, Cmd.HOME: self._cmd_home,
                Cmd.ENABLE: self._cmd_enable, Cmd.DISABLE: self._cmd_disable, Cmd.MOVE: self._cmd_move,
                Cmd.START: self._cmd_start, Cmd.PAUSE: self._cmd_pause, Cmd.RESUME: self._cmd_resume,
                Cmd.ABORT: self._cmd_abort, Cmd.PROGRAM: self._cmd_program,
                Cmd.CONTROLLER_VALUES: self._cmd_controller_values}

    def _cmd_estop(self) -> int:
        self.hal.safe()
        self.u[:] = self.centre_v
        self.extrude = False
        if self.traj_active:
            self._end_path(PathResult.FAULTED)
        self.program.stop(FAULTED)
        self._enter(State.ESTOP)
        self.sh.status[_ST["estop_count"]] += 1
        log("ESTOP")
        return Refusal.OK

    def _cmd_reset(self, fb, args) -> int:
        for k in ("fault_code", "fault_axis", "fault_value", "fault_limit", "fault_rule", "fault_chamber"):
            self._status(k, -1.0 if k in ("fault_axis", "fault_chamber") else 0.0)
        self._enter(State.SAFE)
        self.safety.reset()  # the trip tick's sample was never accepted: start the checks afresh
        self.plaus.reset()
        return Refusal.OK

    def _cmd_override(self, fb, args) -> int:
        r = float(args[0])
        if not (0.05 <= r <= 1.0):
            return Refusal.BAD_ARGS
        self.override = r
        self._status("override", r)
        if self.state is State.PRINTING and not self.aborting:
            self._ramp_to(r)
        return Refusal.OK

    def _cmd_home(self, fb, args) -> int:
        self._set_homed(False)
        self.safety.reset()
        self.homing.start(fb)
        self._enter(State.HOMING)
        log("homing started")
        return Refusal.OK

    def _cmd_enable(self, fb, args) -> int:
        if not self.homed:
            return Refusal.NOT_HOMED
        if self.state is State.SAFE:
            self._hold_here(fb.pistons_mm)
            self.ctrl.reset(fb)  # bumpless: integrators and filters start from the present state
            self._enter(State.READY)
        return Refusal.OK

    def _cmd_disable(self, fb, args) -> int:
        self.hal.safe()
        self.extrude = False
        self._enter(State.SAFE)
        return Refusal.OK

    def _cmd_move(self, fb, args) -> int:
        if self.program.active:
            return Refusal.WRONG_STATE
        target = args[0:3]
        if not np.isfinite(target).all():
            return Refusal.BAD_ARGS
        self.move.start(self.q_ref, target, self.move_speed)
        return Refusal.OK

    def _cmd_start(self, fb, args) -> int:
        if self.program.active:
            return Refusal.WRONG_STATE
        ctl = self.sh.ctl
        if int(args[0]) != int(ctl[shm.CTL_TRAJ_ID]) or ctl[shm.CTL_TRAJ_TOTAL] < 2 or ctl[shm.CTL_TRAJ_WRITTEN] < 2:
            return Refusal.BAD_ARGS
        first = self.sh.traj[0, 0:3]
        if np.abs(first - self.q_ref).max() > START_TOLERANCE_MM or self.move.active:
            return Refusal.NOT_AT_START
        self.traj_id = int(args[0])
        self.plaus.worst[:] = 0.0
        self.traj_active = True
        self.aborting = False
        self.index = 0.0
        self.rate, self.r_T, self.rate_dot = self.override, 0.0, 0.0
        self._enter(State.PRINTING)
        self._status("traj_id", self.traj_id)
        return Refusal.OK

    def _cmd_program(self, fb, args) -> int:
        """Play the program in pneud's shared channel (pneu.rt.program.SharedProgram; the API process
        validated it): homed, READY with nothing moving, its first closed-loop references where the loop
        holds now. It records into the channel; status program_seq/k/n/result report its progress."""
        if not self.homed:
            return Refusal.NOT_HOMED
        if self.traj_active or self.move.active or self.program.active or self.sh.prog_n == 0:
            return Refusal.WRONG_STATE
        try:
            prg = SharedProgram(self.cfg, self.sh.prog, self.sh.prog_hdr)
        except ConfigError:
            return Refusal.BAD_ARGS
        closed = prg.open_loop[0] < 0.5
        if (np.abs(prg.q_ref_mm[0] - self.q_ref)[closed] > START_TOLERANCE_MM).any():
            return Refusal.NOT_AT_START
        st = self.sh.status
        st[_ST["program_seq"]] = float(args[0])
        st[_ST["program_n"]] = prg.n
        st[_ST["program_k"]] = 0.0
        self.program.start(prg, fb, self.sh.prog_rec)
        st[_ST["program_result"]] = self.program.rec.result
        return Refusal.OK

    def _cmd_controller_values(self, fb, args) -> int:
        """Replace the controller's parameter arrays in place from the shared block (args: how many
        parameters, pneumatic-model values): the identification's verification switches between nominal and
        identified values between programs. Only with nothing moving; the controller restarts bumplessly."""
        ctrl = self.ctrl
        n_par, n_pn = int(args[0]), int(args[1])
        if (self.traj_active or self.move.active or self.program.active or not hasattr(ctrl, "params")
                or n_par != ctrl.params.shape[0] or n_pn != ctrl.model.pneumatics.shape[0]
                or n_par + n_pn + 6 > shm.CTRL_VALS_N):
            return Refusal.WRONG_STATE if not hasattr(ctrl, "params") or self.program.active else Refusal.BAD_ARGS
        v = self.sh.ctrl_vals
        if not np.isfinite(v[:n_par + n_pn + 6]).all():
            return Refusal.BAD_ARGS
        ctrl.params[:] = v[:n_par]
        ctrl.model.pneumatics[:] = v[n_par:n_par + n_pn]
        ctrl.null_offset_v[:] = v[n_par + n_pn:n_par + n_pn + 3]
        ctrl.dead_band[:] = v[n_par + n_pn + 3:n_par + n_pn + 6]  # a view into params: after them
        ctrl.reset(fb)
        if hasattr(ctrl, "reset_adaptation"):  # each verification trial from the same adaptation state
            ctrl.reset_adaptation()
        self._hold_here(fb.pistons_mm)
        return Refusal.OK

    def _cmd_pause(self, fb, args) -> int:
        if self.state is State.PRINTING:
            self._ramp_to(0.0)
            self._enter(State.PAUSED)
        return Refusal.OK

    def _cmd_resume(self, fb, args) -> int:
        self._ramp_to(self.override)
        self._enter(State.PRINTING)
        return Refusal.OK

    def _cmd_abort(self, fb, args) -> int:
        st = self.state
        if st is State.HOMING:
            self.hal.safe()
            self._enter(State.SAFE)
        elif st is State.READY and self.program.active:
            self.program.stop(ABORTED)
            self._program_ended(fb)  # hold where the pistons are; bumpless restart after open-loop axes
        elif st is State.READY:
            self._hold_here(self.q_ref)
        else:
            self.aborting = True
            self.extrude = False
            self._ramp_to(0.0)
        return Refusal.OK

    # ------------------------------------------------------------------ references
    def _path_reference(self, dt_s: float) -> int:
        """Sample the shared path ring at the fractional index; returns a fault code (underrun) or 0."""
        ctl = self.sh.ctl
        total = int(ctl[shm.CTL_TRAJ_TOTAL])
        written = int(ctl[shm.CTL_TRAJ_WRITTEN])
        self._ramp(dt_s)
        self.index += self.rate * dt_s / self.period_s
        last = total - 1
        if self.index >= last:
            self.index = float(last)
        k = int(self.index)
        k1 = k + 1 if k < last else k
        if k1 >= written:
            return Fault.UNDERRUN
        traj = self.sh.traj
        a = kernels.sample_path(traj, k, k1, self.index - k, self.rate, self.rate_dot, self.q_ref, self.qd_ref,
                             self.qdd_ref)
        r = self.rate
        # tags are not interpolated: layer, segment and extruder come from the sample at or before the index
        self.layer, self.segment = float(traj[a, 10]), float(traj[a, 11])
        self.extrude = traj[a, 9] > 0.5 and r > 0.2 * self.override and not self.aborting and self.state is State.PRINTING
        if self.index >= last:
            self._end_path(PathResult.REACHED_END)
            self._hold_here(self.q_ref)
            self.extrude = False
            self._enter(State.READY)
        elif self.rate == 0.0 and self.r_T == 0.0:
            self.qd_ref[:] = 0.0
            self.qdd_ref[:] = 0.0
            if self.aborting:
                self._end_path(PathResult.ABORTED)
                self._hold_here(self.q_ref)
                self._enter(State.READY)
        return 0

    # ------------------------------------------------------------------ one tick
    def step(self, dt_s: float, late_ns: int) -> None:
        """One tick: read, command, reference, controller, checks, write, telemetry (the module's order)."""
        sh = self.sh
        self.dt_s = dt_s
        self.plaus_checked = False
        t0 = time.perf_counter_ns()
        try:
            fb = self.hal.read()
        except HalFault as exc:
            log(f"HAL fault on read: {exc}")
            if self.state is not State.FAULT:
                self._trip(Fault.HAL)
            return
        self.read_ns = time.perf_counter_ns() - t0
        if sh.ctl[shm.CTL_CMD_SEQ] != sh.ctl[shm.CTL_CMD_ACK]:
            self._command(fb)
        if self.post_home:
            self._after_homing(fb)
        st = self.state
        code, closed_loop = self._reference(st, fb, dt_s)
        if code == 0 and closed_loop:
            self.u[:] = self.ctrl.step(fb, self.q_ref, self.qd_ref, self.qdd_ref, dt_s)
            if self.program.active:
                self._program_drive(fb)
        elif st not in MOVING:
            self.u[:] = self.centre_v
            self.extrude = False
        monitor = self.safety  # which checker tripped (its axis/value/limit go to the status)
        if code == 0 and not self.post_home and self.state not in LATCHED:  # a latched trip is not re-tripped
            code, monitor = self._checks(fb, dt_s, closed_loop)
        self._output(code, monitor)
        if self.program.rec is not None and self.sh.prog_n:  # pneud's program channel: progress and result
            self.sh.status[_ST["program_k"]] = self.program.rec.count
            self.sh.status[_ST["program_result"]] = self.program.rec.result
        self.u_prev[:] = self.u
        t1 = time.perf_counter_ns()
        compute_us = (t1 - t0) // 1000
        self._record(fb, late_ns, compute_us)

    def _after_homing(self, fb) -> None:
        """The tick after homing found the zero: hold, READY, then ease off the end stops slowly (the seals
        stick there: LuGre breakaway, PLANT.md 2) before the park move at the normal speed."""
        self.post_home = False
        if not self._enter(State.READY):
            return
        self._hold_here(fb.pistons_mm)
        self.ctrl.reset(fb)
        np.clip(self.q_ref, self.backoff_lo_mm, self.backoff_hi_mm, out=self.backoff_q)
        self.move.start(self.q_ref, self.backoff_q, self.backoff_speed)
        self.leaving_stop = True

    def _reference(self, st: State, fb, dt_s: float) -> tuple[int, bool]:
        """This tick's reference for state ``st``: (fault code, whether the controller closes the loop)."""
        if st is State.HOMING:
            res = self.homing.update(fb, dt_s, self.u)
            if res == DONE:
                self.hal.set_zero(self.homing.upper_counts)  # y = 0 at the upper stops
                self._set_homed(True)
                for i, k in enumerate(("stroke_a", "stroke_b", "stroke_c")):
                    self._status(k, self.homing.measured_stroke_mm[i])
                self.safety.reset()  # positions jump by the new zero: not an encoder jump
                self.post_home = True
                self.u[:] = self.centre_v
                log("homed: zero counts " + ", ".join(str(int(c)) for c in self.homing.upper_counts))
            elif res == FAILED:
                return Fault.HOMING, False
            return 0, False
        if st is State.READY:
            if self.program.active:
                code = self._program_reference(fb)
                return code, code == 0
            if self.move.active:
                if not self.move.sample(dt_s, self.q_ref, self.qd_ref, self.qdd_ref) and self.leaving_stop:
                    self.leaving_stop = False
                    self.move.start(self.q_ref, self.park_q, self.move_speed)
            return 0, True
        if st is State.PRINTING or st is State.PAUSED:
            code = self._path_reference(dt_s)
            return code, code == 0
        return 0, False

    def _checks(self, fb, dt_s: float, closed_loop: bool):
        """Sensors in every state; following error and soft limits in closed loop on a homed rig (while
        easing off the stops homing ended on, no soft limits and FERROR widened for the breakaway); the
        plausibility checks on a job's path. Returns (fault code, the monitor that found it)."""
        track = closed_loop and self.homed
        leaving = self.leaving_stop
        code = self.safety.check(fb, dt_s, self.q_ref, self.qd_ref, track, not leaving,
                                 self.breakaway_mm if leaving else 0.0)
        if code == 0 and track and self.traj_active:
            # on the job's path only (PRINTING/PAUSED): the regime the thresholds were measured in;
            # homing, the easing off the stops and the park move have other transients. After a late
            # tick (a stall the watchdog tolerates) the windows of nominal periods no longer hold:
            # the checks start afresh from this sample (FERROR and the sensor checks stay on)
            if dt_s > self.plaus_max_dt_s and self.plaus.have_prev:
                self.plaus.reset()
            self.plaus_checked = True
            return self.plaus.check(fb, self.u_prev, fb.pistons_mm, self.q_ref, self.qd_ref, dt_s), self.plaus
        if self.plaus.have_prev:
            self.plaus.reset()  # each path starts the checks afresh
        return code, self.safety

    def _output(self, code: int, monitor) -> None:
        """Trip on ``code`` (outputs safe in this tick), else write the command while the machine may move,
        and centred outputs otherwise (so a virtual-clock plant keeps advancing while nothing moves)."""
        if code:
            if code == Fault.HOMING:
                self._trip(code, self.homing.fail_axis, self.homing.fail_value, self.homing.fail_reason)
            elif code == Fault.UNDERRUN:
                self._trip(code, -1, self.index, float(self.sh.ctl[shm.CTL_TRAJ_WRITTEN]))
            elif code == Fault.PROGRAM_BOUND:
                p = self.program
                self._trip(code, p.axis, p.value, p.limit)
            else:
                self._trip(code, monitor.axis, monitor.value, monitor.limit, monitor.rule, monitor.chamber)
        elif self.state in MOVING:
            try:
                self.hal.write(self.u, self.extrude)
            except HalFault as exc:
                log(f"HAL fault on write: {exc}")
                self._trip(Fault.HAL)
        else:
            try:
                self.hal.write(self.centre, False)
            except Exception:
                self.hal.safe()

    def _record(self, fb, late_ns: int, compute_us: int) -> None:
        sh = self.sh
        head = int(sh.ctl[shm.CTL_TEL_HEAD])
        kernels.record(sh.tel, head, sh.status, sh.hist_compute, self.q_ref, self.qd_ref, fb.pistons_mm,
                    fb.pressures_bar, self.u, self.t_s, float(self.state), 1.0 if self.extrude else 0.0,
                    self.layer, self.segment, self.index if self.traj_active else -1.0, late_ns * 1e-3,
                    float(compute_us), self.read_ns * 1e-3, float(self.tick), self.index, self.rate,
                    float(self.homing.step) if self.state is State.HOMING else -1.0,
                    1.0 if (self.move.active or self.post_home) else 0.0, self.plaus.margins, self.plaus_checked)
        sh.ctl[shm.CTL_TEL_HEAD] = head + 1  # published after the row is in place
        self.last_compute_us = compute_us

    # ------------------------------------------------------------------ timing
    def _account_lateness(self, late_ns: int, gap_ns: int) -> None:
        sh = self.sh
        st = sh.status
        us = late_ns // 1000
        sh.hist_late[us if us < shm.HIST_BINS else shm.HIST_BINS - 1] += 1
        if late_ns > st[_ST["max_late_us"]] * 1000:
            st[_ST["max_late_us"]] = late_ns * 1e-3
        if gap_ns > st[_ST["max_gap_us"]] * 1000:
            st[_ST["max_gap_us"]] = gap_ns * 1e-3
        if late_ns > self.late_ns:
            self.late_run += 1
            st[_ST["late_ticks"]] += 1
            if self.late_run > st[_ST["late_run_max"]]:
                st[_ST["late_run_max"]] = self.late_run
        else:
            self.late_run = 0
        st[_ST["late_run"]] = self.late_run
        if self.state in MOVING:
            if self.late_run >= self.watchdog_run:
                self._trip(Fault.WATCHDOG_LATE, -1, self.late_run, self.watchdog_run)
            elif gap_ns > self.max_gap_ns and self.tick > 1:
                self._trip(Fault.WATCHDOG_GAP, -1, gap_ns * 1e-9, self.max_gap_ns * 1e-9)
                # tell a scheduling stall (late wake-up) from a slow tick (compute) in the log
                log(f"watchdog detail: woke {late_ns / 1e3:.0f} us late, previous tick computed in "
                    f"{self.last_compute_us:.0f} us of which hal.read {self.read_ns / 1e3:.0f} us")

    def _awaiting_samples(self) -> bool:
        """Virtual clock only: the path plays on into samples the API has not streamed into the ring yet.
        Virtual time then waits for them (a short sleep, the tick not taken), as real time cannot: a
        virtual loop runs tens of times faster than real time and would otherwise outrun any streamer. A
        streamer silent for ``VIRTUAL_STREAM_WAIT_S`` of wall time lets the tick run into its underrun."""
        if not self.traj_active or self.state not in (State.PRINTING, State.PAUSED):
            self.stream_wait_s = 0.0
            return False
        ctl = self.sh.ctl
        written, total = int(ctl[shm.CTL_TRAJ_WRITTEN]), int(ctl[shm.CTL_TRAJ_TOTAL])
        ahead = int(self.index + max(self.rate, 0.0) * 2.0) + 2  # this tick's index and its interpolation partner
        if written >= total or ahead < written or self.stream_wait_s >= VIRTUAL_STREAM_WAIT_S:
            self.stream_wait_s = 0.0
            return False
        time.sleep(0.0005)
        self.stream_wait_s += 0.0005
        return True

    def step_virtual(self) -> None:
        """One tick on the virtual clock: time advances by exactly one period, no sleep, no lateness
        (``run`` in virtual mode, and :func:`pneu.rt.headless.run_headless` stepping in-process)."""
        self.t_s += self.period_s
        self.step(self.period_s, 0)
        self.tick += 1
        self.sh.status[_ST["elapsed_s"]] = self.t_s

    def run(self) -> None:
        sh = self.sh
        st = sh.status
        st[_ST["period_s"]] = self.period_s
        st[_ST["virtual"]] = 1.0 if self.virtual else 0.0
        st[_ST["override"]] = self.override
        st[_ST["fault_axis"]] = -1
        sh.ctl[shm.CTL_RT_RUNNING] = 1
        period_ns = self.period_ns
        start_ns = linux.monotonic_ns()
        deadline = start_ns + period_ns
        prev_wake = start_ns
        while not self.stop and not sh.ctl[shm.CTL_STOP]:
            if self.virtual:
                if self._awaiting_samples():
                    continue
                dt_s = self.period_s
                self.step_virtual()
            else:
                linux.wait_until_ns(deadline, self.spin_ns)
                wake = linux.monotonic_ns()
                late_ns = wake - deadline
                gap_ns = wake - prev_wake
                dt_s = gap_ns * 1e-9  # the controller integrates over the real elapsed time
                self.dt_s = dt_s  # before the watchdog may trip on it (its log line gives the gap)
                prev_wake = wake
                self.t_s = (wake - start_ns) * 1e-9
                self._account_lateness(late_ns, gap_ns)
                self.step(dt_s, late_ns)
                deadline += period_ns
                behind = linux.monotonic_ns() - deadline
                if behind > 0:  # whole periods already missed: skip them (counted), never burst-run
                    skipped = behind // period_ns + 1
                    st[_ST["missed_ticks"]] += skipped
                    deadline += skipped * period_ns
                self.tick += 1
                st[_ST["elapsed_s"]] = self.t_s
            if self.state is State.SAFE or self.state in LATCHED:
                self.idle_s += dt_s
                if self.idle_s >= IDLE_GC_S:  # nothing moves: a collection cannot hurt anyone now
                    self.idle_s = 0.0
                    gc.collect()
            else:
                self.idle_s = 0.0
