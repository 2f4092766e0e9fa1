"""Register-level emulators of the PCI-1720U, PCI-1710UL and PCI-6601 (tests, benches, the kill -9 test).

Each emulator *is* a region (``read8/16/32``, ``write8/16/32``), so the drivers run on it unchanged. It
models the documented behaviour of REGISTERS.md, not the drivers' expectations:

- PCI-1720U (3): range register (2 bits per channel), data latches written by W16 or by W8 low then high,
  immediate vs synchronized mode (SC0 at 0x0F; data held until the 0x09 strobe, 3.3 UNSURE -> modelled as
  held), power-on state 0-5 V range with every output at 0 V. A range change takes effect at once.
- PCI-1710UL (4): MUX start/stop and the scan position, per-channel range memory addressed by the MUX start
  (or by the scan position when a trigger source is on: the manual's warning), software trigger pushing a
  tagged 12-bit sample into a 4096-sample FIFO, FE/FH/FF status, FIFO clear, write-only DO vs DI read.
- PCI-6601 (5): MITE window registers (BAR1 answers all-ones and ignores writes until a window onto its
  bus address is enabled), write-only configuration registers, ARM/LOAD/DISARM strobes, joint reset, X4
  counting of edges fed by the test (:meth:`Emulator6601.move`), SAVE_TRACE latching, wrap at 2^32.

Accesses a card does not decode the way they were made (a width or address with no register, a read of a
write-only register) raise :class:`EmulatorAccessError`, so a driver bug cannot hide behind a lenient
emulator. Every access is appended to ``log`` as ``(op, width_bits, offset, value)`` with op "r" or "w".

Fault knobs: ``decoding = False`` on any card (writes lost, reads all-ones: I/O or memory decoding off,
:meth:`EmulatedCards.decoding_off`), ``Emulator1710.fifo_stuck`` (no sample ever arrives: timeout), ``Emulator1710.mistag``
(channel -> wrong tag), ``Emulator1710.conversion_polls`` (status reads before a sample appears),
``Emulator6601.move`` across 2^32 (wrap), ``Emulator6601.glitch_next_latch`` (a count edge lands between
the latch and the first read).

The facts no public source confirms are modelled as the drivers assume, each with a knob for the other
behaviour, so the bring-up check (:mod:`pneu.drivers.bringup`) is tested against both:
``Emulator1720.sync_holds``, ``.range_waits_for_strobe``, ``.strobe_in_immediate_zeroes``;
``Emulator1710.sw_trigger_advances``; ``Emulator6601.b_routing_second_gate``, ``.a_source_select``,
``.x4_honoured``. :meth:`EmulatedCards.wire_loopback` wires an AO to an AI as the check's loopback step asks.

The state the kill -9 test must see from another process (the PCI-1720U's range, latches and outputs,
the PCI-1710UL's DO word) lives in a ``state`` region, which can be a :class:`FileRegion`;
:class:`EmulatedCards` lays the cards out in one shared file.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from pneu.drivers import pci1710 as _ai
from pneu.drivers import pci1720 as _ao
from pneu.drivers import pci6601 as _ctr
from pneu.drivers.regions import CardRegions, FileRegion, MemoryRegion, SubRegion

STATE_FILE_SIZE = 4096
AO_STATE_BASE, AI_STATE_BASE, STATE_BLOCK = 0x000, 0x040, 0x040


class EmulatorAccessError(RuntimeError):
    """An access the emulated card has no register for (wrong width, unmapped, or write-only)."""


class _Emulated:
    """Register dispatch and the access log shared by all emulators."""

    def __init__(self, name: str, size: int, log: bool = True):
        self.name, self.size = name, size
        self.log: list | None = [] if log else None
        self.decoding = True  # False: the card ignores its addresses (writes lost, reads all-ones)
        self._r = {8: {}, 16: {}, 32: {}}
        self._w = {8: {}, 16: {}, 32: {}}

    def _on_read(self, width, offset, fn):
        self._r[width][offset] = fn

    def _on_write(self, width, offset, fn):
        self._w[width][offset] = fn

    def _read(self, width: int, offset: int) -> int:
        if not self.decoding:
            value = (1 << width) - 1  # nothing decodes the address: the bus returns all ones
            if self.log is not None:
                self.log.append(("r", width, offset, value))
            return value
        fn = self._r[width].get(offset)
        if fn is None:
            raise EmulatorAccessError(f"{self.name}: no {width}-bit readable register at 0x{offset:03x}")
        value = fn()
        if self.log is not None:
            self.log.append(("r", width, offset, value))
        return value

    def _write(self, width: int, offset: int, value: int) -> None:
        if not self.decoding:
            if self.log is not None:
                self.log.append(("w", width, offset, value))
            return  # lost on the bus
        fn = self._w[width].get(offset)
        if fn is None:
            raise EmulatorAccessError(f"{self.name}: no {width}-bit writable register at 0x{offset:03x}")
        if self.log is not None:
            self.log.append(("w", width, offset, value))
        fn(value)

    def read8(self, offset):
        return self._read(8, offset)

    def read16(self, offset):
        return self._read(16, offset)

    def read32(self, offset):
        return self._read(32, offset)

    def write8(self, offset, value):
        self._write(8, offset, value & 0xFF)

    def write16(self, offset, value):
        self._write(16, offset, value & 0xFFFF)

    def write32(self, offset, value):
        self._write(32, offset, value & 0xFFFFFFFF)

    def clear_log(self) -> None:
        if self.log is not None:
            self.log.clear()

    def writes(self) -> list:
        return [e for e in (self.log or []) if e[0] == "w"]

    def close(self) -> None:
        pass


# ============================================================================ PCI-1720U
class Emulator1720(_Emulated):
    """PCI-1720U BAR2. State words in ``state``: magic, latch[4], output[4], range, sync, board id."""

    MAGIC = 0x1720
    _LATCH, _OUT, _RANGE, _SYNC, _ID, _EFFECTIVE_RANGE = 2, 10, 18, 20, 22, 24  # byte offsets in the state block

    def __init__(self, state=None, board_id: int = 0, log: bool = True, on_update=None):
        super().__init__("PCI-1720U", 0x20, log)
        # the unconfirmed facts (REGISTERS.md 3.3, 6.1), modelled as assumed; the bring-up check's tests
        # flip each one to show the check tells the two apart
        self.sync_holds = True                 # sync mode holds written data until the 0x09 strobe
        self.range_waits_for_strobe = False    # a range change in sync mode takes effect at once
        self.strobe_in_immediate_zeroes = False  # the strobe in immediate mode changes nothing
        self.state = state if state is not None else MemoryRegion(STATE_BLOCK, "PCI-1720U state")
        self.on_update = on_update  # called with the emulator after any output change
        if self.state.read16(0) != self.MAGIC:
            self.power_on(board_id)
        for c in range(4):
            self._on_write(16, 2 * c, lambda v, c=c: self._w16_data(c, v))
            self._on_write(8, 2 * c, lambda v, c=c: self._w8_low(c, v))
            self._on_write(8, 2 * c + 1, lambda v, c=c: self._w8_high(c, v))
        self._on_read(8, _ao.RANGE, lambda: self.state.read16(self._RANGE))
        self._on_write(8, _ao.RANGE, self._w_range)
        self._on_write(8, _ao.SYNC_STROBE, self._strobe)
        self._on_read(8, _ao.SYNC_CONTROL, lambda: self.state.read16(self._SYNC))
        self._on_write(8, _ao.SYNC_CONTROL, lambda v: self.state.write16(self._SYNC, v & 1))
        self._on_read(8, _ao.BOARD_ID, lambda: self.state.read16(self._ID) & 0x0F)

    def power_on(self, board_id: int = 0) -> None:
        """Power-on / hot-reset state: every channel on 0-5 V at code 0 (0 V), immediate mode."""
        s = self.state
        for c in range(4):
            s.write16(self._LATCH + 2 * c, 0)
            s.write16(self._OUT + 2 * c, 0)
        s.write16(self._RANGE, 0x00)
        s.write16(self._EFFECTIVE_RANGE, 0x00)
        s.write16(self._SYNC, 0)
        s.write16(self._ID, board_id & 0x0F)
        s.write16(0, self.MAGIC)

    # register behaviour
    def _set_latch(self, c, code):
        self.state.write16(self._LATCH + 2 * c, code & _ao.CODE_MASK)

    def _commit(self, channels):
        s = self.state
        for c in channels:
            s.write16(self._OUT + 2 * c, s.read16(self._LATCH + 2 * c))
        if self.on_update is not None:
            self.on_update(self)

    def _w_range(self, value):
        self.state.write16(self._RANGE, value)
        if not (self.sync_mode and self.range_waits_for_strobe):
            self.state.write16(self._EFFECTIVE_RANGE, value)

    def _w16_data(self, c, value):
        self._set_latch(c, value)
        if not self.sync_mode or not self.sync_holds:
            self._commit((c,))

    def _w8_low(self, c, value):
        self._set_latch(c, (self.latch_code(c) & 0xF00) | value)

    def _w8_high(self, c, value):
        # the output follows when the high byte arrives (K20 writes low byte first, high byte last)
        self._set_latch(c, (self.latch_code(c) & 0x0FF) | ((value & 0x0F) << 8))
        if not self.sync_mode or not self.sync_holds:
            self._commit((c,))

    def _strobe(self, _value):
        if self.sync_mode:
            self.state.write16(self._EFFECTIVE_RANGE, self.state.read16(self._RANGE))
            self._commit(range(4))
        elif self.strobe_in_immediate_zeroes:
            for c in range(4):
                self.state.write16(self._OUT + 2 * c, 0)
            if self.on_update is not None:
                self.on_update(self)

    # inspection
    @property
    def sync_mode(self) -> bool:
        return bool(self.state.read16(self._SYNC) & 1)

    @property
    def range_register(self) -> int:
        return self.state.read16(self._RANGE) & 0xFF

    def range_code(self, c: int) -> int:
        return (self.range_register >> (2 * c)) & 3

    def latch_code(self, c: int) -> int:
        return self.state.read16(self._LATCH + 2 * c)

    def output_code(self, c: int) -> int:
        return self.state.read16(self._OUT + 2 * c)

    def effective_range_code(self, c: int) -> int:
        """The range the DAC output is on (differs from the register only while a change waits for a strobe)."""
        return (self.state.read16(self._EFFECTIVE_RANGE) >> (2 * c)) & 3

    def output_volts(self, c: int) -> float:
        return _ao.code_to_volts(self.output_code(c), self.effective_range_code(c))


# ============================================================================ PCI-1710UL
_AI_SPAN = {0: 5.0, 1: 2.5, 2: 1.25, 3: 0.625, 4: 10.0}  # bipolar half-span by gain code (4.2)
_AI_UNI = {0: 10.0, 1: 5.0, 2: 2.5, 3: 1.25}              # unipolar full scale by gain code


def ai_code(volts: float, range_word: int) -> int:
    """The 12-bit code the PCI-1710UL produces for an input voltage on a range word (REGISTERS.md 4.2)."""
    gain = range_word & 0x7
    if range_word & 0x10:
        fs = _AI_UNI.get(gain)
        code = np.floor(volts * 4096.0 / fs) if fs else 0
    else:
        span = _AI_SPAN.get(gain)
        code = np.floor(volts / span * 2048.0 + 2048.0) if span else 0
    return int(min(max(code, 0), 4095))


class Emulator1710(_Emulated):
    """PCI-1710UL BAR2. Inputs: ``input_v[ch]`` volts, or ``analog_in(ch) -> volts``; ``di`` the DI word."""

    MAGIC = 0x1710
    FIFO_SIZE = 4096
    _DO = 2

    def __init__(self, state=None, analog_in=None, board_id: int = 0, log: bool = True):
        super().__init__("PCI-1710UL", 0x20, log)
        self.state = state if state is not None else MemoryRegion(STATE_BLOCK, "PCI-1710UL state")
        if self.state.read16(0) != self.MAGIC:
            self.state.write16(self._DO, 0)
            self.state.write16(0, self.MAGIC)
        self.analog_in = analog_in
        self.loopback: dict = {}  # AI channel -> callable giving its volts (an AO wired to it)
        self.sw_trigger_advances = True  # unconfirmed (REGISTERS.md 4.3): a SW-triggered scan walks the MUX
        self.input_v = np.zeros(16)
        self.di = 0
        self.board_id = board_id & 0x0F
        self.control = 0
        self.mux_start = self.mux_stop = self.scan_pos = 0
        self.ranges = [0] * 16
        self.fifo: deque = deque()
        self.overrun = False
        self.last_read = 0
        # fault knobs
        self.fifo_stuck = False
        self.mistag: dict[int, int] = {}
        self.conversion_polls = 0
        self._converting: list = []
        self._polls_left = 0
        self._counters = {0x18: 0, 0x1A: 0, 0x1C: 0}

        self._on_read(16, _ai.FIFO, self._r_fifo)
        self._on_write(16, _ai.FIFO, self._trigger)
        self._on_write(16, _ai.RANGE, self._w_range)
        self._on_write(16, _ai.MUX, self._w_mux)
        self._on_write(16, _ai.CONTROL, self._w_control)
        self._on_read(16, _ai.STATUS, self._r_status)
        self._on_write(8, _ai.CLEAR_IRQ, lambda v: None)
        self._on_write(8, _ai.CLEAR_FIFO, self._clear_fifo)
        self._on_write(16, _ai.DIO, lambda v: self.state.write16(self._DO, v))
        self._on_read(16, _ai.DIO, lambda: self.di & 0xFFFF)
        self._on_read(8, _ai.BOARD_ID, lambda: self.board_id)
        for off in self._counters:
            self._on_read(16, off, lambda off=off: self._counters[off])
            self._on_write(16, off, lambda v, off=off: self._counters.__setitem__(off, v))
        self._on_write(16, 0x1E, lambda v: None)

    @property
    def do_out(self) -> int:
        return self.state.read16(self._DO)

    def _volts(self, ch):
        if ch in self.loopback:
            return float(self.loopback[ch]())
        return float(self.analog_in(ch)) if self.analog_in is not None else float(self.input_v[ch])

    def _trigger(self, _value):
        if not self.control & _ai.CONTROL_SW_TRIGGER:
            return  # software trigger not enabled: the write starts nothing
        ch = self.scan_pos
        if self.sw_trigger_advances:
            self.scan_pos = self.mux_start if ch == self.mux_stop else (ch + 1) & 0x0F
        if self.fifo_stuck:
            return
        sample = (self.mistag.get(ch, ch) << 12) | ai_code(self._volts(ch), self.ranges[ch])
        if self.conversion_polls:
            self._converting.append(sample)
            self._polls_left = self.conversion_polls
        else:
            self._push(sample)

    def _push(self, sample):
        if len(self.fifo) >= self.FIFO_SIZE:
            self.overrun = True
        else:
            self.fifo.append(sample)

    def _r_fifo(self):
        if self.fifo:
            self.last_read = self.fifo.popleft()
        return self.last_read  # an empty FIFO gives the stale last word: the hazard the tag check guards

    def _r_status(self):
        if self._converting:
            self._polls_left -= 1
            if self._polls_left <= 0:
                for s in self._converting:
                    self._push(s)
                self._converting.clear()
        n = len(self.fifo)
        return ((_ai.STATUS_FE if n == 0 else 0) | (_ai.STATUS_FH if n >= self.FIFO_SIZE // 2 else 0)
                | (_ai.STATUS_FF if self.overrun else 0))

    def _w_range(self, value):
        # with a trigger source on, the range word lands at the moving scan position (the manual's warning)
        ch = self.mux_start if not self.control & 0x0007 else self.scan_pos
        self.ranges[ch] = value & 0x3F

    def _w_mux(self, value):
        self.mux_start, self.mux_stop = value & 0x0F, (value >> 8) & 0x0F
        self.scan_pos = self.mux_start

    def _w_control(self, value):
        self.control = value

    def _clear_fifo(self, _value):
        self.fifo.clear()
        self._converting.clear()
        self.overrun = False


# ============================================================================ PCI-6601
class _Counter:
    __slots__ = ("count", "armed", "command", "save_trace", "latched", "load_a", "load_b", "mode",
                 "input_select", "counting_mode", "second_gate", "autoincrement", "dma_config",
                 "int_enable", "glitch", "glitch_value", "glitch_reads")

    def __init__(self):
        self.count = 0
        self.armed = False
        self.command = 0
        self.save_trace = False
        self.latched = 0
        self.load_a = self.load_b = 0
        self.mode = self.input_select = self.counting_mode = self.second_gate = 0
        self.autoincrement = self.dma_config = self.int_enable = 0
        self.glitch = 0
        self.glitch_value = 0
        self.glitch_reads = 0


class Emulator6601:
    """PCI-6601: ``mite`` (BAR0) and ``tio`` (BAR1) regions sharing one card state."""

    # the real CSIGR value was not retrieved: arbitrary apart from the interface-mode field (bits 13..12 = 3,
    # PCI, KMITE) that Pci6601.verify checks
    CHIP_SIGNATURE = 0x0000_3E00

    def __init__(self, tio_phys: int = 0xFEBF_F000, tio_len: int = 0x1000, log: bool = True):
        self.tio_phys, self.tio_len = tio_phys, tio_len
        self.counters = [_Counter() for _ in range(4)]
        # the unconfirmed facts (REGISTERS.md 5.6, 6.4), modelled as the driver assumes; the bring-up check's
        # tests change each to show the check tells them apart
        self.b_routing_second_gate = _ctr.SECOND_GATE_UP_DOWN  # the second-gate value that routes B to up/down
        self.a_source_select = None  # None: A counts whatever the source select; k: only with source code k
        self.x4_honoured = True      # False: X4 counts like X1 (the NIF poster's symptom)
        self.mite_regs = {_ctr.MITE_IODWBSR: 0, _ctr.MITE_IODWBSR_1: 0, _ctr.MITE_IODWCR_1: 0}
        self.chip_regs: dict[int, int] = {}  # last value written to each chip-wide write-only register
        self.mite = _Emulated("PCI-6601 MITE", 0x1000, log)
        for off in self.mite_regs:
            self.mite._on_write(32, off, lambda v, off=off: self.mite_regs.__setitem__(off, v))
        self.mite._on_read(32, _ctr.MITE_CSIGR, lambda: self.CHIP_SIGNATURE)
        self.tio = _TioRegion(self, log)

    @property
    def decoding(self) -> bool:
        return self.mite.decoding

    @decoding.setter
    def decoding(self, on: bool) -> None:
        self.mite.decoding = self.tio.decoding = bool(on)

    @property
    def window_open(self) -> bool:
        """BAR1 decodes once a MITE window with WENAB points at its bus address (window 1 or XPC's window 0)."""
        base = self.tio_phys & 0xFFFFFF00
        w1 = self.mite_regs[_ctr.MITE_IODWBSR_1]
        w0 = self.mite_regs[_ctr.MITE_IODWBSR]
        size_ok = (w1 & 0x1F) == _ctr.mite_window_size_code(self.tio_len)
        return bool((w1 & _ctr.MITE_WENAB and w1 & 0xFFFFFF00 == base and size_ok)
                    or (w0 & _ctr.MITE_WENAB and w0 & 0xFFFFFF00 == base))

    # ---- what the test feeds in
    def move(self, counter: int, edges: int) -> None:
        """Quadrature edges on counter's A/B pins (positive = B lags A = up). Counted only when armed, in a
        quadrature mode with hardware direction; X2/X4 also need the alternate-sync bit (NIF, 5.6)."""
        c = self.counters[counter]
        if not c.armed or (c.command >> 5) & 3 != 2:
            return
        if self.a_source_select is not None and (c.input_select >> 2) & 0x1F != self.a_source_select:
            return  # A does not reach the counter with this source select
        quad = c.counting_mode & 7
        if quad not in (1, 2, 3) or (quad in (2, 3) and not c.counting_mode & _ctr.COUNTING_ALT_SYNC):
            return
        if quad == 3 and not self.x4_honoured:
            quad = 1
        if c.second_gate != self.b_routing_second_gate:
            edges = abs(edges)  # B never reaches the up/down input: the counter counts one way only
        step = int(edges / {1: 4, 2: 2, 3: 1}[quad])
        c.count = (c.count + step) & 0xFFFFFFFF

    def set_count(self, counter: int, raw: int) -> None:
        self.counters[counter].count = raw & 0xFFFFFFFF

    def glitch_next_latch(self, counter: int, edges: int) -> None:
        """The next SAVE_TRACE latch lands on a later source edge: the first save read returns the count before
        ``edges`` more edges, later reads the count after them (why 5.7 reads twice)."""
        self.counters[counter].glitch = edges

    def raw_count(self, counter: int) -> int:
        return self.counters[counter].count

    # ---- register behaviour (called by _TioRegion)
    def command(self, counter: int, value: int) -> None:
        c = self.counters[counter]
        if value & _ctr.CMD_DISARM:
            c.armed = False
        if value & _ctr.CMD_LOAD:
            c.count = c.load_a
        if value & _ctr.CMD_ARM:
            c.armed = True
        trace = bool(value & _ctr.CMD_SAVE_TRACE)
        if trace and not c.save_trace:
            c.latched = c.count
            if c.glitch:
                c.glitch_value, c.glitch_reads = c.count, 1
                self.move(counter, c.glitch)
                c.glitch = 0
                c.latched = c.count
        c.save_trace = trace
        c.command = value & ~(_ctr.CMD_ARM | _ctr.CMD_LOAD | _ctr.CMD_DISARM)

    def sw_save(self, counter: int) -> int:
        c = self.counters[counter]
        if not c.save_trace:
            return c.count  # SAVE_TRACE = 0: the save register follows the counter
        if c.glitch_reads:
            c.glitch_reads -= 1
            return c.glitch_value
        return c.latched

    def joint_reset(self, pair: int, value: int) -> None:
        for bit, counter in ((2, 2 * pair), (3, 2 * pair + 1)):
            if value & (1 << bit):
                c = self.counters[counter]
                c.count, c.armed = 0, False

    def joint_status(self, pair: int) -> int:
        e, o = self.counters[2 * pair], self.counters[2 * pair + 1]
        return (e.armed << 8) | (o.armed << 9) | (e.armed << 2) | (o.armed << 3)


class _TioRegion(_Emulated):
    """BAR1 of the PCI-6601: decodes only while the MITE window is open."""

    _FIELDS = ("mode", "load_a", "load_b", "input_select", "autoincrement", "int_enable", "counting_mode",
               "second_gate", "dma_config")

    def __init__(self, card: Emulator6601, log: bool):
        super().__init__("PCI-6601 TIO", 0x1000, log)
        self.card = card
        for n in range(4):
            c = card.counters[n]
            self._on_write(16, _ctr.counter_register(n, "command"), lambda v, n=n: card.command(n, v))
            self._on_read(32, _ctr.counter_register(n, "sw_save"), lambda n=n: card.sw_save(n))
            for name in self._FIELDS:
                width = 32 if name in ("load_a", "load_b") else 16
                self._on_write(width, _ctr.counter_register(n, name),
                               lambda v, c=c, name=name: setattr(c, name, v))
            base = _ctr.pair_base(n)
            self._on_read(16, base + 0x004 + 2 * (n & 1), lambda: 0)        # status
            self._on_write(16, base + 0x004 + 2 * (n & 1), lambda v: None)  # interrupt ack
            self._on_read(32, base + 0x010 + 4 * (n & 1), lambda: 0)        # HW save
        for pair in (0, 1):
            base = 0x100 * pair
            self._on_read(16, base + _ctr.JOINT_STATUS, lambda pair=pair: card.joint_status(pair))
            self._on_write(16, base + _ctr.JOINT_RESET, lambda v, pair=pair: card.joint_reset(pair, v))
            self._on_read(16, base + 0x036, lambda: 0)  # joint status 1 (shares 0x036 with Ctr1 mode)
            self._on_read(16, base + 0x03A, lambda: 0)  # joint status 2
        chip = [(16, _ctr.STC_DIO_CONTROL), (32, _ctr.CLOCK_CONFIG), (32, _ctr.DMA_CONFIG),
                (32, _ctr.GLOBAL_INT_CONFIG), (32, 0x510)]
        chip += [(16, off) for off in range(_ctr.IO_CONFIG_FIRST, _ctr.IO_CONFIG_LAST + 2, 2)]
        for width, off in chip:
            self._on_write(width, off, lambda v, off=off: card.chip_regs.__setitem__(off, v))
        self._on_read(32, 0x414, lambda: 0)  # DIO32 input
        self._on_read(32, 0x754, lambda: 0)  # global interrupt status

    def _read(self, width, offset):
        if not self.card.window_open and self.decoding:
            value = (1 << width) - 1  # nothing decodes the address: the bus returns all ones
            if self.log is not None:
                self.log.append(("r", width, offset, value))
            return value
        return super()._read(width, offset)

    def _write(self, width, offset, value):
        if not self.card.window_open and self.decoding:
            if self.log is not None:
                self.log.append(("w", width, offset, value))
            return  # lost on the bus
        super()._write(width, offset, value)


# ============================================================================ the three cards together
class EmulatedCards:
    """The rig's three emulated cards; with ``path`` the output state lives in a shared file.

    File layout (4096 bytes): PCI-1720U state block at 0x000, PCI-1710UL state block at 0x040.
    ``create=False`` attaches to a file another process made (the kill -9 test and ``pneu-safe``).
    """

    def __init__(self, path=None, create: bool = True, analog_in=None, log: bool = True,
                 tio_phys: int = 0xFEBF_F000, tio_len: int = 0x1000):
        self.path = path
        self.file = FileRegion(path, STATE_FILE_SIZE, create=create) if path is not None else None
        ao_state = SubRegion(self.file, AO_STATE_BASE, STATE_BLOCK) if self.file else None
        ai_state = SubRegion(self.file, AI_STATE_BASE, STATE_BLOCK) if self.file else None
        self.ao = Emulator1720(ao_state, log=log)
        self.ai = Emulator1710(ai_state, analog_in=analog_in, log=log)
        self.counter = Emulator6601(tio_phys, tio_len, log=log)

    def regions(self) -> CardRegions:
        return CardRegions(ao=self.ao, ai=self.ai, mite=self.counter.mite, tio=self.counter.tio,
                           tio_phys=self.counter.tio_phys, tio_len=self.counter.tio_len,
                           addresses={key: "emulator" for key in ("pci1720", "pci1710", "pci6601")})

    def wire_loopback(self, ao_channel: int, ai_channel: int) -> None:
        """A wire from PCI-1720U AO ``ao_channel`` to PCI-1710UL AI ``ai_channel`` (the bring-up check)."""
        self.ai.loopback[ai_channel] = lambda: self.ao.output_volts(ao_channel)

    def decoding_off(self, *keys: str) -> None:
        """The named cards ("pci1720", "pci1710", "pci6601") stop decoding: writes lost, reads all-ones."""
        cards = {"pci1720": self.ao, "pci1710": self.ai, "pci6601": self.counter}
        for key in keys:
            if key not in cards:
                raise ValueError(f"decoding_off: unknown card {key!r}; use pci1720, pci1710 or pci6601")
            cards[key].decoding = False

    def clear_logs(self) -> None:
        for region in (self.ao, self.ai, self.counter.mite, self.counter.tio):
            region.clear_log()

    def close(self) -> None:
        if self.file is not None:
            self.file.close()
            self.file = None
