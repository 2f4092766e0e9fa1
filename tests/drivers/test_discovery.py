"""PCI discovery on fake sysfs trees: IDs, the PCI-1710UL among its siblings, pinned addresses, BARs."""

import pytest

from drivers_fakesysfs import IO, MEM, add_device, rig_sysfs
from pneu.drivers import discovery as dsc
from pneu.drivers.regions import IoPortRegion, MmioRegion
from pneu.hal.base import HalFault


def test_finds_the_three_cards_and_their_bars(tmp_path):
    rig_sysfs(tmp_path)
    ao = dsc.find_card("pci1720", "auto", tmp_path)
    ai = dsc.find_card("pci1710", "auto", tmp_path)
    ctr = dsc.find_card("pci6601", "auto", tmp_path)
    assert (ao.address, ai.address, ctr.address) == ("0000:05:01.0", "0000:05:02.0", "0000:05:03.0")
    assert ai.variant() == "PCI-1710UL" and ai.ids == "13fe:1710 subsystem 1000:d101"
    bar2 = ao.bars[2]
    assert (bar2.start, bar2.size, bar2.is_io, bar2.is_mem) == (0xE000, 0x20, True, False)
    bar1 = ctr.bars[1]
    assert (bar1.start, bar1.size, bar1.is_mem) == (0xFEBFF000, 0x1000, True)
    assert sorted(ctr.bars) == [0, 1] and ao.driver is None


@pytest.mark.parametrize("subsystem, name", [(0xD100, "PCI-1710U"), (0xD102, "PCI-1710HGU"), (0xD103, "PCI-1710HGUL")])
def test_a_sibling_of_the_ul_is_refused_by_name(tmp_path, subsystem, name):
    rig_sysfs(tmp_path, ul_subsystem=subsystem)
    with pytest.raises(HalFault, match=f"PCI-1710UL: not found; only {name} at 0000:05:02.0 "
                                       rf"\(13fe:1710 subsystem 1000:{subsystem:04x}\), which is a different board"):
        dsc.find_card("pci1710", "auto", tmp_path)


def test_pinned_address(tmp_path):
    rig_sysfs(tmp_path)
    add_device(tmp_path, "0000:06:00.0", 0x13FE, 0x1720, 0x13FE, 0x0000, {2: (0xD000, 0x20, IO)})
    with pytest.raises(HalFault, match=r"2 cards found \(0000:05:01.0, 0000:06:00.0\); pin one with daq.pci1720_address"):
        dsc.find_card("pci1720", "auto", tmp_path)
    assert dsc.find_card("pci1720", "0000:06:00.0", tmp_path).bars[2].start == 0xD000
    with pytest.raises(HalFault, match="daq.pci1720_address = 0000:05:02.0 is PCI-1710UL"):
        dsc.find_card("pci1720", "0000:05:02.0", tmp_path)
    with pytest.raises(HalFault, match="0000:07:00.0: no such PCI device"):
        dsc.find_card("pci1720", "0000:07:00.0", tmp_path)


def test_missing_card_and_missing_sysfs(tmp_path):
    rig_sysfs(tmp_path, with_6601=False)
    with pytest.raises(HalFault, match="PCI-6601: no device 1093:2c60 among 3 PCI devices"):
        dsc.find_card("pci6601", "auto", tmp_path)
    with pytest.raises(HalFault, match="does not exist"):
        dsc.find_card("pci1720", "auto", tmp_path / "nothing")


def test_bound_driver_and_wrong_bar_type_are_refused(tmp_path):
    add_device(tmp_path, "0000:05:01.0", 0x13FE, 0x1720, 0x13FE, 0, {2: (0xE000, 0x20, IO)}, driver="adv_pci1720")
    add_device(tmp_path, "0000:05:03.0", 0x1093, 0x2C60, 0x1093, 0x2C60, {0: (0xE200, 0x40, IO), 1: (0xFEBFF000, 0x1000, MEM)})
    ao = dsc.find_card("pci1720", "auto", tmp_path)
    with pytest.raises(HalFault, match=r"kernel driver adv_pci1720 is bound; unbind it first \(echo 0000:05:01.0 > "
                                       r"/sys/bus/pci/drivers/adv_pci1720/unbind\)"):
        dsc.check_bars(ao, dsc.CARDS["pci1720"])
    ctr = dsc.find_card("pci6601", "auto", tmp_path)
    with pytest.raises(HalFault, match="BAR0 I/O 0xe200 size 0x40 is not the expected memory space"):
        dsc.check_bars(ctr, dsc.CARDS["pci6601"])


def test_card_opener_opens_io_and_memory_bars_and_enables_every_card(tmp_path, cfg):
    rig_sysfs(tmp_path)
    opener = dsc.CardOpener(cfg.daq, tmp_path)
    ao = opener.open_ao()
    assert (tmp_path / "bus/pci/devices/0000:05:01.0/enable").read_text() == "1"   # before any access
    opener.open_ai()
    assert (tmp_path / "bus/pci/devices/0000:05:02.0/enable").read_text() == "1"
    mite, tio, phys, length = opener.open_counter()
    assert opener.found == {"pci1720": "0000:05:01.0", "pci1710": "0000:05:02.0", "pci6601": "0000:05:03.0"}
    assert isinstance(ao, IoPortRegion) and ao.size == 0x20
    assert isinstance(mite, MmioRegion) and isinstance(tio, MmioRegion) and (phys, length) == (0xFEBFF000, 0x1000)
    assert (tmp_path / "bus/pci/devices/0000:05:03.0/enable").read_text() == "1"
    ao.write16(0x02, 0x800)
    assert (tmp_path / "bus/pci/devices/0000:05:01.0/resource2").read_bytes()[2:4] == b"\x00\x08"
    opener.close()


def test_parse_resource_and_lockdown(tmp_path):
    bars = dsc.parse_resource("0x000000000000e000 0x000000000000e01f 0x0000000000040101\n"
                              "0x0000000000000000 0x0000000000000000 0x0000000000000000\n"
                              "0x00000000febff000 0x00000000febfffff 0x0000000000042208\n")
    assert sorted(bars) == [0, 2] and bars[0].is_io and bars[2].is_mem and bars[2].size == 0x1000
    assert "prefetchable" in bars[2].describe()
    assert dsc.lockdown_state(tmp_path) is None
    (tmp_path / "kernel/security").mkdir(parents=True)
    (tmp_path / "kernel/security/lockdown").write_text("none [integrity] confidentiality\n")
    assert dsc.lockdown_state(tmp_path) == "integrity"


def test_this_machine_has_no_rig_cards():
    # the CI machine: real sysfs, no cards; discovery must say so and touch nothing
    devices = dsc.list_devices("/sys")
    assert not any(d.variant() for d in devices)
    with pytest.raises(HalFault, match="PCI-1720U: (no device 13fe:1720|.* does not exist)"):
        dsc.find_card("pci1720", "auto", "/sys")
