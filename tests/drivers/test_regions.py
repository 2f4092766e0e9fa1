"""Register regions: exact widths, little-endian, natural alignment, shared files."""

import os

import pytest

from pneu.drivers.regions import FileRegion, IoPortRegion, MemoryRegion, MmioRegion, SubRegion
from pneu.hal.base import HalFault


def test_io_port_region_uses_exact_width_little_endian(tmp_path):
    path = tmp_path / "resource2"
    path.write_bytes(bytes(32))
    r = IoPortRegion(str(path))
    assert r.size == 32
    r.write16(0x02, 0x0ABC)
    r.write8(0x08, 0x55)
    r.write32(0x10, 0x11223344)
    raw = path.read_bytes()
    assert raw[2:4] == b"\xbc\x0a" and raw[8] == 0x55 and raw[0x10:0x14] == b"\x44\x33\x22\x11"
    assert raw[0:2] == b"\0\0" and raw[4:8] == bytes(4)       # neighbours untouched
    assert (r.read16(0x02), r.read8(0x03), r.read32(0x10)) == (0x0ABC, 0x0A, 0x11223344)
    r.write16(0x04, 0x1FFFF)                                   # masked to 16 bits
    assert r.read16(0x04) == 0xFFFF and r.read16(0x06) == 0
    r.close()


@pytest.mark.parametrize("op, offset", [("read16", 1), ("write16", 3), ("read32", 2), ("write32", 6),
                                        ("read8", 32), ("read32", 30), ("write8", -1)])
def test_misaligned_or_outside_access_never_reaches_the_device(tmp_path, op, offset):
    path = tmp_path / "resource2"
    path.write_bytes(bytes(32))
    r = IoPortRegion(str(path))
    with pytest.raises(ValueError):
        getattr(r, op)(offset, 1) if op.startswith("write") else getattr(r, op)(offset)
    assert path.read_bytes() == bytes(32)
    m = MemoryRegion(32)
    with pytest.raises(ValueError):
        getattr(m, op)(offset, 1) if op.startswith("write") else getattr(m, op)(offset)


def test_io_port_region_os_errors_are_hal_faults(tmp_path):
    with pytest.raises(HalFault, match="cannot open .*missing"):
        IoPortRegion(str(tmp_path / "missing"))
    path = tmp_path / "short"
    path.write_bytes(bytes(2))
    r = IoPortRegion(str(path), size=8)   # the sysfs file says 8 bytes, the read comes back short
    with pytest.raises(HalFault, match="returned 0 bytes"):
        r.read16(4)


def test_mmio_region_maps_the_resource_file(tmp_path):
    path = tmp_path / "resource1"
    path.write_bytes(bytes(4096))
    r = MmioRegion(str(path), 4096)
    r.write32(0x018, 0xDEADBEEF)
    r.write16(0x00C, 0x0142)
    assert r.read32(0x018) == 0xDEADBEEF and r.read16(0x00C) == 0x0142 and r.read8(0x019) == 0xBE
    r.close()
    assert path.read_bytes()[0x18:0x1C] == b"\xef\xbe\xad\xde"


def test_file_region_is_shared_between_mappings(tmp_path):
    path = str(tmp_path / "regs.bin")
    a = FileRegion(path, 256, create=True)
    b = FileRegion(path, 256)
    a.write16(0x10, 0x0800)
    assert b.read16(0x10) == 0x0800          # seen through the other mapping at once, no flush
    assert os.path.getsize(path) == 256
    a.close()
    b.close()
    with pytest.raises(HalFault, match="no such register file"):
        FileRegion(str(tmp_path / "nope.bin"), 256)


def test_sub_region_offsets_and_bounds():
    parent = MemoryRegion(128)
    sub = SubRegion(parent, 0x40, 0x40)
    sub.write16(0x02, 0x1234)
    assert parent.read16(0x42) == 0x1234
    with pytest.raises(ValueError):
        sub.read16(0x40)
    with pytest.raises(ValueError):
        SubRegion(parent, 0x60, 0x40)


def test_permission_errors_point_at_the_probe(tmp_path):
    import errno as _errno
    from pneu.drivers.regions import _permission_hint
    hint = _permission_hint(PermissionError(_errno.EPERM, "Operation not permitted"))
    assert "mode 0600" in hint and "make install-rig" in hint and "lockdown" in hint
    assert _permission_hint(FileNotFoundError(_errno.ENOENT, "No such file")) == ""


def test_file_region_in_a_missing_directory_is_a_fault(tmp_path):
    with pytest.raises(HalFault, match="cannot create register file .*: No such file or directory"):
        FileRegion(str(tmp_path / "no" / "dir.bin"), 64, create=True)
