"""Bounded measurement programs played by the loop (identification, pneu.identify; docs/identify.md).

A :class:`Program` is a fixed table of ticks. Per tick and per axis it holds either a piston reference
(closed loop: the controller follows it under the usual following-error watch) or a valve command in volts
(open loop: the controller's output on that axis is replaced). Everything a program may do is checked once
when it is built, before anything moves:

- at most ``MAX_PROGRAM_S`` of ticks (a step of the identification is bounded in time);
- every closed-loop reference inside the program's window, the window inside the soft limits;
- closed-loop reference speeds within ``limits.max_joint_speed_mm_s``;
- valve commands within the valve's range.

While it plays (:class:`ProgramPlayer`, owned by :class:`pneu.rt.loop.RtLoop`, READY state only), every
tick also checks what open loop cannot promise: each piston inside the window and no open-loop piston
faster than the program's speed bound (a 10-tick difference of the encoder). A closed-loop axis is
watched as on a print, by the following-error check around its reference (whose speed was bounded when
the program was built): a sticking seal's slip takes a piston past the joint speed limit for a few ms in
closed loop (252 mm/s on a 100 mm/s friction pass, hard profile seed 1), which a print tolerates too. Either trips the loop with
``Fault.PROGRAM_BOUND`` (valves centred in that tick, as every trip). An open-loop program may end itself
early when its driven piston has travelled ``stop_travel_mm`` from where it started (a breakaway or a
valve-edge experiment is over once the piston moves); the loop then holds where the pistons are. The
loop's own checks stay on throughout: sensors in every tick, following error and soft limits on every
closed-loop axis (an open-loop axis's reference is its measured position, so its following error is
zero and the window and speed bound above watch it instead). An axis that returns from open loop to
closed loop takes its reference from where it is and blends it to the table's over ``BLEND_S`` (a
quintic, zero speed and acceleration at both ends): a pulse that pushed the piston 4 mm within its window
is then restored without a 4 mm step in the reference, which the following-error watch (3 mm at
standstill) would trip on. The blended reference lies between two points inside the window.

The player records one row per tick (time, pistons, six pressures, valve volts written) into arrays
allocated when the program starts, never per tick. :func:`run_virtual` plays one program on an
in-process loop in virtual time (headless identification); pneud plays the same programs in its loop.
"""

from __future__ import annotations

import math

import numpy as np

from pneu.config import piston_area_m2
from pneu.errors import ConfigError
from pneu.rt.states import Fault

MAX_PROGRAM_S = 60.0          # one identification step alone within 1 minute (issue 16)
BLEND_S = 0.100               # an axis back from open loop: its reference blends from where it is to the table
SPEED_WINDOW_TICKS = 10       # the speed bound's encoder difference spans this many ticks (1 um / 10 ms)

# how a program ended (ProgramPlayer.result)
RUNNING, DONE, TRAVEL, ABORTED, FAULTED = 0, 1, 2, 3, 4
RESULT_NAMES = {RUNNING: "running", DONE: "done", TRAVEL: "stopped on travel", ABORTED: "aborted",
                FAULTED: "faulted"}


class Program:
    """One bounded program (see the module doc). Arrays are (n, 3); ``open_loop[k, i]`` selects the valve
    command ``valve_v[k, i]`` instead of the reference ``q_ref_mm[k, i]``. Raises ConfigError, naming the
    tick and axis, for a program that would break a bound."""

    def __init__(self, cfg, name: str, q_ref_mm, open_loop, valve_v, window_lo_mm, window_hi_mm,
                 max_speed_mm_s: float, stop_axis: int = -1, stop_travel_mm: float = math.inf,
                 needs_supply: bool = False, release_slack_mm: float = math.inf, release_mm_per_n: float = 0.0):
        self.name = name
        self.period_s = float(cfg.control.period_s)
        self.q_ref_mm = np.ascontiguousarray(q_ref_mm, dtype=float)
        self.open_loop = np.ascontiguousarray(open_loop, dtype=bool)
        self.valve_v = np.ascontiguousarray(valve_v, dtype=float)
        n = self.q_ref_mm.shape[0]
        self.n = n
        for arr, what in ((self.open_loop, "open_loop"), (self.valve_v, "valve_v")):
            if arr.shape != (n, 3):
                raise ConfigError(f"program {name}: {what} has shape {arr.shape}, not ({n}, 3)")
        lim, val = cfg.limits, cfg.valves
        self.window_lo_mm = np.broadcast_to(np.asarray(window_lo_mm, dtype=float), (3,)).copy()
        self.window_hi_mm = np.broadcast_to(np.asarray(window_hi_mm, dtype=float), (3,)).copy()
        self.max_speed_mm_s = float(max_speed_mm_s)
        self.stop_axis = int(stop_axis)
        self.stop_travel_mm = float(stop_travel_mm)
        self.needs_supply = bool(needs_supply)
        self.release_slack_mm = float(release_slack_mm)
        self.release_mm_per_n = float(release_mm_per_n)
        if n < 2 or n * self.period_s > MAX_PROGRAM_S:
            raise ConfigError(f"program {name}: {n} ticks ({n * self.period_s:.1f} s); allowed 2 ticks to "
                              f"{MAX_PROGRAM_S:.0f} s")
        if (self.window_lo_mm < lim.soft_min_y_mm).any() or (self.window_hi_mm > lim.soft_max_y_mm).any():
            raise ConfigError(f"program {name}: window {self.window_lo_mm.tolist()}..{self.window_hi_mm.tolist()} mm "
                              f"leaves the soft limits {lim.soft_min_y_mm}..{lim.soft_max_y_mm} mm")
        if not 0.0 < self.max_speed_mm_s <= lim.max_joint_speed_mm_s:
            raise ConfigError(f"program {name}: speed bound {self.max_speed_mm_s} mm/s outside 0..limits."
                              f"max_joint_speed_mm_s = {lim.max_joint_speed_mm_s}")
        closed = ~self.open_loop
        outside = closed & ((self.q_ref_mm < self.window_lo_mm) | (self.q_ref_mm > self.window_hi_mm)
                            | ~np.isfinite(self.q_ref_mm))
        if outside.any():
            k, i = np.argwhere(outside)[0]
            raise ConfigError(f"program {name}: reference {self.q_ref_mm[k, i]:.3f} mm at tick {k} axis {'ABC'[i]} "
                              f"is outside its window")
        # reference velocity and acceleration by central differences (closed-loop axes only use them)
        self.qd_ref_mm_s = np.gradient(self.q_ref_mm, self.period_s, axis=0)
        self.qdd_ref_mm_s2 = np.gradient(self.qd_ref_mm_s, self.period_s, axis=0)
        fast = closed & (np.abs(self.qd_ref_mm_s) > self.max_speed_mm_s * (1.0 + 1e-9))
        if fast.any():
            k, i = np.argwhere(fast)[0]
            raise ConfigError(f"program {name}: reference speed {self.qd_ref_mm_s[k, i]:.1f} mm/s at tick {k} "
                              f"axis {'ABC'[i]} exceeds the bound {self.max_speed_mm_s:.1f} mm/s")
        bad = self.open_loop & ((self.valve_v < val.min_v) | (self.valve_v > val.max_v) | ~np.isfinite(self.valve_v))
        if bad.any():
            k, i = np.argwhere(bad)[0]
            raise ConfigError(f"program {name}: valve command {self.valve_v[k, i]} V at tick {k} axis {'ABC'[i]} "
                              f"outside {val.min_v}..{val.max_v} V")
        if self.stop_axis >= 3:
            raise ConfigError(f"program {name}: stop axis {self.stop_axis} (use 0..2 or -1)")
        if not (self.release_slack_mm > 0.0 and math.isfinite(self.release_mm_per_n) and self.release_mm_per_n >= 0.0):
            raise ConfigError(f"program {name}: release on travel {self.release_slack_mm} mm + "
                              f"{self.release_mm_per_n} mm/N (use a slack > 0, a compliance >= 0)")

    @property
    def duration_s(self) -> float:
        return self.n * self.period_s


# pneud's shared program channel (pneu.rt.shm ``prog``, ``prog_rec``, ``prog_hdr``): the API process
# validates a Program and writes its table; the loop plays it from there without copying or checking it
# per sample again (that would stall a real-time tick), only the header's bounds against its own config.
TABLE_COLUMNS = 15   # q_ref (3), qd_ref (3), qdd_ref (3), open loop (3, 0/1), valve_v (3)
REC_COLUMNS = 14     # t_s, q_mm (3), p_bar (3 x 2, row-major), u_v (3), released (bit i: axis i's pulse was cut)
HDR = {"n": 0, "lo": 1, "hi": 4, "max_speed": 7, "stop_axis": 8, "stop_travel": 9, "needs_supply": 10,
       "release_slack": 11, "release_per_n": 12}
HDR_N = 16


def write_shared(program: "Program", table: np.ndarray, hdr: np.ndarray) -> None:
    """Put a validated program into pneud's shared channel (API side, before Cmd.PROGRAM)."""
    n = program.n
    if n > table.shape[0]:
        raise ConfigError(f"program {program.name}: {n} ticks, the channel holds {table.shape[0]}")
    table[:n, 0:3] = program.q_ref_mm
    table[:n, 3:6] = program.qd_ref_mm_s
    table[:n, 6:9] = program.qdd_ref_mm_s2
    table[:n, 9:12] = program.open_loop
    table[:n, 12:15] = program.valve_v
    hdr[:] = 0.0
    hdr[HDR["lo"]:HDR["lo"] + 3] = program.window_lo_mm
    hdr[HDR["hi"]:HDR["hi"] + 3] = program.window_hi_mm
    hdr[HDR["max_speed"]] = program.max_speed_mm_s
    hdr[HDR["stop_axis"]] = program.stop_axis
    hdr[HDR["stop_travel"]] = program.stop_travel_mm
    hdr[HDR["needs_supply"]] = 1.0 if program.needs_supply else 0.0
    hdr[HDR["release_slack"]] = program.release_slack_mm
    hdr[HDR["release_per_n"]] = program.release_mm_per_n
    hdr[HDR["n"]] = n  # last: the loop reads n to know a program is there


class SharedProgram:
    """A program the loop plays from the shared channel (views, nothing copied). Only the header is
    checked here, in O(1): length within the channel, window inside the soft limits, speed bound within the
    joint limit (the samples were checked by :class:`Program` in the API process; the player's window and
    speed checks and the loop's own checks run on every tick regardless)."""

    def __init__(self, cfg, table: np.ndarray, hdr: np.ndarray):
        lim = cfg.limits
        n = int(hdr[HDR["n"]])
        self.name = "pneud program"
        self.period_s = float(cfg.control.period_s)
        if not 2 <= n <= table.shape[0] or n * self.period_s > MAX_PROGRAM_S + 1e-9:
            raise ConfigError(f"program of {n} ticks")
        self.n = n
        self.q_ref_mm = table[:n, 0:3]
        self.qd_ref_mm_s = table[:n, 3:6]
        self.qdd_ref_mm_s2 = table[:n, 6:9]
        self.open_loop = table[:n, 9:12]
        self.valve_v = table[:n, 12:15]
        self.window_lo_mm = hdr[HDR["lo"]:HDR["lo"] + 3].copy()
        self.window_hi_mm = hdr[HDR["hi"]:HDR["hi"] + 3].copy()
        self.max_speed_mm_s = float(hdr[HDR["max_speed"]])
        self.stop_axis = int(hdr[HDR["stop_axis"]])
        self.stop_travel_mm = float(hdr[HDR["stop_travel"]])
        self.needs_supply = hdr[HDR["needs_supply"]] > 0.5
        self.release_slack_mm = float(hdr[HDR["release_slack"]])
        self.release_mm_per_n = float(hdr[HDR["release_per_n"]])
        if ((self.window_lo_mm < lim.soft_min_y_mm).any() or (self.window_hi_mm > lim.soft_max_y_mm).any()
                or not 0.0 < self.max_speed_mm_s <= lim.max_joint_speed_mm_s or self.stop_axis >= 3
                or not self.release_slack_mm > 0.0 or not 0.0 <= self.release_mm_per_n < math.inf):
            raise ConfigError("program header outside the limits")

    @property
    def duration_s(self) -> float:
        return self.n * self.period_s


class Recording:
    """What one program recorded: ``count`` rows of t_s (n,), q_mm (n, 3), p_bar (n, 3, 2), u_v (n, 3) and
    ``released`` (n, 3): the axis's open-loop command was cut in that tick (released on travel, see
    :class:`ProgramPlayer`).
    ``buf`` (n or more rows of REC_COLUMNS): record into it (pneud's shared channel) instead of new arrays."""

    def __init__(self, n: int, buf: np.ndarray | None = None):
        self.count = 0
        if buf is None:
            buf = np.zeros((n, REC_COLUMNS))
        self.buf = buf
        self.t_s = buf[:n, 0]
        self.q_mm = buf[:n, 1:4]
        self.p_bar = buf[:n, 4:10].reshape(n, 3, 2)
        self.u_v = buf[:n, 10:13]
        self.released_bits = buf[:n, 13]
        if not np.shares_memory(self.p_bar, buf):  # a reshape that copied would record into nothing
            raise RuntimeError("recording buffer layout")
        self.result = RUNNING
        self.fault = ""

    @classmethod
    def from_rows(cls, rows: np.ndarray, result: int, fault: str = "") -> "Recording":
        """A recording read back from pneud (rows of REC_COLUMNS)."""
        rec = cls(rows.shape[0], np.ascontiguousarray(rows, dtype=float))
        rec.count = rows.shape[0]
        rec.result, rec.fault = result, fault
        return rec

    @property
    def released(self) -> np.ndarray:
        bits = self.released_bits[:self.count].astype(np.int64)
        return np.stack([(bits >> i) & 1 for i in range(3)], axis=1).astype(bool)

    def arrays(self) -> dict:
        n = self.count
        return {"t_s": self.t_s[:n], "q_mm": self.q_mm[:n], "p_bar": self.p_bar[:n], "u_v": self.u_v[:n],
                "released": self.released}


class ProgramPlayer:
    """Plays one :class:`Program` inside the loop's READY state (the loop's hooks: :meth:`reference`
    before the controller, :meth:`drive` after it, :meth:`stop` from a trip or an abort).

    Release on travel: an open-loop pulse (a run of open-loop ticks of one axis) is meant to move pressures,
    not the piston. While the seal holds, the piston moves only by its presliding, the bristles' deflection
    under the change of force since the pulse began (PLANT.md 2.1-2.2: at most dF / sigma0), and by the
    coasting of the speed v0 the hold left it with when the pulse began (|v0| t, no deceleration assumed).
    Once its travel from where the pulse began exceeds ``release_slack_mm + release_mm_per_n |dF| + |v0| t``
    (dF the pressure force change A (d p_A - d p_B) since the pulse began, measured each tick), the seal has
    let go: that axis's valve goes to the centre in that tick for the rest of the pulse (its rows carry the
    ``released`` bit), the other axes and the rest of the program continue, and the program's hold takes
    the axis back at the pulse's end as after any pulse. The release centres the valve early; the window
    stays the backstop."""

    def __init__(self, cfg):
        self.period_s = float(cfg.control.period_s)
        self.area_m2 = piston_area_m2(cfg)
        self.centre_v = float(cfg.valves.centre_v)
        self.program: Program | None = None
        self.rec: Recording | None = None
        self.active = False
        self.k = 0
        self.start_q = np.zeros(3)
        self._hist = np.zeros((SPEED_WINDOW_TICKS, 3))
        self._speed = np.zeros(3)         # each piston's speed over the last SPEED_WINDOW_TICKS (mm/s)
        self.axis, self.value, self.limit = -1, 0.0, 0.0
        self.blend_ticks = max(1, int(round(BLEND_S / self.period_s)))
        self._blend_off = np.zeros(3)     # measured - table reference when the axis closed its loop again
        self._blend_k0 = np.full(3, -1)   # the tick it did; -1: no blend
        self._was_open = np.zeros(3, dtype=bool)   # the axis ran open loop in the previous tick
        self._pulse_q0 = np.zeros(3)      # where the axis's present pulse began: position (mm) ...
        self._pulse_dp0 = np.zeros(3)     # ... p_A - p_B (bar) ...
        self._pulse_v0 = np.zeros(3)      # ... the speed it had (mm/s, over the last SPEED_WINDOW_TICKS) ...
        self._pulse_k0 = np.zeros(3, dtype=np.int64)  # ... and its first tick
        self.released = np.zeros(3, dtype=bool)    # the present pulse of the axis was cut
        self.releases = 0                 # pulses cut in this program

    def start(self, program, fb, rec_buf: np.ndarray | None = None) -> Recording:
        """Start ``program`` (a :class:`Program`, or a :class:`SharedProgram` in pneud) from feedback ``fb``;
        records into ``rec_buf`` when given (pneud's shared channel)."""
        self.program = program
        self.rec = Recording(program.n, rec_buf)
        self.k = 0
        self.start_q[:] = fb.pistons_mm
        self._hist[:] = fb.pistons_mm
        self._speed[:] = 0.0
        self._blend_k0[:] = -1
        self._was_open[:] = False
        self.released[:] = False
        self.releases = 0
        self.active = True
        return self.rec

    def stop(self, result: int) -> None:
        if self.active:
            self.active = False
            self.rec.result = result

    def _bounds(self, y, k) -> int:
        """The window (every axis) and the speed bound (open-loop axes): a Fault code or 0."""
        prg = self.program
        for i in range(3):
            if y[i] < prg.window_lo_mm[i] or y[i] > prg.window_hi_mm[i]:
                self.axis, self.value = i, float(y[i])
                self.limit = float(prg.window_lo_mm[i] if y[i] < prg.window_lo_mm[i] else prg.window_hi_mm[i])
                return Fault.PROGRAM_BOUND
        if k >= SPEED_WINDOW_TICKS:
            j = k % SPEED_WINDOW_TICKS
            span_s = SPEED_WINDOW_TICKS * self.period_s
            for i in range(3):
                if not prg.open_loop[k, i]:
                    continue  # a closed-loop axis is watched as on a print: following error and soft limits
                v = abs(y[i] - self._hist[j, i]) / span_s
                if v > prg.max_speed_mm_s:
                    self.axis, self.value, self.limit = i, v, prg.max_speed_mm_s
                    return Fault.PROGRAM_BOUND
        return 0

    def _pulse(self, i, k, y, p_bar) -> None:
        """Open-loop tick of axis i: a new pulse starts here, or the present one's seal let go (release)."""
        prg = self.program
        dp = p_bar[i, 0] - p_bar[i, 1]
        if k == 0 or not prg.open_loop[k - 1, i]:
            self._pulse_q0[i], self._pulse_dp0[i], self._pulse_k0[i] = y[i], dp, k
            self._pulse_v0[i] = self._speed[i]
            self.released[i] = False
            return
        if self.released[i]:
            return
        force_n = abs(dp - self._pulse_dp0[i]) * 1e5 * self.area_m2
        coast_mm = abs(self._pulse_v0[i]) * (k - self._pulse_k0[i]) * self.period_s
        if abs(y[i] - self._pulse_q0[i]) > prg.release_slack_mm + prg.release_mm_per_n * force_n + coast_mm:
            self.released[i] = True
            self.releases += 1

    def reference(self, fb, q_ref, qd_ref, qdd_ref) -> int:
        """This tick's references (closed-loop axes) and the program's bounds; a Fault code or 0. Ends the
        program (``active`` False) after its last tick or on its stop travel."""
        prg, k = self.program, self.k
        y = fb.pistons_mm
        code = self._bounds(y, k)
        if code:
            return code
        # each piston's speed over the last SPEED_WINDOW_TICKS (a pulse starting here coasts at it)
        if k >= SPEED_WINDOW_TICKS:
            self._speed[:] = (y - self._hist[k % SPEED_WINDOW_TICKS]) / (SPEED_WINDOW_TICKS * self.period_s)
        self._hist[k % SPEED_WINDOW_TICKS] = y
        if prg.stop_axis >= 0 and abs(y[prg.stop_axis] - self.start_q[prg.stop_axis]) > prg.stop_travel_mm:
            self.stop(TRAVEL)
            return 0
        for i in range(3):
            if prg.open_loop[k, i]:
                self._pulse(i, k, y, fb.pressures_bar)
                self._was_open[i] = True
                q_ref[i], qd_ref[i], qdd_ref[i] = y[i], 0.0, 0.0
                continue
            q_ref[i], qd_ref[i], qdd_ref[i] = prg.q_ref_mm[k, i], prg.qd_ref_mm_s[k, i], prg.qdd_ref_mm_s2[k, i]
            if self._was_open[i]:  # back from open loop: blend from where it is
                self._was_open[i] = False
                self._blend_k0[i] = k
                self._blend_off[i] = y[i] - q_ref[i]
            if self._blend_k0[i] >= 0 and k - self._blend_k0[i] < self.blend_ticks:
                self._blend(i, k, q_ref, qd_ref, qdd_ref)
        return 0

    def _blend(self, i, k, q_ref, qd_ref, qdd_ref) -> None:
        """Add axis i's handover offset to the table's reference, by a quintic 1 -> 0 (zero speed and
        acceleration at both ends)."""
        x = (k - self._blend_k0[i]) / self.blend_ticks
        t_b = self.blend_ticks * self.period_s
        w = 1.0 - x * x * x * (10.0 - 15.0 * x + 6.0 * x * x)
        dw = -(30.0 * x * x - 60.0 * x * x * x + 30.0 * x ** 4) / t_b
        ddw = -(60.0 * x - 180.0 * x * x + 120.0 * x * x * x) / (t_b * t_b)
        off = self._blend_off[i]
        q_ref[i] += off * w
        qd_ref[i] += off * dw
        qdd_ref[i] += off * ddw

    def drive(self, fb, u, t_s: float) -> None:
        """Replace the open-loop axes' commands (the centre for a released pulse) and record the tick (what
        is about to be written)."""
        prg, k, rec = self.program, self.k, self.rec
        bits = 0
        for i in range(3):
            if prg.open_loop[k, i]:
                if self.released[i]:
                    u[i] = self.centre_v
                    bits |= 1 << i
                else:
                    u[i] = prg.valve_v[k, i]
        rec.t_s[k] = t_s
        rec.q_mm[k] = fb.pistons_mm
        rec.p_bar[k] = fb.pressures_bar
        rec.u_v[k] = u
        rec.released_bits[k] = bits
        rec.count = k + 1
        self.k = k + 1
        if self.k >= prg.n:
            self.stop(DONE)


def run_virtual(loop, program: Program) -> Recording:
    """Play ``program`` on an in-process loop in virtual time (``RtLoop.step_virtual``) from READY; returns
    its recording. A trip ends it (``result`` FAULTED, ``fault`` the loop's text); the loop is then in FAULT
    with the valves centred. The loop holds where the pistons are afterwards."""
    from pneu.rt import shm
    from pneu.rt.states import State, fault_message
    if loop.state is not State.READY or loop.traj_active or loop.move.active:
        raise RuntimeError(f"a program starts from READY with nothing moving (loop is {loop.state.name})")
    rec = loop.start_program(program)
    while loop.program.active:
        loop.step_virtual()
        if loop.state is State.FAULT or loop.state is State.ESTOP:
            st = loop.sh.status
            rec.fault = fault_message(int(st[shm.STATUS_SLOT["fault_code"]]), int(st[shm.STATUS_SLOT["fault_axis"]]),
                                      float(st[shm.STATUS_SLOT["fault_value"]]), float(st[shm.STATUS_SLOT["fault_limit"]]))
            break
    return rec
