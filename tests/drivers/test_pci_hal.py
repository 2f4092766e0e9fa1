"""PciHal on the register emulators: open order, per-tick register traffic, units, faults -> ERROR + safe."""

import numpy as np
import pytest

from pneu.drivers import pci1710 as ai_regs
from pneu.drivers.emulators import EmulatedCards
from pneu.drivers.regions import CardRegions
from pneu.hal.base import HalFault, HalState
from pneu.drivers.pcihal import EmulatedPciHal, PciHal


class Recorder:
    """Region proxy putting every access of several cards on one timeline: (card, op, width, offset, value)."""

    def __init__(self, region, card, timeline):
        self.region, self.card, self.timeline = region, card, timeline
        self.size = region.size

    def _log(self, op, width, offset, value):
        self.timeline.append((self.card, op, width, offset, value))
        return value

    def read8(self, o): return self._log("r", 8, o, self.region.read8(o))
    def read16(self, o): return self._log("r", 16, o, self.region.read16(o))
    def read32(self, o): return self._log("r", 32, o, self.region.read32(o))
    def write8(self, o, v): self._log("w", 8, o, v); self.region.write8(o, v)
    def write16(self, o, v): self._log("w", 16, o, v); self.region.write16(o, v)
    def write32(self, o, v): self._log("w", 32, o, v); self.region.write32(o, v)


def recorded_hal(cfg, **kw):
    cards = EmulatedCards(**kw)
    timeline = []
    r = cards.regions()
    regions = CardRegions(ao=Recorder(r.ao, "ao", timeline), ai=Recorder(r.ai, "ai", timeline),
                          mite=Recorder(r.mite, "mite", timeline), tio=Recorder(r.tio, "tio", timeline),
                          tio_phys=r.tio_phys, tio_len=r.tio_len)
    return PciHal(cfg, regions=regions), cards, timeline


def test_open_centres_valves_before_touching_any_other_card(cfg):
    hal, cards, timeline = recorded_hal(cfg)
    assert [cards.ao.output_volts(c) for c in range(4)] == [0.0] * 4   # power-on: 0 V on 0-5 V
    assert cards.ao.range_register == 0x00
    hal.open()
    # the first six accesses are the PCI-1720U centring sequence, nothing else before it, then the
    # read-back that confirms the card took it (issue 19)
    assert timeline[:7] == [("ao", "r", 8, 0x08, 0x00), ("ao", "w", 8, 0x08, 0x15),
                            ("ao", "w", 16, 0x00, 2048), ("ao", "w", 16, 0x02, 2048),
                            ("ao", "w", 16, 0x04, 2048), ("ao", "w", 8, 0x09, 0), ("ao", "r", 8, 0x08, 0x15)]
    assert {t[0] for t in timeline[7:]} == {"ai", "mite", "tio"}
    # the next card touched is the PCI-1710UL, whose init switches every DO (the extruder) off
    ai_first = [t for t in timeline if t[0] == "ai"][:4]
    assert ai_first == [("ai", "w", 16, 0x06, 0), ("ai", "w", 8, 0x09, 0), ("ai", "w", 8, 0x08, 0),
                        ("ai", "w", 16, 0x10, 0)]
    assert [cards.ao.output_volts(c) for c in range(3)] == [5.0, 5.0, 5.0]
    assert cards.ao.output_volts(3) == 0.0 and cards.ao.range_code(3) == 0   # the spare channel is left alone
    # pressure channels 0..5 programmed 0-10 V unipolar
    assert cards.ai.ranges[:6] == [0x0010] * 6
    hal.close()


def test_configure_switches_to_synchronized_update(cfg):
    hal, cards, timeline = recorded_hal(cfg)
    hal.open()
    del timeline[:]
    hal.configure()
    ao = [t[1:] for t in timeline if t[0] == "ao"]
    assert ao[0] == ("w", 8, 0x0F, 1)
    assert cards.ao.sync_mode
    hal.close()


def test_one_tick_register_traffic(cfg):
    hal, cards, timeline = recorded_hal(cfg)
    hal.start()
    del timeline[:]
    hal.read()
    hal.write([6.0, 4.0, 5.0], True)
    tio = [t[1:] for t in timeline if t[0] == "tio"]
    # release then freeze the three counters, then two reads of each SW-save register (REGISTERS.md 5.7)
    assert tio == [("w", 16, 0x00C, 0x0140), ("w", 16, 0x00E, 0x0140), ("w", 16, 0x10C, 0x0140),
                   ("w", 16, 0x00C, 0x0142), ("w", 16, 0x00E, 0x0142), ("w", 16, 0x10C, 0x0142),
                   ("r", 32, 0x018, 0), ("r", 32, 0x018, 0), ("r", 32, 0x01C, 0), ("r", 32, 0x01C, 0),
                   ("r", 32, 0x118, 0), ("r", 32, 0x118, 0)]
    ai = [t[1:4] for t in timeline if t[0] == "ai"]
    scan = [("w", 8, 0x09), ("w", 16, 0x04)] + [("w", 16, 0x00), ("r", 16, 0x06), ("r", 16, 0x00)] * 6
    assert ai == scan + [("r", 16, 0x10), ("w", 16, 0x10)]     # DI read, then DO only because it changed
    ao = [t[1:] for t in timeline if t[0] == "ao"]
    assert ao == [("w", 16, 0, 2458), ("w", 16, 2, 1638), ("w", 16, 4, 2048), ("w", 8, 9, 0)]
    assert not [t for t in timeline if t[0] == "mite"]
    del timeline[:]
    hal.write([6.0, 4.0, 5.0], True)   # extruder unchanged: no DO write
    assert [t[0] for t in timeline] == ["ao"] * 4
    hal.close()


def test_sync_mode_holds_codes_until_strobe(cfg):
    hal = EmulatedPciHal(cfg)
    hal.start()
    ao = hal.cards.ao
    ao.write16(0x00, 3000)   # a latch write without strobe, as a tick cut short would leave it
    assert ao.output_code(0) == 2048 and ao.latch_code(0) == 3000
    hal.write([7.0, 3.0, 5.0], False)
    assert [ao.output_code(c) for c in range(3)] == [2867, 1229, 2048]
    hal.close()


def test_feedback_units_channel_map_and_zero(cfg):
    volts = {0: 1.0, 1: 2.0, 2: 3.0, 3: 4.0, 4: 5.0, 5: 6.0}
    hal = EmulatedPciHal(cfg, analog_in=lambda ch: volts[ch])
    hal.start()
    ctr = hal.cards.counter
    for axis, edges in enumerate((12345, -2000, 7)):
        ctr.move(cfg.daq.encoder_counters[axis], edges)
    hal.set_zero([345, 0, -1000])
    fb = hal.read()
    assert fb.counts.tolist() == [12345, -2000, 7]
    np.testing.assert_allclose(fb.pistons_mm, [12.0, -2.0, 1.007], atol=1e-12)   # 1 um per count, counts grow downward
    # floor(V * 4096 / 10) ADC codes, * 10/4096 bar per code (0-10 bar on 0-10 V)
    expect = np.floor(np.array([1, 2, 3, 4, 5, 6]) * 409.6) * (10 / 4096)
    np.testing.assert_allclose(fb.pressures_bar.reshape(-1), expect, atol=1e-12)
    hal.cards.ai.di = 0xA5A5
    assert hal.read().digital_in == 0xA5A5
    hal.close()


def test_pressure_channel_map_follows_config(cfg):
    cfg2 = cfg.with_overrides({"daq": {"pressure_channels": [[5, 4], [3, 2], [1, 0]]}})
    hal = EmulatedPciHal(cfg2, analog_in=lambda ch: ch + 0.5)
    hal.start()
    fb = hal.read()
    expect = np.floor((np.array([5, 4, 3, 2, 1, 0]) + 0.5) * 409.6) * (10 / 4096)
    np.testing.assert_allclose(fb.pressures_bar.reshape(-1), expect, atol=1e-12)
    hal.close()


@pytest.mark.parametrize("start, moves, expect", [
    (2**32 - 10, [20, 2**31 - 1, 2**31 - 1], [2**32 + 10, 2**32 + 10 + 2**31 - 1, 2**33 + 8]),  # up across 2^32
    (5, [-20, -(2**31 - 1)], [-15, -15 - (2**31 - 1)]),                                          # down across 0
])
def test_extended_counts_across_the_32_bit_wrap(cfg, start, moves, expect):
    hal = EmulatedPciHal(cfg)
    hal.start()
    ctr = hal.cards.counter
    ctr.set_count(0, start)
    hal._ext[0] = start          # as if the axis had reached `start` by itself
    got = []
    for m in moves:
        ctr.move(0, m)
        got.append(int(hal.read().counts[0]))
    assert got == expect
    hal.close()


def test_adc_timeout_is_a_fault_with_valves_centred(cfg):
    hal = EmulatedPciHal(cfg, adc_timeout_s=2e-4)
    hal.start()
    hal.write([9.0, 1.0, 9.0], True)
    hal.cards.ai.fifo_stuck = True
    with pytest.raises(HalFault, match="channel 0 within 0.2 ms"):
        hal.read()
    assert hal.state == HalState.ERROR and "FIFO stayed empty" in hal.error
    assert [hal.cards.ao.output_code(c) for c in range(3)] == [2048] * 3
    assert hal.cards.ai.do_out == 0
    hal.close()


def test_wrong_tag_is_a_fault_never_a_stale_value(cfg):
    hal = EmulatedPciHal(cfg, analog_in=lambda ch: 3.0)
    hal.start()
    fb = hal.read()
    before = fb.pressures_bar.copy()
    hal.write([8.0, 5.0, 5.0], True)
    hal.cards.ai.mistag = {3: 7}
    with pytest.raises(HalFault, match="tagged channel 7, expected 3"):
        hal.read()
    assert hal.state == HalState.ERROR
    assert [hal.cards.ao.output_code(c) for c in range(3)] == [2048] * 3 and hal.cards.ai.do_out == 0
    np.testing.assert_array_equal(fb.pressures_bar, before)   # nothing half-updated was handed out as a new sample
    assert fb.seq == 1
    hal.close()


def test_open_failure_on_a_later_card_still_leaves_valves_centred(cfg):
    cards = EmulatedCards()
    r = cards.regions()
    broken = CardRegions(ao=r.ao, ai=r.ai, mite=r.mite, tio=r.tio, tio_phys=r.tio_phys + 0x1000, tio_len=r.tio_len)
    hal = PciHal(cfg, regions=broken)   # MITE window pointed at the wrong address: BAR1 never answers
    with pytest.raises(HalFault, match="does not respond"):
        hal.open()
    assert [cards.ao.output_volts(c) for c in range(3)] == [5.0] * 3 and cards.ao.range_register == 0x15
    assert cards.ai.do_out == 0


def test_safe_recentres_from_any_card_state(cfg):
    hal = EmulatedPciHal(cfg)
    hal.start()
    ao = hal.cards.ao
    ao.write8(0x08, 0x00)            # someone put the card back on 0-5 V ...
    ao.write16(0x00, 100)
    ao.write8(0x09, 0)
    hal.safe()
    assert ao.range_register == 0x15 and [ao.output_volts(c) for c in range(3)] == [5.0] * 3
    hal.close()


def test_conversion_delay_is_polled_through(cfg):
    hal = EmulatedPciHal(cfg, analog_in=lambda ch: 2.5)
    hal.start()
    hal.cards.ai.conversion_polls = 3
    hal.cards.ai.clear_log()
    fb = hal.read()
    np.testing.assert_allclose(fb.pressures_bar, 2.5)
    status_reads = [e for e in hal.cards.ai.log if e[:3] == ("r", 16, ai_regs.STATUS)]
    assert len(status_reads) == 18 and [e[3] for e in status_reads[:3]] == [0x100, 0x100, 0x000]
    hal.close()


def test_valve_codes_match_calibration_bit_for_bit(cfg):
    from pneu.hal.calibration import Calibration
    hal = EmulatedPciHal(cfg)
    cal = Calibration(cfg)
    rng = np.random.default_rng(7)
    volts = np.concatenate([rng.uniform(-2, 12, (3000, 3)),
                            (np.arange(4096 * 3).reshape(-1, 3) + 0.5) * 10 / 4096,   # exact half-code ties
                            [[0.0, 5.0, 10.0], [9.99, 4.99999, 1e-9]]])
    for v in volts:
        assert hal.valve_codes(v).tolist() == cal.volts_to_dac(v).tolist()
    for bad in ([np.inf, 5, 5], [5, 5], [[5, 5, 5]]):
        with pytest.raises(HalFault, match="3 finite voltages"):
            hal._do_write(bad, False)


def test_open_through_sysfs_regions_centres_valves_then_refuses_a_card_that_does_not_convert(cfg, tmp_path):
    # the real-region path end to end: plain files stand in for the BARs. The valve "card" reads back what
    # was written, so it passes; the PCI-1710UL "card" shows no empty FIFO after the clear, so it is refused
    # before the scan is armed and before the counter card is touched
    from drivers_fakesysfs import rig_sysfs
    rig_sysfs(tmp_path)
    dev = tmp_path / "bus/pci/devices"
    hal = PciHal(cfg, sysfs_root=tmp_path)
    with pytest.raises(HalFault, match=r"^PCI-1710UL at 0000:05:02.0 does not answer: status reads 0x0000 after "
                                       r"the FIFO clear \(expected FIFO empty, no overrun\)$"):
        hal.open()
    ao = (dev / "0000:05:01.0/resource2").read_bytes()
    assert ao[0:6] == b"\x00\x08" * 3 and ao[8] == 0x15 and ao[9] == 0    # centred, 0-10 V, strobed
    ai = (dev / "0000:05:02.0/resource2").read_bytes()
    assert ai[0x10:0x12] == b"\x00\x00" and ai[0x04:0x06] == b"\x05\x05"   # DO off; ranges set up to AI5
    assert (dev / "0000:05:03.0/resource0").read_bytes() == bytes(0x1000)  # the counter card never touched
    assert [(dev / f"0000:05:0{i}.0/enable").read_text() for i in (1, 2)] == ["1", "1"]   # decoding enabled
    assert hal.state.value == "error" and "does not answer" in hal.error and hal.ao is None  # all released
    hal.close()
    assert hal.state.value == "closed"


def test_extended_counts_follow_a_long_random_walk_through_many_wraps(cfg):
    hal = EmulatedPciHal(cfg, log=False)
    hal.start()
    rng = np.random.default_rng(11)
    steps = rng.integers(-(2**30), 2**30, size=(300, 3))
    steps[::7] = 2**31 - 1                    # the largest step the unwrap can tell from its opposite
    expect = np.zeros(3, dtype=np.int64)
    for step in steps:
        for axis in range(3):
            hal.cards.counter.move(axis, int(step[axis]))
        expect += step
        np.testing.assert_array_equal(hal.read().counts, expect)
    assert np.abs(expect).max() > 2**33       # really went round the 32-bit register several times
    hal.close()
