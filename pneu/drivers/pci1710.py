"""Advantech PCI-1710UL: the six chamber pressures (AI), the extruder (DO) and the digital inputs.

Register facts: REGISTERS.md 4 (BAR2, I/O space). Every sample read from the FIFO carries the number of
the channel that produced it (bits 15..12); a sample with the wrong tag, an empty FIFO after the timeout
or a FIFO overrun raises :class:`pneu.hal.HalFault`: the caller never sees a stale value.

The digital-output register is write-only (reading 0x10 returns the inputs), so the outputs live in
``do_shadow`` and every change writes the whole word.
"""

from __future__ import annotations

import time

from pneu.hal.base import HalFault

FIFO = 0x00          # R16 data + tag / W16 software trigger
RANGE = 0x02         # W16 range word for the channel the MUX start points to
MUX = 0x04           # W16 low byte start, high byte stop; resets the scan position
CONTROL = 0x06       # W16 control
STATUS = 0x06        # R16 status
CLEAR_IRQ = 0x08     # W8
CLEAR_FIFO = 0x09    # W8
DIO = 0x10           # W16 DO / R16 DI
BOARD_ID = 0x14      # R8

CONTROL_SW_TRIGGER = 0x0001
STATUS_FE = 0x0100   # FIFO empty
STATUS_FH = 0x0200   # half full
STATUS_FF = 0x0400   # full: samples were lost
RANGE_0_10V = 0x0010  # unipolar 0..10 V, single-ended (REGISTERS.md 4.2)
N_CHANNELS = 16
DEFAULT_TIMEOUT_S = 1e-3  # a conversion takes <= 10 us at 100 kS/s; 1 ms is generous (4.3 step 5)


class Pci1710:
    """Driver for one PCI-1710UL."""

    def __init__(self, region, timeout_s: float = DEFAULT_TIMEOUT_S, clock=time.perf_counter, address: str = "?"):
        self.region = region
        self.address = address  # PCI address (or "emulator") for messages
        self.timeout_s = float(timeout_s)
        self._clock = clock
        self.do_shadow = 0
        self._mux = None
        self._scan = ()
        # False: one MUX write per channel (start = stop) before each trigger, for a card whose software
        # trigger does not advance the scan (unconfirmed, REGISTERS.md 4.3; `pneuctl hw check` measures it)
        self.mux_advances = True

    # ------------------------------------------------------------- set-up
    def reset(self) -> None:
        """Triggers and IRQ off, FIFO and interrupt cleared, all DO off (REGISTERS.md 4.3 initialize)."""
        r = self.region
        r.write16(CONTROL, 0x0000)
        r.write8(CLEAR_FIFO, 0)
        r.write8(CLEAR_IRQ, 0)
        self.write_do(0)

    def set_range(self, channel: int, range_word: int = RANGE_0_10V) -> None:
        """Program one channel's range. Triggers must be off, or the word may land on another channel."""
        _check_channel(channel)
        self.region.write16(MUX, (channel << 8) | channel)
        self.region.write16(RANGE, range_word)

    def start_scan(self, first: int, last: int) -> None:
        """Scan first..last (ranges already programmed), software trigger only."""
        _check_channel(first)
        _check_channel(last)
        if last < first:
            raise ValueError(f"scan {first}..{last}: last channel before first")
        r = self.region
        r.write16(CONTROL, 0x0000)
        r.write8(CLEAR_FIFO, 0)
        r.write8(CLEAR_IRQ, 0)
        self._mux = (last << 8) | first
        self._scan = tuple(range(first, last + 1))
        r.write16(MUX, self._mux)
        r.write16(CONTROL, CONTROL_SW_TRIGGER)

    def stop(self) -> None:
        r = self.region
        r.write16(CONTROL, 0x0000)
        r.write8(CLEAR_FIFO, 0)
        r.write8(CLEAR_IRQ, 0)
        self._mux = None

    @property
    def scan_channels(self) -> tuple[int, ...]:
        return self._scan

    # ------------------------------------------------------------- sampling
    def _wait_sample(self, channel: int) -> int:
        """Poll until the FIFO holds a sample, read it, check its tag; returns the 12-bit code."""
        r = self.region
        deadline = None
        while True:
            status = r.read16(STATUS)
            if status & STATUS_FF:
                raise HalFault(f"PCI-1710UL: A/D FIFO overrun while reading channel {channel} (samples lost)")
            if not status & STATUS_FE:
                break
            now = self._clock()
            if deadline is None:
                deadline = now + self.timeout_s
            elif now > deadline:
                # the process may have been preempted between the status read and the clock read, with
                # the sample arriving meanwhile: look once more before calling it a timeout
                status = r.read16(STATUS)
                if status & STATUS_FF:
                    raise HalFault(f"PCI-1710UL: A/D FIFO overrun while reading channel {channel} (samples lost)")
                if status & STATUS_FE:
                    raise HalFault(f"PCI-1710UL: no sample from channel {channel} within "
                                   f"{self.timeout_s * 1e3:g} ms (A/D FIFO stayed empty)")
                break
        value = r.read16(FIFO)
        tag = value >> 12
        if tag != channel:
            raise HalFault(f"PCI-1710UL: sample tagged channel {tag}, expected {channel} (data dropout)")
        return value & 0x0FFF

    def read_scan(self, out) -> None:
        """One pass over the scan: ``out[i]`` = code of ``scan_channels[i]``.

        The FIFO is cleared and the MUX rewritten first, so the pass starts at the first channel with no
        sample left over from an earlier, interrupted pass.
        """
        if self._mux is None:
            raise HalFault("PCI-1710UL: read_scan before start_scan")
        r = self.region
        r.write8(CLEAR_FIFO, 0)
        r.write16(MUX, self._mux)
        wait = self._wait_sample
        if not self.mux_advances:
            for i, channel in enumerate(self._scan):
                r.write16(MUX, (channel << 8) | channel)
                r.write16(FIFO, 0)
                out[i] = wait(channel)
            return
        for i, channel in enumerate(self._scan):
            r.write16(FIFO, 0)  # software trigger: converts the channel at the scan position
            out[i] = wait(channel)

    def read_raw(self) -> tuple[int, int]:
        """One software trigger in the running scan and the FIFO word as it is: (tag, code), no tag check.
        For the bring-up check, which asks which channel the card converted."""
        r = self.region
        r.write16(FIFO, 0)
        deadline = self._clock() + self.timeout_s
        while r.read16(STATUS) & STATUS_FE:
            if self._clock() > deadline and r.read16(STATUS) & STATUS_FE:
                raise HalFault(f"PCI-1710UL at {self.address}: no sample within {self.timeout_s * 1e3:g} ms")
        value = r.read16(FIFO)
        return value >> 12, value & 0x0FFF

    def read_channel(self, channel: int) -> int:
        """One software-triggered sample of one channel (REGISTERS.md 4.3, K10's single read). Leaves the scan stopped."""
        _check_channel(channel)
        r = self.region
        r.write16(CONTROL, CONTROL_SW_TRIGGER)
        r.write8(CLEAR_FIFO, 0)
        r.write8(CLEAR_IRQ, 0)
        r.write16(MUX, (channel << 8) | channel)
        try:
            r.write16(FIFO, 0)
            return self._wait_sample(channel)
        finally:
            self.stop()

    # ------------------------------------------------------------- digital I/O
    def write_do(self, bits: int) -> None:
        self.do_shadow = bits & 0xFFFF
        self.region.write16(DIO, self.do_shadow)

    def set_do_bit(self, bit: int, on: bool) -> None:
        """Change one output; writes only when the shadow changes."""
        bits = (self.do_shadow | (1 << bit)) if on else (self.do_shadow & ~(1 << bit))
        if bits != self.do_shadow:
            self.write_do(bits)

    def read_di(self) -> int:
        return self.region.read16(DIO)

    def check_answers(self) -> int:
        """Read-only: the status register is not all-ones (what a card with I/O decoding off, or no card,
        returns; a real status has bits 12..15 unused). Returns the status. Used by ``pneu-safe``, which
        changes nothing on this card but the DO word."""
        status = self.region.read16(STATUS)
        if status == 0xFFFF:
            raise HalFault(f"PCI-1710UL at {self.address} does not answer: status reads 0xffff "
                           f"(all ones: I/O decoding off or no card)")
        return status

    def verify(self, channel: int) -> int:
        """The card answers: after :meth:`reset` the status shows an empty FIFO without overrun (not all-ones),
        and one software-triggered conversion of ``channel`` comes back tagged with that channel. Returns its
        code. Leaves the scan stopped."""
        status = self.check_answers()
        if status & (STATUS_FE | STATUS_FF) != STATUS_FE:
            raise HalFault(f"PCI-1710UL at {self.address} does not answer: status reads 0x{status:04x} after "
                           f"the FIFO clear (expected FIFO empty, no overrun)")
        try:
            return self.read_channel(channel)
        except HalFault as exc:
            raise HalFault(f"PCI-1710UL at {self.address} does not answer a conversion: {exc}") from None

    def board_id(self) -> int:
        if self.region.size <= BOARD_ID:
            raise HalFault(f"PCI-1710UL at {self.address}: BAR2 is {self.region.size} bytes, so this card has no "
                           f"board-ID register at 0x{BOARD_ID:02x}")
        return self.region.read8(BOARD_ID) & 0x0F


def _check_channel(channel: int) -> None:
    if not 0 <= channel < N_CHANNELS:
        raise ValueError(f"PCI-1710UL has channels 0..15, not {channel}")
