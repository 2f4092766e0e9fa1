"""A fake /sys tree for discovery and bring-up tests: devices with IDs, a `resource` table and resource files."""

import os
from pathlib import Path

IO, MEM = 0x00040101, 0x00040200  # resource flags as the kernel prints them for I/O and memory BARs


def add_device(root: Path, address: str, vendor: int, device: int, sub_vendor: int, sub_device: int,
               bars: dict, driver: str | None = None, enable: str = "0") -> Path:
    """bars: index -> (start, size, flags). Resource files are plain files of the BAR's size."""
    d = root / "bus" / "pci" / "devices" / address
    d.mkdir(parents=True)
    for name, value in (("vendor", vendor), ("device", device), ("subsystem_vendor", sub_vendor),
                        ("subsystem_device", sub_device)):
        (d / name).write_text(f"0x{value:04x}\n")
    lines = []
    for index in range(13):
        if index in bars:
            start, size, flags = bars[index]
            lines.append(f"0x{start:016x} 0x{start + size - 1:016x} 0x{flags:016x}")
            (d / f"resource{index}").write_bytes(bytes(size))
        else:
            lines.append(f"0x{0:016x} 0x{0:016x} 0x{0:016x}")
    (d / "resource").write_text("\n".join(lines) + "\n")
    (d / "enable").write_text(enable + "\n")
    if driver:
        drv = root / "bus" / "pci" / "drivers" / driver
        drv.mkdir(parents=True, exist_ok=True)
        os.symlink(os.path.relpath(drv, d), d / "driver")
    return d


def rig_sysfs(root: Path, with_6601=True, ul_subsystem=0xD101) -> Path:
    """The rig PC: the three cards plus an unrelated device."""
    add_device(root, "0000:00:04.0", 0x1AF4, 0x1053, 0x1AF4, 0x1053, {0: (0x4000180000, 0x80000, 0x140204)})
    add_device(root, "0000:05:01.0", 0x13FE, 0x1720, 0x13FE, 0x0000, {2: (0xE000, 0x20, IO)})
    add_device(root, "0000:05:02.0", 0x13FE, 0x1710, 0x1000, ul_subsystem, {2: (0xE100, 0x20, IO)})
    if with_6601:
        add_device(root, "0000:05:03.0", 0x1093, 0x2C60, 0x1093, 0x2C60,
                   {0: (0xFEBFE000, 0x1000, MEM), 1: (0xFEBFF000, 0x1000, MEM)})
    return root
