"""PCI-1710UL driver on the emulator: init, ranges, scan, tag check, timeout, FIFO, DO shadow (REGISTERS.md 4.3)."""


import pytest

from pneu.drivers.emulators import Emulator1710, ai_code
from pneu.drivers.pci1710 import Pci1710
from pneu.hal.base import HalFault


def test_init_sequence():
    emu = Emulator1710()
    drv = Pci1710(emu)
    drv.reset()
    assert emu.log == [("w", 16, 0x06, 0), ("w", 8, 0x09, 0), ("w", 8, 0x08, 0), ("w", 16, 0x10, 0)]
    assert drv.do_shadow == 0 and emu.do_out == 0


def test_range_programming_uses_the_mux_start_as_pointer():
    emu = Emulator1710()
    drv = Pci1710(emu)
    drv.reset()
    emu.clear_log()
    for ch in range(6):
        drv.set_range(ch)
    assert emu.log == [e for ch in range(6) for e in (("w", 16, 0x04, (ch << 8) | ch), ("w", 16, 0x02, 0x0010))]
    assert emu.ranges[:7] == [0x10] * 6 + [0]


def test_range_with_a_trigger_on_lands_on_the_wrong_channel():
    # why set_range must run with the triggers off: the emulator follows the manual's warning
    emu = Emulator1710()
    drv = Pci1710(emu)
    drv.start_scan(0, 5)
    emu.write16(0x00, 0)
    emu.write16(0x00, 0)              # scan position now 2
    emu.write16(0x02, 0x0010)         # meant for the MUX start channel 0
    assert emu.ranges[0] == 0 and emu.ranges[2] == 0x10


def scanning(volts, first=0, last=5, **knobs):
    emu = Emulator1710()
    emu.input_v[: len(volts)] = volts
    for k, v in knobs.items():
        setattr(emu, k, v)
    drv = Pci1710(emu)
    drv.reset()
    for ch in range(first, last + 1):
        drv.set_range(ch)
    drv.start_scan(first, last)
    emu.clear_log()
    return emu, drv


def test_scan_sequence_and_codes():
    emu, drv = scanning([0.0, 1.0, 2.5, 5.0, 9.99, 12.0])
    out = [None] * 6
    drv.read_scan(out)
    assert out == [0, 409, 1024, 2048, 4091, 4095]   # floor(V * 4096 / 10), clipped at 4095
    expect = [("w", 8, 0x09, 0), ("w", 16, 0x04, 0x0500)]
    for ch, code in enumerate(out):
        expect += [("w", 16, 0x00, 0), ("r", 16, 0x06, 0x0000), ("r", 16, 0x00, (ch << 12) | code)]
    assert emu.log == expect
    drv.read_scan(out)                                # the next pass starts at channel 0 again
    assert out == [0, 409, 1024, 2048, 4091, 4095]


def test_scan_of_an_offset_channel_range():
    emu, drv = scanning([0] * 10 + [1.0, 2.0, 3.0], first=10, last=12)
    out = [0] * 3
    drv.read_scan(out)
    assert out == [409, 819, 1228] and drv.scan_channels == (10, 11, 12)


def test_wrong_tag_raises_and_names_both_channels():
    emu, drv = scanning([1.0] * 6, mistag={4: 9})
    out = [None] * 6
    with pytest.raises(HalFault, match="sample tagged channel 9, expected 4"):
        drv.read_scan(out)
    assert out[:4] == [409] * 4 and out[4:] == [None, None]   # the bad sample never reached out[]


def test_fifo_timeout_raises_within_bounded_time():
    emu, drv = scanning([1.0] * 6)
    drv.timeout_s = 5e-4
    out = [0] * 6
    drv.read_scan(out)
    emu.fifo_stuck = True
    # the deadline on a clock the test drives (0.1 ms per look), so a loaded machine cannot stretch it:
    # the driver gives up after the 0.5 ms of its timeout, i.e. within 5 looks plus the first and the re-read
    ticks = []

    def clock():
        if len(ticks) > 1000:
            raise AssertionError("the driver never gave up on the empty FIFO")
        ticks.append(len(ticks) * 1e-4)
        return ticks[-1]

    drv._clock = clock
    with pytest.raises(HalFault, match="no sample from channel 0 within 0.5 ms"):
        drv.read_scan(out)
    assert len(ticks) <= 7
    # without the FE poll the read would have returned the stale word of the last pass:
    assert emu.read16(0x00) == (5 << 12) | 409


def test_stale_sample_from_an_interrupted_pass_is_cleared():
    emu, drv = scanning([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    emu.write16(0x00, 0)              # a trigger from a pass that was cut short leaves a channel-0 sample
    emu.input_v[0] = 7.0
    out = [0] * 6
    drv.read_scan(out)
    assert out[0] == 2867             # the fresh 7 V sample, not the stale 1 V one


def test_fifo_overrun_is_a_fault():
    emu, drv = scanning([1.0] * 6)
    emu.control = 1
    for _ in range(4097):
        emu.write16(0x00, 0)
    assert emu.read16(0x06) & 0x0700 == 0x0600        # half full + full (overrun), not empty
    with pytest.raises(HalFault, match="overrun"):
        drv._wait_sample(0)


def test_software_trigger_needs_the_trigger_source_enabled():
    emu = Emulator1710()
    drv = Pci1710(emu)
    drv.reset()
    emu.write16(0x00, 0)
    assert emu.read16(0x06) == 0x0100                 # still empty: control bit 0 was off


def test_single_channel_read_sequence():
    emu = Emulator1710()
    emu.input_v[7] = 3.3
    drv = Pci1710(emu)
    drv.reset()
    drv.set_range(7)
    emu.clear_log()
    assert drv.read_channel(7) == 1351
    assert emu.log == [("w", 16, 0x06, 1), ("w", 8, 0x09, 0), ("w", 8, 0x08, 0), ("w", 16, 0x04, 0x0707),
                       ("w", 16, 0x00, 0), ("r", 16, 0x06, 0), ("r", 16, 0x00, (7 << 12) | 1351),
                       ("w", 16, 0x06, 0), ("w", 8, 0x09, 0), ("w", 8, 0x08, 0)]


def test_do_is_write_only_and_kept_in_a_shadow():
    emu = Emulator1710()
    emu.di = 0x00F0
    drv = Pci1710(emu)
    drv.reset()
    emu.clear_log()
    drv.set_do_bit(0, True)
    drv.set_do_bit(3, True)
    drv.set_do_bit(3, True)          # no change, no write
    drv.set_do_bit(0, False)
    assert emu.log == [("w", 16, 0x10, 0x0001), ("w", 16, 0x10, 0x0009), ("w", 16, 0x10, 0x0008)]
    assert emu.do_out == 0x0008
    assert drv.read_di() == 0x00F0   # reading 0x10 returns the inputs, not the outputs


@pytest.mark.parametrize("volts, word, code", [(5.0, 0x0010, 2048), (-5.0, 0x0000, 0), (0.0, 0x0000, 2048),
                                               (2.5, 0x0000, 3072), (9.0, 0x0004, 3891), (1.0, 0x0011, 819)])
def test_emulated_adc_ranges(volts, word, code):
    assert ai_code(volts, word) == code


def test_sample_arriving_while_preempted_past_the_deadline_is_not_a_timeout():
    # status empty, deadline set; status still empty; then the process was preempted past the deadline and
    # the sample arrived meanwhile: the status is read once more and the sample taken
    emu = Emulator1710()
    emu.input_v[2] = 4.0
    emu.conversion_polls = 3
    clock = iter([0.0, 5.0, 5.0, 5.0])
    ai = Pci1710(emu, timeout_s=1e-3, clock=lambda: next(clock))
    ai.set_range(2)
    assert ai.read_channel(2) == ai_code(4.0, 0x0010)
    status_reads = [e for e in emu.log if e[:3] == ("r", 16, 0x06)]
    assert len(status_reads) == 3
    # a sample that still has not arrived on the second look is a timeout
    emu.fifo_stuck = True
    clock = iter([0.0, 5.0])
    ai._clock = lambda: next(clock)
    with pytest.raises(HalFault, match="no sample from channel 2 within 1 ms"):
        ai.read_channel(2)


def test_verify_needs_an_empty_fifo_and_a_tagged_conversion():
    emu = Emulator1710()
    emu.input_v[3] = 2.5
    ai = Pci1710(emu, address="0000:05:02.0")
    ai.reset()
    ai.set_range(3)
    assert ai.verify(3) == ai_code(2.5, 0x0010) == 1024
    emu.mistag[3] = 7
    with pytest.raises(HalFault, match=r"^PCI-1710UL at 0000:05:02.0 does not answer a conversion: "
                                       r"PCI-1710UL: sample tagged channel 7, expected 3"):
        ai.verify(3)
    emu.decoding = False
    with pytest.raises(HalFault, match=r"status reads 0xffff \(all ones"):
        ai.verify(3)
    with pytest.raises(HalFault, match=r"status reads 0xffff"):
        ai.check_answers()
