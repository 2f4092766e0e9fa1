"""The HAL contract: what every backend (PCI cards, simulated rig, a third party's) provides.

Lifecycle (after ros2_control's hardware component lifecycle)::

    UNCONFIGURED --open()--> INACTIVE(opened) --configure()--> CONFIGURED --activate()--> ACTIVE
         ^                                                         ^   <--deactivate()--   |
         |                                                         |                       |
         +---------------------- close() from any state -----------+----- error -> ERROR --+

- ``open()``: acquire the device. The very first thing it does is put every valve at its centre voltage
  and the extruder off (the PCI-1720U powers up at 0 V, a fully open valve).
- ``configure()``: program ranges, counters, channel maps. Valves stay centred.
- ``activate()``: from now on ``write()`` reaches the valves.
- ``deactivate()``: valves centred, extruder off; ``read()`` still works.
- ``close()``: valves centred, extruder off, device released. Safe to call twice.
- Any failure moves the backend to ERROR after calling ``safe()``; only ``close()`` leaves ERROR.

Per tick: ``read()`` returns the backend's own :class:`Feedback` object, filled in place (no allocation
per tick); it stays valid until the next ``read()``. ``write(valve_v, extruder_on)`` takes three valve
voltages and the extruder state. ``safe()`` centres the valves and switches the extruder off; it works
in every state after ``open()`` and never raises for a device that is still reachable.
A backend raises :class:`HalFault` (and goes to ERROR) on a timeout, a wrong channel tag or any reading it
cannot vouch for: never a silent stale value.
"""

from __future__ import annotations

import enum
from abc import ABC, abstractmethod

import numpy as np


class HalState(enum.Enum):
    UNCONFIGURED = "unconfigured"
    INACTIVE = "inactive"
    CONFIGURED = "configured"
    ACTIVE = "active"
    ERROR = "error"
    CLOSED = "closed"


_READABLE = (HalState.INACTIVE, HalState.CONFIGURED, HalState.ACTIVE)
_ACTIVE = HalState.ACTIVE


class HalFault(RuntimeError):
    """The hardware (or simulated hardware) cannot deliver a trustworthy sample or output."""


class HalStateError(RuntimeError):
    """A lifecycle method was called in a state that does not allow it."""


class Feedback:
    """One timestamped feedback sample in physical units (filled in place by the backend).

    t_s            monotonic time of the sample (s); virtual time on a simulated rig in virtual-time mode
    seq            sample counter, +1 per read()
    counts         (3,) int64, extended (unwrapped) encoder counts of axes A, B, C
    pistons_mm     (3,) piston positions y_i (mm, 0 at the upper end) = calibration of counts - zero
    pressures_bar  (3, 2) gauge pressures (P1 upper chamber, P2 lower chamber) of A, B, C (bar)
    digital_in     int, bit field of the digital inputs
    """

    __slots__ = ("t_s", "seq", "counts", "pistons_mm", "pressures_bar", "digital_in")

    def __init__(self):
        self.t_s = 0.0
        self.seq = 0
        self.counts = np.zeros(3, dtype=np.int64)
        self.pistons_mm = np.zeros(3)
        self.pressures_bar = np.zeros((3, 2))
        self.digital_in = 0

    def copy(self) -> "Feedback":
        f = Feedback()
        f.t_s, f.seq, f.digital_in = self.t_s, self.seq, self.digital_in
        f.counts[:] = self.counts
        f.pistons_mm[:] = self.pistons_mm
        f.pressures_bar[:] = self.pressures_bar
        return f


class Hal(ABC):
    """Base class of every backend. Subclasses implement the ``_do_*`` hooks; the state machine is here."""

    name = "abstract"
    # a backend that drives a real machine: the loop holds it to the bounds physics gives, where a
    # simulated or emulated one may run on a host that cannot keep them (the watchdog gap: pneu.rt.loop)
    physical = False

    def __init__(self, cfg):
        self.cfg = cfg
        self.state = HalState.UNCONFIGURED
        self.feedback = Feedback()
        self.zero_counts = np.zeros(3, dtype=np.int64)  # set by homing: counts at y = 0
        self.error: str | None = None

    # ------------------------------------------------------------------ lifecycle
    def _require(self, *states: HalState):
        if self.state not in states:
            allowed = ", ".join(s.value for s in states)
            raise HalStateError(f"{self.name}: not allowed in state {self.state.value} (needs {allowed})")

    def _guard(self, fn, *args):
        try:
            return fn(*args)
        except HalFault as exc:
            self.fail(str(exc))
            raise

    def open(self) -> None:
        self._require(HalState.UNCONFIGURED, HalState.CLOSED)
        self._guard(self._do_open)
        self.state = HalState.INACTIVE

    def configure(self) -> None:
        self._require(HalState.INACTIVE, HalState.CONFIGURED)
        self._guard(self._do_configure)
        self.state = HalState.CONFIGURED

    def activate(self) -> None:
        self._require(HalState.CONFIGURED)
        self._guard(self._do_activate)
        self.state = HalState.ACTIVE

    def deactivate(self) -> None:
        self._require(HalState.ACTIVE)
        self.safe()
        self.state = HalState.CONFIGURED

    def close(self) -> None:
        if self.state in (HalState.CLOSED, HalState.UNCONFIGURED):
            self.state = HalState.CLOSED
            return
        try:
            self.safe()
        finally:
            self._do_close()
            self.state = HalState.CLOSED

    def fail(self, reason: str) -> None:
        """Enter ERROR: outputs safe first, then remember why."""
        self.error = reason
        try:
            self.safe()
        finally:
            self.state = HalState.ERROR

    def start(self) -> "Hal":
        """open -> configure -> activate, for callers that want the whole way up."""
        self.open()
        self.configure()
        self.activate()
        return self

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # ------------------------------------------------------------------ per tick
    # read() and write() run once per control tick, so they spell out _require and _guard inline (the same
    # checks and the same HalFault -> fail() -> ERROR path, without two extra calls and an argument tuple)
    def read(self) -> Feedback:
        if self.state not in _READABLE:
            self._require(*_READABLE)
        try:
            return self._do_read()
        except HalFault as exc:
            self.fail(str(exc))
            raise

    def write(self, valve_v, extruder_on: bool) -> None:
        if self.state is not _ACTIVE:
            self._require(_ACTIVE)
        try:
            self._do_write(valve_v, bool(extruder_on))
        except HalFault as exc:
            self.fail(str(exc))
            raise

    def safe(self) -> None:
        if self.state in (HalState.UNCONFIGURED, HalState.CLOSED):
            return
        self._do_safe()

    def set_zero(self, zero_counts) -> None:
        """Homing result: the extended counts that mean y = 0 on each axis."""
        self.zero_counts[:] = np.asarray(zero_counts, dtype=np.int64)

    # ------------------------------------------------------------------ hooks
    @abstractmethod
    def _do_open(self) -> None: ...

    @abstractmethod
    def _do_configure(self) -> None: ...

    def _do_activate(self) -> None:
        pass

    @abstractmethod
    def _do_read(self) -> Feedback: ...

    @abstractmethod
    def _do_write(self, valve_v, extruder_on: bool) -> None: ...

    @abstractmethod
    def _do_safe(self) -> None: ...

    def _do_close(self) -> None:
        pass
