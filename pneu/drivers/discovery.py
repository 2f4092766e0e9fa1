"""Finding the rig's cards in sysfs (/sys/bus/pci/devices) and opening their register BARs.

Identification (REGISTERS.md 1): vendor/device IDs, and for the Advantech 0x1710 family the subsystem IDs,
which are the only way to tell a PCI-1710UL (1000:D101) from a PCI-1710U, -HGU or -L that shares its
device ID. A PCI address pinned in the configuration (``daq.pci1720_address`` and friends) overrides the
search but is still checked against the IDs, so a wrong address is refused instead of driven.

Everything takes ``sysfs_root`` (default "/sys") so the tests run on a fake tree in a temporary directory.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from pneu.drivers.regions import CardRegions, IoPortRegion, MmioRegion
from pneu.hal.base import HalFault

IORESOURCE_IO = 0x00000100   # flags in the sysfs `resource` file (linux/ioport.h)
IORESOURCE_MEM = 0x00000200
IORESOURCE_PREFETCH = 0x00002000

ADVANTECH, NI = 0x13FE, 0x1093

# 0x1710 family, subsystem (vendor, device) -> variant (REGISTERS.md 1, ADV and K10)
_PCI1710_FAMILY = {
    (0x1000, 0xD100): "PCI-1710U", (0x1000, 0xD101): "PCI-1710UL",
    (0x1000, 0xD102): "PCI-1710HGU", (0x1000, 0xD103): "PCI-1710HGUL",
    (0x13FE, 0x0000): "PCI-1710", (0x13FE, 0xB100): "PCI-1710", (0x13FE, 0xB200): "PCI-1710",
    (0x13FE, 0xC100): "PCI-1710", (0x13FE, 0xC200): "PCI-1710", (0x10B5, 0x9050): "PCI-1710S",
    (0x13FE, 0x0001): "PCI-1710L", (0x13FE, 0xB101): "PCI-1710L", (0x13FE, 0xB201): "PCI-1710L",
    (0x13FE, 0xC101): "PCI-1710L", (0x13FE, 0xC201): "PCI-1710L",
}


@dataclass(frozen=True)
class CardKind:
    key: str          # as in the config: pci1720, pci1710, pci6601
    label: str
    vendor: int
    device: int
    subsystem: tuple | None  # required (vendor, device), or None for any
    bars: tuple       # BAR indices the driver uses
    config_key: str


CARDS = {
    "pci1720": CardKind("pci1720", "PCI-1720U", ADVANTECH, 0x1720, None, (2,), "pci1720_address"),
    "pci1710": CardKind("pci1710", "PCI-1710UL", ADVANTECH, 0x1710, (0x1000, 0xD101), (2,), "pci1710_address"),
    "pci6601": CardKind("pci6601", "PCI-6601", NI, 0x2C60, None, (0, 1), "pci6601_address"),
}


@dataclass(frozen=True)
class Bar:
    index: int
    start: int
    end: int
    flags: int

    @property
    def size(self) -> int:
        return self.end - self.start + 1 if self.end > self.start else 0

    @property
    def is_io(self) -> bool:
        return bool(self.flags & IORESOURCE_IO)

    @property
    def is_mem(self) -> bool:
        return bool(self.flags & IORESOURCE_MEM)

    def describe(self) -> str:
        kind = "I/O" if self.is_io else ("memory" + (", prefetchable" if self.flags & IORESOURCE_PREFETCH else "")
                                         if self.is_mem else "?")
        return f"BAR{self.index} {kind} 0x{self.start:x} size 0x{self.size:x}"


@dataclass
class PciDevice:
    address: str
    path: Path
    vendor: int
    device: int
    subsystem_vendor: int
    subsystem_device: int
    bars: dict = field(default_factory=dict)
    driver: str | None = None

    @property
    def ids(self) -> str:
        return (f"{self.vendor:04x}:{self.device:04x} subsystem "
                f"{self.subsystem_vendor:04x}:{self.subsystem_device:04x}")

    def resource_path(self, index: int) -> Path:
        return self.path / f"resource{index}"

    def variant(self) -> str | None:
        """The board's name if it is one of ours or a sibling of one, else None."""
        if self.vendor == ADVANTECH and self.device == 0x1720:
            return "PCI-1720U"
        if self.vendor == ADVANTECH and self.device == 0x1710:
            return _PCI1710_FAMILY.get((self.subsystem_vendor, self.subsystem_device),
                                       "PCI-1710 family (unknown subsystem)")
        if self.vendor == NI and self.device == 0x2C60:
            return "PCI-6601"
        if self.vendor == NI and self.device in (0x2C70, 0x1310):
            return {0x2C70: "PXI-6601", 0x1310: "PCI-6602"}[self.device]
        return None

    def matches(self, kind: CardKind) -> bool:
        if (self.vendor, self.device) != (kind.vendor, kind.device):
            return False
        return kind.subsystem is None or (self.subsystem_vendor, self.subsystem_device) == kind.subsystem


def _hex(path: Path) -> int:
    return int(path.read_text().strip(), 16)


def parse_resource(text: str) -> dict:
    """BARs 0..5 from the sysfs `resource` file: one "start end flags" line (hex) per resource."""
    bars = {}
    for index, line in enumerate(text.splitlines()[:6]):
        parts = line.split()
        if len(parts) != 3:
            continue
        start, end, flags = (int(p, 16) for p in parts)
        if end > start:
            bars[index] = Bar(index, start, end, flags)
    return bars


def devices_dir(sysfs_root="/sys") -> Path:
    return Path(sysfs_root) / "bus" / "pci" / "devices"


def read_device(path: Path) -> PciDevice:
    driver = path / "driver"
    dev = PciDevice(
        address=path.name, path=path, vendor=_hex(path / "vendor"), device=_hex(path / "device"),
        subsystem_vendor=_hex(path / "subsystem_vendor"), subsystem_device=_hex(path / "subsystem_device"),
        driver=os.path.basename(os.readlink(driver)) if driver.is_symlink() else None)
    try:
        dev.bars = parse_resource((path / "resource").read_text())
    except OSError:
        dev.bars = {}
    return dev


def list_devices(sysfs_root="/sys") -> list[PciDevice]:
    """Every PCI device sysfs shows (unreadable entries skipped)."""
    root = devices_dir(sysfs_root)
    out = []
    for entry in sorted(root.iterdir()) if root.is_dir() else []:
        try:
            out.append(read_device(entry))
        except (OSError, ValueError):
            continue
    return out


def lockdown_state(sysfs_root="/sys") -> str | None:
    """The active kernel lockdown mode ("none", "integrity", "confidentiality"), or None if not reported."""
    try:
        text = (Path(sysfs_root) / "kernel" / "security" / "lockdown").read_text()
    except OSError:
        return None
    for word in text.split():
        if word.startswith("["):
            return word.strip("[]")
    return text.strip() or None


def find_card(key: str, address: str = "auto", sysfs_root="/sys") -> PciDevice:
    """The one card of a kind, by IDs or at a pinned address; a :class:`HalFault` saying why otherwise."""
    kind = CARDS[key]
    root = devices_dir(sysfs_root)
    if not root.is_dir():
        raise HalFault(f"{kind.label}: {root} does not exist (no PCI sysfs on this machine)")
    if address != "auto":
        path = root / address
        if not path.exists():
            raise HalFault(f"{kind.label}: daq.{kind.config_key} = {address}: no such PCI device")
        dev = read_device(path)
        if not dev.matches(kind):
            raise HalFault(f"{kind.label}: daq.{kind.config_key} = {address} is {dev.variant() or 'another device'} "
                           f"({dev.ids}), not a {kind.label}")
        return dev
    devices = list_devices(sysfs_root)
    found = [d for d in devices if d.matches(kind)]
    if len(found) == 1:
        return found[0]
    if len(found) > 1:
        where = ", ".join(d.address for d in found)
        raise HalFault(f"{kind.label}: {len(found)} cards found ({where}); pin one with daq.{kind.config_key}")
    siblings = [d for d in devices if (d.vendor, d.device) == (kind.vendor, kind.device)]
    if siblings:
        what = ", ".join(f"{d.variant()} at {d.address} ({d.ids})" for d in siblings)
        raise HalFault(f"{kind.label}: not found; only {what}, which is a different board")
    raise HalFault(f"{kind.label}: no device {kind.vendor:04x}:{kind.device:04x} among {len(devices)} PCI devices")


def check_bars(dev: PciDevice, kind: CardKind) -> None:
    expect_io = kind.key != "pci6601"  # Advantech BAR2 is I/O space, the 6601's BAR0/1 memory (REGISTERS.md 2)
    for index in kind.bars:
        bar = dev.bars.get(index)
        if bar is None:
            raise HalFault(f"{kind.label} at {dev.address}: BAR{index} is not assigned")
        if expect_io and not bar.is_io or not expect_io and not bar.is_mem:
            raise HalFault(f"{kind.label} at {dev.address}: {bar.describe()} is not the expected "
                           f"{'I/O' if expect_io else 'memory'} space")
    if dev.driver:
        raise HalFault(f"{kind.label} at {dev.address}: kernel driver {dev.driver} is bound; unbind it first "
                       f"(echo {dev.address} > /sys/bus/pci/drivers/{dev.driver}/unbind)")


def open_bar(dev: PciDevice, index: int):
    """A region on one BAR: pread/pwrite for I/O space, mmap for memory space."""
    bar = dev.bars[index]
    if bar.is_io:
        return IoPortRegion(str(dev.resource_path(index)), bar.size)
    return MmioRegion(str(dev.resource_path(index)), bar.size)


def enable_device(dev: PciDevice) -> None:
    """Turn the device's decoding on (sysfs ``enable``: I/O and memory space, pci_enable_device).

    Needed for every card: with decoding off an Advantech card loses every write and reads all-ones, so
    the valve card would silently stay at its power-up 0 V (fully open); the 6601's BARs would not respond
    (REGISTERS.md 2). The drivers then read something back to confirm the card answers."""
    enable = dev.path / "enable"
    try:
        if enable.read_text().strip() == "0":
            enable.write_text("1")
    except OSError as exc:
        raise HalFault(f"{dev.address}: cannot enable the device ({enable}): {exc.strerror}") from None


class CardOpener:
    """Opens the cards one at a time, in the order PciHal needs (the valve card first)."""

    def __init__(self, daq_cfg, sysfs_root="/sys"):
        self.addresses = {key: getattr(daq_cfg, CARDS[key].config_key) for key in CARDS}
        self.sysfs_root = sysfs_root
        self.owned: list = []
        self.found: dict = {}  # card key -> PCI address of the card opened

    def _card(self, key):
        dev = find_card(key, self.addresses[key], self.sysfs_root)
        check_bars(dev, CARDS[key])
        enable_device(dev)
        self.found[key] = dev.address
        return dev

    def open_ao(self):
        dev = self._card("pci1720")
        region = open_bar(dev, 2)
        self.owned.append(region)
        return region

    def open_ai(self):
        dev = self._card("pci1710")
        region = open_bar(dev, 2)
        self.owned.append(region)
        return region

    def open_counter(self):
        dev = self._card("pci6601")
        mite, tio = open_bar(dev, 0), open_bar(dev, 1)
        self.owned += [mite, tio]
        bar1 = dev.bars[1]
        return mite, tio, bar1.start, bar1.size

    def regions(self, ao, ai, counter) -> CardRegions:
        mite, tio, phys, length = counter
        return CardRegions(ao=ao, ai=ai, mite=mite, tio=tio, tio_phys=phys, tio_len=length, owned=list(self.owned),
                           addresses=dict(self.found))

    def close(self) -> None:
        for region in self.owned:
            try:
                region.close()
            except Exception:
                pass
        self.owned.clear()
