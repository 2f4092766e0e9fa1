"""Advantech PCI-1720U: four isolated 12-bit analog outputs; AO0-2 drive the MPYE-5 valves.

Register facts: REGISTERS.md 3 (BAR2, I/O space). The driver speaks DAC codes; volts <-> codes for the
valves go through :class:`pneu.hal.calibration.Calibration` (0-10 V, code = V * 4096 / 10).

Why the order of :meth:`Pci1720.centre` matters: the card powers up on its 0-5 V range with every output at
0 V, which on an MPYE-5 is a fully open valve (REGISTERS.md 3.2). Switching the range to 0-10 V first
keeps the code 0 output at 0 V (no new motion), and only then is the centre code written and strobed,
so the output goes from 0 V straight to 5 V whatever mode (immediate or synchronized) the card is in.
"""

from __future__ import annotations

from pneu.hal.base import HalFault

DATA = 0x00          # + 2c: channel c code, W16 (or W8 low then W8 high)
RANGE = 0x08         # R/W8, 2 bits per channel
SYNC_STROBE = 0x09   # W8: update all channels at once (sync mode)
SYNC_CONTROL = 0x0F  # R/W8: bit 0 = synchronized mode
BOARD_ID = 0x14      # R8: DIP switch, bits 3..0

RANGE_0_5V, RANGE_0_10V, RANGE_PM5V, RANGE_PM10V = 0, 1, 2, 3
CODE_MASK = 0x0FFF
N_CHANNELS = 4


def code_to_volts(code: int, range_code: int) -> float:
    """Output voltage of a code on a range (REGISTERS.md 3.2, the manual's /4096 tables)."""
    code &= CODE_MASK
    if range_code == RANGE_0_5V:
        return 5.0 * code / 4096
    if range_code == RANGE_0_10V:
        return 10.0 * code / 4096
    if range_code == RANGE_PM5V:
        return 5.0 * (code - 2048) / 2048
    if range_code == RANGE_PM10V:
        return 10.0 * (code - 2048) / 2048
    raise ValueError(f"PCI-1720U range code {range_code} is not 0..3")


class Pci1720:
    """Driver for one PCI-1720U. ``channels`` are the AO channels of valves A, B, C (cfg.daq.valve_channels)."""

    def __init__(self, region, channels=(0, 1, 2), address: str = "?"):
        self.region = region
        self.address = address  # PCI address (or "emulator") for messages
        self.channels = tuple(int(c) for c in channels)
        for c in self.channels:
            if not 0 <= c < N_CHANNELS:
                raise ValueError(f"PCI-1720U has channels 0..3, not {c}")
        self._data_offsets = tuple(DATA + 2 * c for c in self.channels)

    # ------------------------------------------------------------- set-up
    def set_ranges(self, range_code: int = RANGE_0_10V, channels=None) -> int:
        """Read-modify-write of the range register (3.3): only the named channels change. Returns the new value."""
        r = self.region.read8(RANGE)
        for c in self.channels if channels is None else channels:
            r = (r & ~(3 << (2 * c))) | ((range_code & 3) << (2 * c))
        self.region.write8(RANGE, r & 0xFF)
        return r & 0xFF

    def ranges(self) -> tuple[int, ...]:
        """The range code of every channel, read back from the range register."""
        r = self.region.read8(RANGE)
        return tuple((r >> (2 * c)) & 3 for c in range(N_CHANNELS))

    def set_sync_mode(self, synchronized: bool) -> None:
        """SC0 = 1: codes are held until the 0x09 strobe, so all valves change together each tick."""
        self.region.write8(SYNC_CONTROL, 1 if synchronized else 0)

    def sync_mode(self) -> bool:
        return bool(self.region.read8(SYNC_CONTROL) & 1)

    def board_id(self) -> int:
        """DIP switch, bits 3..0. K20 reads 0x14, but KOLD reserved only 16 bytes of BAR2 (REGISTERS.md 2)."""
        if self.region.size <= BOARD_ID:
            raise HalFault(f"PCI-1720U at {self.address}: BAR2 is {self.region.size} bytes, so this card has no "
                           f"board-ID register at 0x{BOARD_ID:02x}")
        return self.region.read8(BOARD_ID) & 0x0F

    def verify(self, written: int) -> None:
        """The card answers: the range register reads back ``written`` (the value just stored), not all-ones.

        With I/O decoding off, or no card behind the address, writes are lost and reads return all-ones, so
        the centring writes would have vanished and the valves still be at their power-up 0 V (fully open).
        A range value of 0xff (every channel +-10 V) is never written: the valve channels get code 1.
        """
        got = self.region.read8(RANGE)
        if got != written & 0xFF:
            why = "all ones: I/O decoding off or no card" if got == 0xFF else "a different value"
            raise HalFault(f"PCI-1720U at {self.address} does not answer: range register reads 0x{got:02x} after "
                           f"writing 0x{written & 0xFF:02x} ({why}); valves NOT centred")

    # ------------------------------------------------------------- outputs
    def write_code(self, channel: int, code: int) -> None:
        """One channel, one 16-bit write (immediate mode: the output changes now)."""
        self.region.write16(DATA + 2 * channel, int(code) & CODE_MASK)

    def write_codes(self, codes) -> None:
        """Codes for the valve channels (in ``channels`` order), then the strobe: all change together (3.3)."""
        region = self.region
        for offset, code in zip(self._data_offsets, codes):
            region.write16(offset, int(code) & CODE_MASK)
        region.write8(SYNC_STROBE, 0)

    def centre(self, centre_code: int) -> int:
        """Valves to centre from any card state: range 0-10 V first, then the codes, then the strobe.

        Returns the range value written, for :meth:`verify`."""
        written = self.set_ranges(RANGE_0_10V)
        self.write_codes([centre_code] * len(self.channels))
        return written
