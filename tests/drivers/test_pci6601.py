"""PCI-6601 driver on the emulator: MITE window, board init, X4 set-up, latch / read-twice, wrap (REGISTERS.md 5)."""

import pytest

from pneu.drivers.emulators import Emulator6601
from pneu.drivers.pci6601 import Pci6601, counter_register, mite_window_size_code
from pneu.hal.base import HalFault
from pneu.hal.calibration import Calibration

PHYS = 0xFEBF_F000


def card(counters=(0, 1, 2)):
    emu = Emulator6601(PHYS, 0x1000)
    return emu, Pci6601(emu.mite, emu.tio, PHYS, 0x1000, counters)


def test_mite_window_one_comedi_variant():
    emu, drv = card()
    assert not emu.window_open
    drv.setup_mite()
    assert emu.mite.log == [("w", 32, 0x0C0, 0), ("w", 32, 0x0C4, PHYS | 0x80 | 0x0B), ("w", 32, 0x0F4, 0)]
    assert emu.window_open
    assert mite_window_size_code(0x1000) == 11 and mite_window_size_code(0x2000) == 12
    with pytest.raises(ValueError):
        mite_window_size_code(0x1800)


def test_counter_chip_is_deaf_until_the_window_opens():
    emu, drv = card()
    drv.init_board()                                   # lost on the bus
    assert emu.chip_regs == {}
    with pytest.raises(HalFault, match="does not respond"):
        drv.is_armed(0)
    drv.setup_mite()
    drv.init_board()
    assert len(emu.chip_regs) == 4 + 20


def test_board_init_sequence():
    emu, drv = card()
    drv.setup_mite()
    drv.init_board()
    io_config = [("w", 16, off, 0) for off in range(0x77C, 0x7A4, 2)]
    assert emu.tio.log == ([("w", 16, 0x016, 0), ("w", 32, 0x73C, 0)] + io_config
                           + [("w", 32, 0x76C, 0x1F1F1F1F), ("w", 32, 0x770, 0)])
    assert len(io_config) == 20                        # PFI 0..39, two per register


@pytest.mark.parametrize("n, base, reset_bit", [(0, 0x000, 0x4), (1, 0x000, 0x8), (2, 0x100, 0x4)])
def test_x4_encoder_set_up_sequence(n, base, reset_bit):
    emu, drv = card()
    drv.setup_mite()
    drv.init_board()
    emu.tio.clear_log()
    drv.setup_encoder(n, initial_count=0)
    o = n & 1
    reg = lambda name: counter_register(n, name)  # noqa: E731
    assert emu.tio.log == [
        ("w", 16, reg("command"), 0x0010),                           # 1 disarm
        ("w", 16, base + 0x090, reset_bit),                          # 2 joint reset of this counter
        ("w", 16, reg("autoincrement"), 0), ("w", 16, reg("mode"), 0), ("w", 16, reg("input_select"), 0),
        ("w", 16, reg("counting_mode"), 0), ("w", 16, reg("second_gate"), 0), ("w", 16, reg("dma_config"), 0),
        ("w", 16, reg("int_enable"), 0),                             # 3
        ("w", 16, reg("command"), 0x0100),                           # 4 SYNC_GATE
        ("w", 32, reg("load_a"), 0), ("w", 32, reg("load_b"), 0),    # 5
        ("w", 16, reg("command"), 0x0104),                           # 6 LOAD
        ("w", 16, reg("counting_mode"), 0x2003),                     # 7 X4 + alternate sync
        ("w", 16, reg("command"), 0x0140),                           # 8 hardware direction
        ("w", 16, reg("second_gate"), 0x0080),                       # 9
        ("w", 16, reg("command"), 0x0141),                           # 10 ARM
        ("r", 16, base + 0x008, 1 << (8 + o) | 1 << (2 + o)),        # 11 armed
    ]
    assert [reg(x) for x in ("command", "sw_save", "load_a", "counting_mode")] == \
        [[0x00C, 0x00E, 0x10C][n], [0x018, 0x01C, 0x118][n], [0x038, 0x040, 0x138][n], [0x0B0, 0x0B2, 0x1B0][n]]


def armed_card():
    emu, drv = card()
    drv.setup_mite()
    drv.init_board()
    drv.setup_encoders(0)
    emu.tio.clear_log()
    return emu, drv


def test_x4_counts_every_edge_both_ways_and_initial_load():
    emu, drv = armed_card()
    emu.move(0, 1000)
    emu.move(1, -250)
    out = [None] * 3
    drv.latch_counts(out)
    assert out == [1000, 2**32 - 250, 0]
    drv.setup_encoder(2, initial_count=-5)
    assert drv.read_count(2) == 2**32 - 5


def test_latch_sequence_reads_twice():
    emu, drv = armed_card()
    emu.move(2, 77)
    out = [0] * 3
    drv.latch_counts(out)
    assert emu.tio.log == [("w", 16, 0x00C, 0x0140), ("w", 16, 0x00E, 0x0140), ("w", 16, 0x10C, 0x0140),
                           ("w", 16, 0x00C, 0x0142), ("w", 16, 0x00E, 0x0142), ("w", 16, 0x10C, 0x0142),
                           ("r", 32, 0x018, 0), ("r", 32, 0x018, 0), ("r", 32, 0x01C, 0), ("r", 32, 0x01C, 0),
                           ("r", 32, 0x118, 77), ("r", 32, 0x118, 77)]
    assert out == [0, 0, 77]


def test_latched_value_is_frozen_while_the_axis_moves():
    emu, drv = armed_card()
    emu.move(0, 10)
    out = [0] * 3
    drv.latch_counts(out)
    emu.move(0, 500)                    # SAVE_TRACE still 1: the save register holds the latched count
    assert emu.tio.read32(0x018) == 10
    drv.latch_counts(out)
    assert out[0] == 510


def test_torn_latch_takes_a_third_read():
    emu, drv = armed_card()
    emu.move(1, 100)
    emu.glitch_next_latch(1, 3)         # an edge arrives between the latch command and the first read
    out = [0] * 3
    drv.latch_counts(out)
    reads = [e for e in emu.tio.log if e[:3] == ("r", 32, 0x01C)]
    assert [e[3] for e in reads] == [100, 103, 103] and out[1] == 103


def test_disarmed_or_misconfigured_counter_does_not_count():
    emu, drv = armed_card()
    emu.tio.write16(0x00C, 0x0010)      # DISARM strobe
    emu.move(0, 40)
    assert drv.read_count(0) == 0
    emu.tio.write16(0x0B2, 0x0003)      # X4 without the alternate-sync bit (the NIF symptom)
    emu.move(1, 40)
    assert drv.read_count(1) == 0


@pytest.mark.parametrize("start, step", [(2**32 - 3, 7), (2, -7)])
def test_wrap_at_2_to_the_32_and_unwrap(start, step):
    emu, drv = armed_card()
    emu.set_count(0, start)
    prev = Calibration.signed32(drv.read_count(0))
    emu.move(0, step)
    raw = drv.read_count(0)
    assert raw == (start + step) % 2**32                   # the 32-bit register wrapped
    assert Calibration.unwrap_counts(prev, raw) == Calibration.signed32(start) + step


def test_arm_check_fails_when_the_counter_stays_disarmed():
    emu, drv = card()
    drv.setup_mite()
    drv.init_board()
    emu.command = lambda n, v, orig=emu.command: orig(n, v & ~0x0001)   # a board that ignores ARM
    with pytest.raises(HalFault, match="counter 0 did not arm"):
        drv.setup_encoder(0)


def test_write_only_registers_cannot_be_read_back():
    from pneu.drivers.emulators import EmulatorAccessError
    emu, drv = armed_card()
    with pytest.raises(EmulatorAccessError):
        emu.tio.read16(0x00C)           # command register
    with pytest.raises(EmulatorAccessError):
        emu.tio.read32(0x038)           # Load A of counter 0 shares no readable register
    with pytest.raises(EmulatorAccessError):
        emu.tio.write32(0x00C, 1)       # a 16-bit register written 32 bits wide


def test_window_variants_the_emulator_accepts():
    emu, _ = card()
    emu.mite.write32(0x0C0, PHYS | 0x80)              # XPC's 6601 branch: window 0, no size bits
    assert emu.window_open
    emu.mite.write32(0x0C0, 0)
    emu.mite.write32(0x0C4, PHYS | 0x80 | 0x0C)       # window 1 with the size code of an 8 KB BAR
    assert not emu.window_open
    emu.mite.write32(0x0C4, (PHYS + 0x1000) | 0x80 | 0x0B)   # another bus address
    assert not emu.window_open
