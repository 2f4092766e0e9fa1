"""PCI-1720U driver on the emulator: exact register sequences (REGISTERS.md 3.3) and what the DACs then output."""

import pytest

from pneu.drivers.emulators import Emulator1720
from pneu.drivers.pci1720 import RANGE_0_10V, RANGE_PM10V, Pci1720, code_to_volts


def test_range_read_modify_write_keeps_other_channels():
    emu = Emulator1720()
    emu.write8(0x08, 0xC0)            # channel 3 on +-10 V, set by someone else
    emu.clear_log()
    drv = Pci1720(emu, (0, 1, 2))
    assert drv.set_ranges(RANGE_0_10V) == 0xD5
    assert emu.log == [("r", 8, 0x08, 0xC0), ("w", 8, 0x08, 0xD5)]
    assert [emu.range_code(c) for c in range(4)] == [1, 1, 1, 3]
    assert drv.ranges() == (1, 1, 1, 3)


def test_centre_from_power_on_goes_straight_from_0_to_5_volts():
    emu = Emulator1720()
    seen = []
    emu.on_update = lambda e: seen.append([e.output_volts(c) for c in range(3)])
    emu.write8(0x08, 0x00)            # nothing changes the outputs before the codes arrive ...
    assert emu.range_register == 0 and [emu.output_volts(c) for c in range(4)] == [0.0] * 4
    emu.clear_log()
    Pci1720(emu, (0, 1, 2)).centre(2048)
    assert emu.log == [("r", 8, 0x08, 0x00), ("w", 8, 0x08, 0x15), ("w", 16, 0x00, 2048), ("w", 16, 0x02, 2048),
                       ("w", 16, 0x04, 2048), ("w", 8, 0x09, 0)]
    # immediate mode at power-on: each valve steps 0 -> 5 V on its own write, never to an intermediate value
    assert seen == [[5.0, 0.0, 0.0], [5.0, 5.0, 0.0], [5.0, 5.0, 5.0]]


def test_centre_in_sync_mode_after_a_crash():
    emu = Emulator1720()
    drv = Pci1720(emu, (0, 1, 2))
    drv.set_ranges(RANGE_0_10V)
    drv.set_sync_mode(True)
    drv.write_codes([4000, 100, 3000])
    emu.write16(0x00, 50)             # latch written, strobe never came (process killed mid-tick)
    assert [emu.output_code(c) for c in range(3)] == [4000, 100, 3000]
    drv.centre(2048)
    assert [emu.output_code(c) for c in range(3)] == [2048] * 3 and emu.sync_mode


def test_synchronized_update_changes_all_channels_on_the_strobe_only():
    emu = Emulator1720()
    drv = Pci1720(emu, (2, 0, 1))    # valve A on AO2, B on AO0, C on AO1
    drv.set_ranges(RANGE_0_10V)
    drv.set_sync_mode(True)
    assert emu.log[-1] == ("w", 8, 0x0F, 1)
    emu.clear_log()
    drv.write_codes([1000, 2000, 3000])
    assert emu.log == [("w", 16, 0x04, 1000), ("w", 16, 0x00, 2000), ("w", 16, 0x02, 3000), ("w", 8, 0x09, 0)]
    assert [emu.output_code(c) for c in (2, 0, 1)] == [1000, 2000, 3000]
    emu.write16(0x04, 1234)           # without the strobe the DAC keeps its value
    assert emu.output_code(2) == 1000 and emu.latch_code(2) == 1234


def test_immediate_mode_and_byte_writes():
    emu = Emulator1720()
    drv = Pci1720(emu, (0, 1, 2))
    drv.set_sync_mode(False)
    drv.write_code(1, 0x1ABC)         # masked to 12 bits, output follows at once
    assert emu.output_code(1) == 0xABC
    emu.write8(0x04, 0x34)            # low byte alone: output unchanged
    assert emu.output_code(2) == 0
    emu.write8(0x05, 0x12)            # high byte completes the code
    assert emu.output_code(2) == 0x234


@pytest.mark.parametrize("code, range_code, volts", [(0x000, 1, 0.0), (0x800, 1, 5.0), (0xFFF, 1, 9.99755859375),
                                                     (0x800, 0, 2.5), (0x000, 3, -10.0), (0xC00, 2, 2.5)])
def test_code_to_volts_tables(code, range_code, volts):
    assert code_to_volts(code, range_code) == pytest.approx(volts, abs=1e-12)


def test_range_change_scales_the_held_code():
    emu = Emulator1720()
    drv = Pci1720(emu, (0,))
    drv.write_code(0, 0x800)
    assert emu.output_volts(0) == 2.5      # 0-5 V power-on range
    drv.set_ranges(RANGE_PM10V)
    assert emu.output_volts(0) == 0.0
    assert Pci1720(emu).board_id() == 0


def test_board_id_beyond_a_16_byte_bar_is_a_hal_fault_not_a_value_error():
    from pneu.drivers.regions import MemoryRegion
    from pneu.hal.base import HalFault
    assert Pci1720(Emulator1720(board_id=0xB)).board_id() == 0xB          # 32-byte BAR2: read at 0x14
    short = Pci1720(MemoryRegion(16), address="0000:05:01.0")
    with pytest.raises(HalFault, match=r"^PCI-1720U at 0000:05:01.0: BAR2 is 16 bytes, so this card has no "
                                       r"board-ID register at 0x14$"):
        short.board_id()


def test_verify_accepts_the_read_back_and_refuses_all_ones():
    from pneu.hal.base import HalFault
    emu = Emulator1720()
    ao = Pci1720(emu)
    ao.verify(ao.centre(2048))                                              # 0x15 written, 0x15 read
    emu.decoding = False
    with pytest.raises(HalFault, match=r"reads 0xff after writing 0xd5 \(all ones"):
        ao.verify(ao.centre(2048))
    emu.decoding = True
    emu.state.write16(Emulator1720._RANGE, 0x3F)                            # another writer changed it meanwhile
    with pytest.raises(HalFault, match=r"reads 0x3f after writing 0x15 \(a different value\)"):
        ao.verify(0x15)
