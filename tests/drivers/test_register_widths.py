"""Every register is accessed at its documented width (REGISTERS.md 3.1, 4.1, 5.1-5.3; issue 19 item 2).

The table below is transcribed from REGISTERS.md, not from the drivers' constants. Two runs check it:
on the emulators (a whole backend lifecycle and the bring-up fact steps, every access logged), and on
file-backed mappings through the real shims (:mod:`pneu.drivers.shims`), where the regions log the width of
each pread/pwrite or load/store call they actually make.
"""

import io

import pytest

from pneu.cli import cmd_hw
from pneu.drivers.pci1710 import Pci1710
from pneu.drivers.pci1720 import Pci1720
from pneu.drivers.pci6601 import Pci6601
from pneu.drivers.pcihal import EmulatedPciHal
from pneu.drivers.regions import FileRegion, IoPortRegion

# (op, offset) -> width in bits, REGISTERS.md
PCI1720 = {("w", 0x00): {16, 8}, ("w", 0x01): {8}, ("w", 0x02): {16, 8}, ("w", 0x03): {8}, ("w", 0x04): {16, 8},
           ("w", 0x05): {8}, ("w", 0x06): {16, 8}, ("w", 0x07): {8}, ("r", 0x08): {8}, ("w", 0x08): {8},
           ("w", 0x09): {8}, ("r", 0x0F): {8}, ("w", 0x0F): {8}, ("r", 0x14): {8}}
PCI1710 = {("r", 0x00): {16}, ("w", 0x00): {16}, ("w", 0x02): {16}, ("w", 0x04): {16}, ("w", 0x06): {16},
           ("r", 0x06): {16}, ("w", 0x08): {8}, ("w", 0x09): {8}, ("r", 0x10): {16}, ("w", 0x10): {16},
           ("r", 0x14): {8}}
MITE = {("w", 0xC0): {32}, ("w", 0xC4): {32}, ("w", 0xF4): {32}, ("r", 0x460): {32}}
TIO = {("w", 0x016): {16}, ("w", 0x73C): {32}, ("w", 0x76C): {32}, ("w", 0x770): {32}}
TIO.update({("w", off): {16} for off in range(0x77C, 0x7A4, 2)})                      # IO config
for pair in (0x000, 0x100):
    TIO.update({("r", pair + 0x008): {16}, ("w", pair + 0x090): {16}})                  # joint status / reset
    for odd in (0, 1):
        for w16 in ((0x00C, 0x00E), (0x034, 0x036), (0x048, 0x04A), (0x088, 0x08A), (0x092, 0x096),
                    (0x0B0, 0x0B2), (0x0B4, 0x0B6), (0x0B8, 0x0BA)):
            TIO[("w", pair + w16[odd])] = {16}
        for w32 in ((0x038, 0x040), (0x03C, 0x044)):
            TIO[("w", pair + w32[odd])] = {32}
        TIO[("r", pair + (0x018, 0x01C)[odd])] = {32}                                    # SW save
DOCUMENTED = {"ao": PCI1720, "ai": PCI1710, "mite": MITE, "tio": TIO}


def undocumented(card, accesses):
    table = DOCUMENTED[card]
    return sorted({(op, w, hex(off)) for op, w, off, *_ in accesses if w not in table.get((op, off), set())})


def test_every_emulator_access_of_a_backend_lifecycle_and_the_fact_steps_is_at_its_documented_width(cfg, tmp_path):
    hal = EmulatedPciHal(cfg, analog_in=lambda ch: 2.0)
    hal.cards.wire_loopback(3, 15)
    hal.start()
    for i in range(3):
        hal.cards.counter.move(0, 100)
        hal.read()
        hal.write([5.5, 4.5, 5.0], i == 1)
    hal.safe()
    hal.close()
    ops = cmd_hw.ScriptedOperator({"loopback_wired": True, "encoder_A_down": True, "encoder_A_up": True})
    hal2 = EmulatedPciHal(cfg)
    hal2.cards.wire_loopback(3, 15)
    cmd_hw.run_check(hal2, cfg, lambda: False, samples=1, out=io.StringIO(), operator=ops, emulated=True)
    seen = {}
    for h in (hal, hal2):
        for card, region in (("ao", h.cards.ao), ("ai", h.cards.ai), ("mite", h.cards.counter.mite),
                             ("tio", h.cards.counter.tio)):
            assert undocumented(card, region.log) == [], card
            seen[card] = seen.get(card, set()) | {(op, off) for op, _, off, _ in region.log}
    # the runs reached most of the map, not just a corner of it
    assert {k: len(v) for k, v in seen.items()} == {"ao": 8, "ai": 10, "mite": 4, "tio": 61}


def files(tmp_path):
    for name, size in (("ao", 0x20), ("ai", 0x20), ("mite", 0x1000), ("tio", 0x1000)):
        (tmp_path / name).write_bytes(bytes(size))
    mite = bytearray(0x1000)
    mite[0x460:0x464] = (0x3E00).to_bytes(4, "little")            # a chip signature that verifies
    (tmp_path / "mite").write_bytes(bytes(mite))
    tio = bytearray(0x1000)
    for pair in (0x000, 0x100):
        tio[pair + 8:pair + 10] = (0x0300).to_bytes(2, "little")  # both counters of the pair read as armed
    (tmp_path / "tio").write_bytes(bytes(tio))


def test_every_shim_call_on_file_backed_mappings_is_at_its_documented_width(tmp_path):
    files(tmp_path)
    trace = {k: [] for k in DOCUMENTED}
    ao_r = IoPortRegion(str(tmp_path / "ao"), trace=trace["ao"])
    ai_r = IoPortRegion(str(tmp_path / "ai"), trace=trace["ai"])
    mite_r = FileRegion(str(tmp_path / "mite"), 0x1000, trace=trace["mite"])
    tio_r = FileRegion(str(tmp_path / "tio"), 0x1000, trace=trace["tio"])
    ao = Pci1720(ao_r)
    ao.verify(ao.centre(2048))
    ao.set_sync_mode(True)
    ao.write_codes([2100, 2000, 2048])
    assert ao.board_id() == 0 and ao.sync_mode()
    ai = Pci1710(ai_r)
    ai.reset()
    ai.set_range(0)
    ai.start_scan(0, 0)
    out = [None]
    ai.read_scan(out)                                              # the trigger's 0 reads back as channel 0, code 0
    ai.set_do_bit(0, True)
    assert out == [0] and ai.read_di() == 0x0001 and ai.board_id() == 0
    ctr = Pci6601(mite_r, tio_r, 0xFEBFF000, 0x1000, (0, 1, 2))
    assert ctr.verify() == 0x3E00
    ctr.setup_mite()
    ctr.init_board()
    ctr.setup_encoders(0)
    counts = [0, 0, 0]
    ctr.latch_counts(counts)
    ctr.read_count(3 - 1)
    for card in DOCUMENTED:
        assert trace[card], card
        assert undocumented(card, trace[card]) == [], card
    # one shim call per driver access: e.g. the centring is RMW of 0x08, three W16, the strobe, the read-back
    assert trace["ao"][:7] == [("r", 8, 0x08), ("w", 8, 0x08), ("w", 16, 0x00), ("w", 16, 0x02), ("w", 16, 0x04),
                               ("w", 8, 0x09), ("r", 8, 0x08)]
    # and the bytes landed where and how wide the trace says
    raw = (tmp_path / "ao").read_bytes()
    assert raw[0:6] == bytes.fromhex("3408d007" "0008") and raw[8] == 0x15 and raw[0x0F] == 1
    assert (tmp_path / "mite").read_bytes()[0xC4:0xC8] == (0xFEBFF000 | 0x80 | 0x0B).to_bytes(4, "little")
    assert (tmp_path / "ai").read_bytes()[0x10:0x12] == b"\x01\x00"
    for r in (ao_r, ai_r, mite_r, tio_r):
        r.close()


def test_a_mapped_store_changes_only_its_own_bytes_and_makes_one_call(tmp_path):
    path = tmp_path / "bar"
    path.write_bytes(bytes(range(256)) * 16)
    trace = []
    r = FileRegion(str(path), 4096, trace=trace)
    r.write16(0x00C, 0xBEEF)
    r.write32(0x018, 0x01020304)
    r.write8(0x021, 0x7F)
    assert trace == [("w", 16, 0x00C), ("w", 32, 0x018), ("w", 8, 0x021)]   # no read before a write
    raw = path.read_bytes()
    assert raw[0x0A:0x10] == bytes([0x0A, 0x0B, 0xEF, 0xBE, 0x0E, 0x0F])
    assert raw[0x17:0x1D] == bytes([0x17, 0x04, 0x03, 0x02, 0x01, 0x1C]) and raw[0x20:0x23] == bytes([0x20, 0x7F, 0x22])
    assert (r.read16(0x00C), r.read32(0x018), r.read8(0x021)) == (0xBEEF, 0x01020304, 0x7F)
    with pytest.raises(ValueError):
        r.write16(0x00D, 1)                                                 # misaligned: no call made
    assert len(trace) == 6
    r.close()
