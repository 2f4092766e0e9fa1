"""Register regions: exact-width access to one BAR (or to something that behaves like one).

A region has ``size`` and ``read8/16/32(offset)`` / ``write8/16/32(offset, value)``. Accesses are
little-endian, of exactly the stated width and naturally aligned; a misaligned or out-of-range access is
a programming error (``ValueError``) and never reaches the device. An operating-system failure on a real
device (permission, lockdown, a card that went away) is a :class:`pneu.hal.HalFault` naming the file.

- :class:`IoPortRegion`  an I/O-port BAR through the device's sysfs ``resourceN`` file: one pread/pwrite
  of exactly 1, 2 or 4 bytes per access (REGISTERS.md 2; mmap is not supported for I/O BARs on x86).
- :class:`MmioRegion`    a memory BAR mmap'ed from its sysfs ``resourceN`` file.
- :class:`FileRegion`    registers in a regular file, mmap'ed shared, so two processes see the same bytes
  (the emulators keep their state there for the kill -9 test).
- :class:`MemoryRegion`  plain process memory (emulator state, tests).
- :class:`SubRegion`     a window of another region (several emulators in one shared file).
"""

from __future__ import annotations

import errno
import mmap
import os
import struct
from dataclasses import dataclass, field

from pneu.hal.base import HalFault

_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")


def _check(offset: int, nbytes: int, size: int, name: str) -> None:
    if offset < 0 or offset + nbytes > size:
        raise ValueError(f"{name}: {8 * nbytes}-bit access at 0x{offset:x} outside the {size}-byte region")
    if offset % nbytes:
        raise ValueError(f"{name}: {8 * nbytes}-bit access at 0x{offset:x} is not naturally aligned")


def _permission_hint(exc: OSError) -> str:
    if exc.errno in (errno.EPERM, errno.EACCES):
        return " (BAR access needs root or CAP_SYS_RAWIO and a kernel without lockdown; see `pneuctl hw probe`)"
    return ""


class IoPortRegion:
    """An I/O-port BAR through sysfs: every access is one pread/pwrite of exactly its width."""

    def __init__(self, path: str, size: int | None = None):
        self.path = str(path)
        try:
            self._fd = os.open(self.path, os.O_RDWR | getattr(os, "O_CLOEXEC", 0))
        except OSError as exc:
            raise HalFault(f"cannot open {self.path}: {exc.strerror}{_permission_hint(exc)}") from None
        self.size = int(size) if size is not None else os.fstat(self._fd).st_size

    def _read(self, offset: int, nbytes: int) -> bytes:
        _check(offset, nbytes, self.size, self.path)
        try:
            data = os.pread(self._fd, nbytes, offset)
        except OSError as exc:
            raise HalFault(f"{self.path}: {8 * nbytes}-bit read at 0x{offset:x} failed: {exc.strerror}") from None
        if len(data) != nbytes:
            raise HalFault(f"{self.path}: {8 * nbytes}-bit read at 0x{offset:x} returned {len(data)} bytes")
        return data

    def _write(self, offset: int, data: bytes) -> None:
        _check(offset, len(data), self.size, self.path)
        try:
            n = os.pwrite(self._fd, data, offset)
        except OSError as exc:
            raise HalFault(f"{self.path}: {8 * len(data)}-bit write at 0x{offset:x} failed: {exc.strerror}") from None
        if n != len(data):
            raise HalFault(f"{self.path}: {8 * len(data)}-bit write at 0x{offset:x} wrote {n} bytes")

    def read8(self, offset: int) -> int:
        return self._read(offset, 1)[0]

    def read16(self, offset: int) -> int:
        return _U16.unpack(self._read(offset, 2))[0]

    def read32(self, offset: int) -> int:
        return _U32.unpack(self._read(offset, 4))[0]

    def write8(self, offset: int, value: int) -> None:
        self._write(offset, bytes((value & 0xFF,)))

    def write16(self, offset: int, value: int) -> None:
        self._write(offset, _U16.pack(value & 0xFFFF))

    def write32(self, offset: int, value: int) -> None:
        self._write(offset, _U32.pack(value & 0xFFFFFFFF))

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


class _BufferRegion:
    """Exact-width access to a byte buffer through typed memoryviews.

    Indexing a ``memoryview`` cast to 'H' or 'I' moves one aligned 2- or 4-byte item, which is the
    single bus access an MMIO register needs (no read-modify-write of neighbouring bytes).
    """

    def __init__(self, buffer, name: str):
        self.name = name
        self._mv = memoryview(buffer)
        self.size = len(self._mv)
        self._b = self._mv.cast("B")
        self._h = self._mv[: self.size - self.size % 2].cast("H")
        self._i = self._mv[: self.size - self.size % 4].cast("I")
        if self._h.itemsize != 2 or self._i.itemsize != 4:  # pragma: no cover - exotic platforms
            raise RuntimeError("memoryview 'H'/'I' are not 16/32 bits on this platform")

    def read8(self, offset: int) -> int:
        _check(offset, 1, self.size, self.name)
        return self._b[offset]

    def read16(self, offset: int) -> int:
        _check(offset, 2, self.size, self.name)
        return self._h[offset >> 1]

    def read32(self, offset: int) -> int:
        _check(offset, 4, self.size, self.name)
        return self._i[offset >> 2]

    def write8(self, offset: int, value: int) -> None:
        _check(offset, 1, self.size, self.name)
        self._b[offset] = value & 0xFF

    def write16(self, offset: int, value: int) -> None:
        _check(offset, 2, self.size, self.name)
        self._h[offset >> 1] = value & 0xFFFF

    def write32(self, offset: int, value: int) -> None:
        _check(offset, 4, self.size, self.name)
        self._i[offset >> 2] = value & 0xFFFFFFFF

    def _release(self) -> None:
        for view in (self._b, self._h, self._i, self._mv):
            view.release()


class MemoryRegion(_BufferRegion):
    """Registers in this process's memory, zero-initialised."""

    def __init__(self, size: int, name: str = "memory"):
        super().__init__(bytearray(size), name)

    def close(self) -> None:
        pass


class _MappedRegion(_BufferRegion):
    def __init__(self, path: str, size: int, name: str):
        self.path = str(path)
        try:
            self._fd = os.open(self.path, os.O_RDWR | getattr(os, "O_CLOEXEC", 0))
            self._map = mmap.mmap(self._fd, size, mmap.MAP_SHARED, mmap.PROT_READ | mmap.PROT_WRITE)
        except OSError as exc:
            raise HalFault(f"cannot map {self.path}: {exc.strerror}{_permission_hint(exc)}") from None
        except ValueError as exc:  # mmap of a file shorter than size
            raise HalFault(f"cannot map {self.path}: {exc}") from None
        super().__init__(self._map, name)

    def close(self) -> None:
        if getattr(self, "_map", None) is not None:
            self._release()
            self._map.close()
            self._map = None
            os.close(self._fd)


class MmioRegion(_MappedRegion):
    """A memory BAR mmap'ed from the device's sysfs ``resourceN`` file (REGISTERS.md 2)."""

    def __init__(self, path: str, size: int):
        super().__init__(path, size, str(path))


class FileRegion(_MappedRegion):
    """Registers kept in a regular file and mmap'ed shared: another process sees every write at once.

    ``create=True`` makes (or extends) the file to ``size`` zero bytes; otherwise it must exist.
    """

    def __init__(self, path: str, size: int, create: bool = False):
        if create:
            try:
                with open(path, "ab") as fh:
                    if os.fstat(fh.fileno()).st_size < size:
                        fh.truncate(size)
            except OSError as exc:
                raise HalFault(f"cannot create register file {path}: {exc.strerror}") from None
        elif not os.path.exists(path):
            raise HalFault(f"{path}: no such register file")
        super().__init__(path, size, str(path))


class SubRegion:
    """``size`` bytes of ``parent`` starting at ``base``, addressed from 0."""

    def __init__(self, parent, base: int, size: int):
        if base < 0 or base + size > parent.size:
            raise ValueError(f"sub-region 0x{base:x}+{size} outside the {parent.size}-byte parent")
        self.parent, self.base, self.size = parent, base, size
        self.name = f"{getattr(parent, 'name', 'region')}+0x{base:x}"

    def read8(self, offset):
        _check(offset, 1, self.size, self.name)
        return self.parent.read8(self.base + offset)

    def read16(self, offset):
        _check(offset, 2, self.size, self.name)
        return self.parent.read16(self.base + offset)

    def read32(self, offset):
        _check(offset, 4, self.size, self.name)
        return self.parent.read32(self.base + offset)

    def write8(self, offset, value):
        _check(offset, 1, self.size, self.name)
        self.parent.write8(self.base + offset, value)

    def write16(self, offset, value):
        _check(offset, 2, self.size, self.name)
        self.parent.write16(self.base + offset, value)

    def write32(self, offset, value):
        _check(offset, 4, self.size, self.name)
        self.parent.write32(self.base + offset, value)

    def close(self) -> None:
        pass


@dataclass
class CardRegions:
    """The register regions of the rig's three cards, as PciHal needs them.

    ao    PCI-1720U BAR2 (I/O)          ai   PCI-1710UL BAR2 (I/O)
    mite  PCI-6601 BAR0 (MITE, memory)  tio  PCI-6601 BAR1 (TIO counters, memory)
    tio_phys / tio_len: bus address and length of BAR1, for the MITE window (REGISTERS.md 5.1)
    """

    ao: object
    ai: object
    mite: object
    tio: object
    tio_phys: int
    tio_len: int
    owned: list = field(default_factory=list)  # regions to close with close()

    def close(self) -> None:
        for region in self.owned:
            try:
                region.close()
            except Exception:  # closing must not hide the reason we are closing
                pass
        self.owned.clear()
