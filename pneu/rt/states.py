"""The daemon's machine states, commands and fault causes, shared by the loop and the API process.

    SAFE --home--> HOMING --done--> READY --start--> PRINTING <--pause/resume--> PAUSED
      ^              |                |  ^              |  (end of path / abort)     |
      +--disable-----+----------------+  +--------------+----------------------------+
    any --trip--> FAULT (latched)      any --estop--> ESTOP (latched)      FAULT/ESTOP --reset--> SAFE

SAFE means valves centred, extruder off, no closed loop. FAULT and ESTOP are left only by ``reset``,
which lands in SAFE (never straight into motion). A job only starts from READY, and READY is only
reached through homing (or, after a reset, by ``enable`` when the zero is still trusted).
The numeric codes travel through shared memory and appear in telemetry files; never renumber them.
"""

from __future__ import annotations

import enum


class State(enum.IntEnum):
    SAFE = 0
    HOMING = 1
    READY = 2
    PRINTING = 3
    PAUSED = 4
    FAULT = 5
    ESTOP = 6


class Cmd(enum.IntEnum):
    """Commands of the mailbox from the API process to the loop."""

    HOME = 1
    ENABLE = 2     # SAFE (homed) -> READY, bumpless hold where the pistons are
    DISABLE = 3    # READY -> SAFE
    START = 4      # READY -> PRINTING on the trajectory in the shared ring (args: traj id)
    PAUSE = 5
    RESUME = 6
    ABORT = 7
    ESTOP = 8
    RESET = 9
    OVERRIDE = 10  # args: speed factor
    SHUTDOWN = 11
    MOVE = 12      # READY: smooth internal move to piston positions (args: y_mm x3)
    PROGRAM = 13   # READY, homed: play the identification program in the shared channel (args: its seq)
    CONTROLLER_VALUES = 14  # READY, nothing moving: controller values from the shared block (args: counts)


class Fault(enum.IntEnum):
    NONE = 0
    FOLLOWING_ERROR = 1
    SOFT_LIMIT = 2
    PRESSURE = 3
    ENCODER_JUMP = 4
    ENCODER_FROZEN = 5
    WATCHDOG_LATE = 6
    WATCHDOG_GAP = 7
    HAL = 8
    UNDERRUN = 9
    HOMING = 10
    INTERNAL = 11
    API_DIED = 12
    PRESSURE_STUCK = 13   # 13-16: pneu.rt.plausibility
    PRESSURE_OPEN = 14
    SUPPLY_LOST = 15
    VALVE_STUCK = 16
    PROGRAM_BOUND = 17    # pneu.rt.program: a measurement program left its window or speed bound


# The statistics of pneu.rt.plausibility's checks, each divided by its threshold (>= 1 trips): its
# ``margins`` after every tick, and the worst of a job's path in the status block (``margin_<name>``)
# and the job's summary, so the thresholds can be checked on a rig's first prints.
MARGIN_NAMES = ("pressure_open", "pressure_stuck_run", "pressure_stuck_model", "supply_fall", "supply_drop",
                "supply_model", "frozen_force", "frozen_mass", "valve_force", "valve_model",
                "pressure_stuck_sibling", "supply_common")


class PathResult(enum.IntEnum):
    """How the loop's last path ended (CTL_DONE_RESULT, beside its id in CTL_DONE_ID)."""

    NONE = 0
    REACHED_END = 1
    ABORTED = 2
    FAULTED = 3   # a trip or an emergency stop ended it


class FaultRule(enum.IntEnum):
    """Which rule of a fault code tripped, where one code has several (the status block's fault_rule)."""

    NONE = 0
    MEAN_FALL = 1           # supply: the mean of the six pressures fell below its value at the path's start
    MEAN_DROP = 2           # supply: the mean fell fast (within a few ticks)
    CHAMBER_MODEL = 3       # supply / valve: a chamber outside the model envelope (pneu.rt.plausibility)
    COMMON_MODE = 4         # supply: chambers short on two or more axes at once, summed
    SATURATED_COMMAND = 5   # valve: the pressure force along a saturated command fell
    FORCE_BALANCE = 6       # encoder frozen: no count while the force exceeds what static friction can hold
    MASS_BALANCE = 7        # encoder frozen: no count while the pressures left what a stuck piston's flows allow


class Refusal(enum.IntEnum):
    """Mailbox result codes (0 = accepted)."""

    OK = 0
    WRONG_STATE = 1
    NOT_HOMED = 2
    BAD_ARGS = 3
    NOT_AT_START = 4


# Commands accepted in each state (anything else is refused with WRONG_STATE, never silently ignored).
ALLOWED: dict[State, frozenset[Cmd]] = {
    State.SAFE: frozenset({Cmd.HOME, Cmd.ENABLE, Cmd.ESTOP, Cmd.SHUTDOWN, Cmd.DISABLE, Cmd.OVERRIDE}),
    State.HOMING: frozenset({Cmd.ABORT, Cmd.DISABLE, Cmd.ESTOP, Cmd.SHUTDOWN, Cmd.OVERRIDE}),
    State.READY: frozenset({Cmd.HOME, Cmd.START, Cmd.DISABLE, Cmd.ESTOP, Cmd.SHUTDOWN, Cmd.MOVE, Cmd.OVERRIDE,
                            Cmd.ABORT, Cmd.ENABLE, Cmd.PROGRAM, Cmd.CONTROLLER_VALUES}),
    State.PRINTING: frozenset({Cmd.PAUSE, Cmd.ABORT, Cmd.ESTOP, Cmd.SHUTDOWN, Cmd.OVERRIDE}),
    State.PAUSED: frozenset({Cmd.RESUME, Cmd.ABORT, Cmd.ESTOP, Cmd.SHUTDOWN, Cmd.OVERRIDE, Cmd.PAUSE}),
    State.FAULT: frozenset({Cmd.RESET, Cmd.ESTOP, Cmd.SHUTDOWN, Cmd.OVERRIDE}),
    State.ESTOP: frozenset({Cmd.RESET, Cmd.ESTOP, Cmd.SHUTDOWN, Cmd.OVERRIDE}),
}

# Every change of the machine state the loop may make (pneu.rt.loop.RtLoop._enter refuses any other):
# the diagram above, plus a trip into FAULT from anywhere and an emergency stop from anywhere.
_ANY_TRIP = {State.FAULT, State.ESTOP}
TRANSITIONS: dict[State, frozenset[State]] = {
    State.SAFE: frozenset({State.SAFE, State.HOMING, State.READY} | _ANY_TRIP),
    State.HOMING: frozenset({State.READY, State.SAFE} | _ANY_TRIP),
    State.READY: frozenset({State.READY, State.HOMING, State.PRINTING, State.SAFE} | _ANY_TRIP),
    State.PRINTING: frozenset({State.PRINTING, State.PAUSED, State.READY} | _ANY_TRIP),
    State.PAUSED: frozenset({State.PRINTING, State.READY} | _ANY_TRIP),
    State.FAULT: frozenset({State.SAFE} | _ANY_TRIP),
    State.ESTOP: frozenset({State.SAFE} | _ANY_TRIP),
}

MOVING = frozenset({State.HOMING, State.READY, State.PRINTING, State.PAUSED})
LATCHED = frozenset({State.FAULT, State.ESTOP})

AXES = "ABC"


def fault_message(code: int, axis: int, value: float, limit: float, rule: int = 0, chamber: int = -1) -> str:
    """Human text for a fault code and its evidence (the loop stores only numbers): the axis, the offending
    value and the limit it crossed, which rule tripped (FaultRule) and the chamber (0 = P1, 1 = P2, -1:
    none)."""
    rule = FaultRule(int(rule))
    port = "P1" if chamber == 0 else "P2"
    ax = AXES[axis] if 0 <= axis < 3 else "?"
    f = Fault(code)
    if f is Fault.NONE:
        return ""
    if f is Fault.FOLLOWING_ERROR:
        return f"following error on axis {ax}: {value:.2f} mm > limit {limit:.2f} mm"
    if f is Fault.SOFT_LIMIT:
        return f"soft limit on axis {ax}: piston at {value:.2f} mm (limit {limit:.2f} mm)"
    if f is Fault.PRESSURE:
        return f"implausible pressure on axis {ax}: {value:.2f} bar (plausible up to {limit:.2f} bar)" if value > limit \
            else f"implausible pressure on axis {ax}: {value:.2f} bar (plausible from {limit:.2f} bar)"
    if f is Fault.ENCODER_JUMP:
        return f"encoder jump on axis {ax}: {value:.3f} mm in one tick (limit {limit:.3f} mm)"
    if f is Fault.ENCODER_FROZEN:
        if rule is FaultRule.MASS_BALANCE:
            return (f"encoder frozen on axis {ax}: no count change while the piston force changed by {value:+.1f} N, "
                    f"beyond the {limit:+.1f} N a stuck piston's valve flows allow (the chamber volumes changed)")
        return (f"encoder frozen on axis {ax}: no count change with a piston force of {value:.1f} N, more than "
                f"any static friction can hold ({limit:.1f} N)")
    if f is Fault.WATCHDOG_LATE:
        return f"watchdog: {value:.0f} late ticks in a row (limit {limit:.0f})"
    if f is Fault.WATCHDOG_GAP:
        return f"watchdog: {value * 1e3:.2f} ms between ticks (limit {limit * 1e3:.2f} ms)"
    if f is Fault.HAL:
        return "hardware fault: the HAL could not deliver a trustworthy sample"
    if f is Fault.UNDERRUN:
        return f"trajectory underrun at sample {value:.0f} (prepared {limit:.0f})"
    if f is Fault.HOMING:
        return HOMING_REASONS.get(int(limit), "homing failed") .format(ax=ax, value=value)
    if f is Fault.PRESSURE_STUCK:
        return (f"pressure sensor stuck on axis {ax} ({port}): the same reading on "
                f"{value:.0f} ticks in a row while the valve command changed")
    if f is Fault.PRESSURE_OPEN:
        return f"pressure sensor open circuit on axis {ax}: reads {value:.2f} bar (a pressurized chamber reads above {limit:.2f} bar)"
    if f is Fault.SUPPLY_LOST:
        if rule is FaultRule.COMMON_MODE:
            return (f"supply pressure lost: chambers on two or more axes fell {value:.3f} bar short (summed, limit "
                    f"{limit:.3f} bar) of what their valve commands can explain")
        if rule is FaultRule.CHAMBER_MODEL:
            return (f"supply pressure lost: chamber {port} of axis {ax} fell {value:.3f} bar "
                    f"short of what its valve command can explain, its sibling not above its own")
        if rule is FaultRule.MEAN_DROP:
            return f"supply pressure lost: mean chamber pressure fell {limit:.3f} bar within a few ticks, to {value:.2f} bar"
        return f"supply pressure lost: mean chamber pressure {value:.2f} bar, below {limit:.2f} bar"
    if f is Fault.VALVE_STUCK:
        if rule is FaultRule.CHAMBER_MODEL:  # pressure evidence in bar
            return (f"valve of axis {ax} not responding (stuck spool): both chambers {value:.3f} bar off what the "
                    f"command can do, opposite ways (limit {limit:.3f} bar); safe() cannot close a stuck spool: "
                    f"cut the supply")
        return (f"valve of axis {ax} not responding (stuck spool): the pressure difference along a saturated "
                f"command fell {value:.3f} bar while the piston did not move that way (limit {limit:.3f} bar); "
                f"safe() cannot close a stuck spool: cut the supply")
    if f is Fault.PROGRAM_BOUND:
        return f"identification program bound on axis {ax}: {value:.2f} (bound {limit:.2f}, window mm or speed mm/s)"
    if f is Fault.API_DIED:
        return "the daemon's API process died; valves centred"
    return "internal error in the loop"


def fault_text(status: dict) -> str:
    """fault_message of the fault held in a status block (``Shared.status_dict()``)."""
    return fault_message(int(status["fault_code"]), int(status["fault_axis"]), status["fault_value"],
                         status["fault_limit"], int(status["fault_rule"]), int(status["fault_chamber"]))


HOMING_REASONS = {
    1: "homing: axis {ax} did not stall at an end stop in time",
    2: "homing: axis {ax} stroke measured {value:.2f} mm between its stops, not the configured stroke",
    3: "homing: park pose is not reachable",
}
