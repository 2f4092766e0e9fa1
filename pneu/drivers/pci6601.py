"""NI PCI-6601: three of its four 32-bit counters as X4 quadrature decoders for the linear encoders.

Register facts: REGISTERS.md 5. BAR0 holds the MITE PCI bridge, which must open a window onto BAR1 (the
TIO counter chip) before any counter register responds (5.1, comedi's window-1 variant). All counter
configuration registers are write-only, so the command word is kept in ``_cmd_shadow``; ARM, LOAD and
DISARM are strobes and never enter the shadow (5.4).
"""

from __future__ import annotations

from pneu.hal.base import HalFault

# MITE (BAR0), REGISTERS.md 5.1
MITE_IODWBSR = 0x0C0
MITE_IODWBSR_1 = 0x0C4
MITE_IODWCR_1 = 0x0F4
MITE_CSIGR = 0x460
MITE_WENAB = 0x80
CSIGR_IMODE_PCI = 0x3     # CSIGR bits 13..12, the MITE's CPU-port interface mode: 3 = PCI (KMITE mite.h)

# TIO chip-wide (BAR1), 5.2
STC_DIO_CONTROL = 0x016
CLOCK_CONFIG = 0x73C
DMA_CONFIG = 0x76C
GLOBAL_INT_CONFIG = 0x770
IO_CONFIG_FIRST = 0x77C
IO_CONFIG_LAST = 0x7A2    # one 16-bit register per PFI pair, PFI 0..39

# Per-counter offsets of counters 0 and 1 (counters 2, 3: + 0x100), 5.3
_PER_COUNTER = {
    "command": (0x00C, 0x00E),
    "sw_save": (0x018, 0x01C),
    "mode": (0x034, 0x036),
    "load_a": (0x038, 0x040),
    "load_b": (0x03C, 0x044),
    "input_select": (0x048, 0x04A),
    "autoincrement": (0x088, 0x08A),
    "int_enable": (0x092, 0x096),
    "counting_mode": (0x0B0, 0x0B2),
    "second_gate": (0x0B4, 0x0B6),
    "dma_config": (0x0B8, 0x0BA),
}
JOINT_STATUS = 0x008      # per pair, R16
JOINT_RESET = 0x090       # per pair, W16

# Command bits, 5.4
CMD_ARM = 0x0001
CMD_SAVE_TRACE = 0x0002
CMD_LOAD = 0x0004
CMD_DISARM = 0x0010
CMD_DIRECTION_HW = 0x0040  # b6..5 = 2: count direction from the UP_DOWN (B) pin
CMD_SYNC_GATE = 0x0100
COUNTING_QUAD_X4 = 0x0003
COUNTING_ALT_SYNC = 0x2000  # forced by KTIO for every quadrature mode; the likely fix for NIF's X4 trouble
SECOND_GATE_UP_DOWN = 0x0080  # gate-2 select 1 (UP_DOWN pin i), gate 2 disabled (5.6 step 9)

N_COUNTERS = 4


def counter_register(counter: int, name: str) -> int:
    """Byte offset in BAR1 of a per-counter register (REGISTERS.md 5.3)."""
    if not 0 <= counter < N_COUNTERS:
        raise ValueError(f"PCI-6601 has counters 0..3, not {counter}")
    return _PER_COUNTER[name][counter & 1] + (0x100 if counter >= 2 else 0)


def pair_base(counter: int) -> int:
    return 0x100 if counter >= 2 else 0x000


def mite_window_size_code(length: int) -> int:
    """log2(BAR1 length) - 1: 11 (0x0B) for a 4 KB BAR (5.1, comedi variant)."""
    if length <= 0 or length & (length - 1):
        raise ValueError(f"BAR1 length {length} is not a power of two")
    return length.bit_length() - 2


class Pci6601:
    """Driver for one PCI-6601. ``counters`` are the counters of encoders A, B, C (cfg.daq.encoder_counters)."""

    def __init__(self, mite, tio, tio_phys: int, tio_len: int, counters=(0, 1, 2), address: str = "?"):
        self.mite, self.tio = mite, tio
        self.address = address  # PCI address (or "emulator") for messages
        self.tio_phys, self.tio_len = int(tio_phys), int(tio_len)
        self.counters = tuple(int(c) for c in counters)
        for c in self.counters:
            counter_register(c, "command")  # range check
        self._cmd_shadow = {c: 0 for c in range(N_COUNTERS)}
        self._cmd = tuple(counter_register(c, "command") for c in self.counters)
        self._save = tuple(counter_register(c, "sw_save") for c in self.counters)
        self._cmd_follow = [0] * len(self.counters)
        self._cmd_freeze = [0] * len(self.counters)

    # ------------------------------------------------------------- board
    def setup_mite(self) -> None:
        """Open MITE window 1 onto BAR1 (comedi variant, REGISTERS.md 5.1)."""
        size_code = mite_window_size_code(self.tio_len)
        self.mite.write32(MITE_IODWBSR, 0)
        self.mite.write32(MITE_IODWBSR_1, (self.tio_phys & 0xFFFFFF00) | MITE_WENAB | size_code)
        self.mite.write32(MITE_IODWCR_1, 0)

    def chip_signature(self) -> int:
        return self.mite.read32(MITE_CSIGR)

    def verify(self) -> int:
        """The MITE answers: its chip signature is not all-ones (memory decoding off, or no card) and reports
        the PCI interface mode (CSIGR bits 13..12 = 3, KMITE). Returns the signature."""
        sig = self.chip_signature()
        if sig == 0xFFFFFFFF or (sig >> 12) & 3 != CSIGR_IMODE_PCI:
            why = ("all ones: memory decoding off or no card" if sig == 0xFFFFFFFF
                   else f"interface-mode field {(sig >> 12) & 3}, expected {CSIGR_IMODE_PCI} (PCI)")
            raise HalFault(f"PCI-6601 at {self.address} does not answer: MITE chip signature reads 0x{sig:08x} ({why})")
        return sig

    def init_board(self) -> None:
        """Chip-wide init (5.6 step 0): STC DIO off, no counter swap, all PFIs unfiltered inputs, no DMA, no IRQ."""
        t = self.tio
        t.write16(STC_DIO_CONTROL, 0)
        t.write32(CLOCK_CONFIG, 0)
        for offset in range(IO_CONFIG_FIRST, IO_CONFIG_LAST + 2, 2):
            t.write16(offset, 0)
        t.write32(DMA_CONFIG, 0x1F1F1F1F)
        t.write32(GLOBAL_INT_CONFIG, 0)

    # ------------------------------------------------------------- counters
    def setup_encoder(self, counter: int, initial_count: int = 0) -> None:
        """Counter as an X4 quadrature decoder, loaded with ``initial_count`` and armed (5.6 steps 1-11)."""
        t = self.tio
        reg = lambda name: counter_register(counter, name)  # noqa: E731 - local shorthand
        odd = counter & 1
        t.write16(reg("command"), CMD_DISARM)                                   # 1
        t.write16(pair_base(counter) + JOINT_RESET, 1 << (2 + odd))             # 2
        t.write16(reg("autoincrement"), 0)                                      # 3
        t.write16(reg("mode"), 0)
        t.write16(reg("input_select"), 0)   # source TB1: only the synchronizing clock in quadrature mode
        t.write16(reg("counting_mode"), 0)
        t.write16(reg("second_gate"), 0)
        t.write16(reg("dma_config"), 0)
        t.write16(reg("int_enable"), 0)     # this counter's TC/gate enables off: we poll
        shadow = CMD_SYNC_GATE                                                  # 4
        t.write16(reg("command"), shadow)
        t.write32(reg("load_a"), initial_count & 0xFFFFFFFF)                    # 5
        t.write32(reg("load_b"), initial_count & 0xFFFFFFFF)
        t.write16(reg("command"), shadow | CMD_LOAD)                            # 6
        t.write16(reg("counting_mode"), COUNTING_ALT_SYNC | COUNTING_QUAD_X4)   # 7
        shadow = CMD_SYNC_GATE | CMD_DIRECTION_HW                               # 8
        t.write16(reg("command"), shadow)
        t.write16(reg("second_gate"), SECOND_GATE_UP_DOWN)                      # 9
        t.write16(reg("command"), shadow | CMD_ARM)                             # 10
        self._cmd_shadow[counter] = shadow
        if counter in self.counters:
            i = self.counters.index(counter)
            self._cmd_follow[i] = shadow & ~CMD_SAVE_TRACE
            self._cmd_freeze[i] = shadow | CMD_SAVE_TRACE
        if not self.is_armed(counter):                                          # 11
            raise HalFault(f"PCI-6601: counter {counter} did not arm (joint status 0x"
                           f"{t.read16(pair_base(counter) + JOINT_STATUS):04x})")

    def setup_encoders(self, initial_count: int = 0) -> None:
        for c in self.counters:
            self.setup_encoder(c, initial_count)

    def is_armed(self, counter: int) -> bool:
        status = self.tio.read16(pair_base(counter) + JOINT_STATUS)
        if status == 0xFFFF:  # nothing decoded the read: BAR1 is not reachable (MITE window, 5.1)
            raise HalFault("PCI-6601: counter chip does not respond (joint status reads 0xffff); "
                           "is the MITE window open and memory decoding enabled?")
        return bool(status & (1 << (8 + (counter & 1))))

    def latch_counts(self, out) -> None:
        """Coherent raw 32-bit counts of the encoder counters into ``out`` (REGISTERS.md 5.7).

        All three are released (SAVE_TRACE = 0) and then frozen (SAVE_TRACE = 1) back to back, so the three
        axes are sampled within a few register accesses of each other; then each save register is read
        twice and, if the two differ (the latch lands on the next source edge and a 32-bit read is not
        atomic), a third time.
        """
        t = self.tio
        cmd = self._cmd
        for i, offset in enumerate(cmd):
            t.write16(offset, self._cmd_follow[i])
        for i, offset in enumerate(cmd):
            t.write16(offset, self._cmd_freeze[i])
        for i, offset in enumerate(self._save):
            a = t.read32(offset)
            b = t.read32(offset)
            out[i] = a if a == b else t.read32(offset)

    def read_count(self, counter: int) -> int:
        """Coherent raw count of one counter."""
        t = self.tio
        offset = counter_register(counter, "command")
        shadow = self._cmd_shadow[counter]
        t.write16(offset, shadow & ~CMD_SAVE_TRACE)
        t.write16(offset, shadow | CMD_SAVE_TRACE)
        save = counter_register(counter, "sw_save")
        a = t.read32(save)
        b = t.read32(save)
        return a if a == b else t.read32(save)
