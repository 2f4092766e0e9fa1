"""Register regions: exact-width access to one BAR (or to something that behaves like one).

A region has ``size`` and ``read8/16/32(offset)`` / ``write8/16/32(offset, value)``. Accesses are
little-endian, of exactly the stated width and naturally aligned; a misaligned or out-of-range access is
a programming error (``ValueError``) and never reaches the device. An operating-system failure on a real
device (permission, lockdown, a card that went away) is a :class:`pneu.hal.HalFault` naming the file.

- :class:`IoPortRegion`  an I/O-port BAR through the device's sysfs ``resourceN`` file: one pread/pwrite
  of exactly 1, 2 or 4 bytes per access (REGISTERS.md 2; mmap is not supported for I/O BARs on x86).
- :class:`MmioRegion`    a memory BAR mmap'ed from its sysfs ``resourceN`` file; every access one load or
  store of its width through :mod:`pneu.drivers.shims` (as is :class:`FileRegion`).
- :class:`FileRegion`    registers in a regular file, mmap'ed shared, so two processes see the same bytes
  (the emulators keep their state there for the kill -9 test).
- :class:`MemoryRegion`  plain process memory (emulator state, tests).
- :class:`SubRegion`     a window of another region (several emulators in one shared file).
"""

from __future__ import annotations

import ctypes
import errno
import mmap
import os
from dataclasses import dataclass, field

from pneu.drivers.shims import mapped_access, pread_reg, pwrite_reg
from pneu.hal.base import HalFault


def _check(offset: int, nbytes: int, size: int, name: str) -> None:
    if offset < 0 or offset + nbytes > size:
        raise ValueError(f"{name}: {8 * nbytes}-bit access at 0x{offset:x} outside the {size}-byte region")
    if offset % nbytes:
        raise ValueError(f"{name}: {8 * nbytes}-bit access at 0x{offset:x} is not naturally aligned")


def _permission_hint(exc: OSError) -> str:
    if exc.errno in (errno.EPERM, errno.EACCES):
        return (" (the BAR files are root's, mode 0600: `sudo make install-rig` gives group pneu access by udev "
                "rule; a kernel in lockdown refuses it whatever the mode; see `pneuctl hw probe`)")
    return ""


class IoPortRegion:
    """An I/O-port BAR through sysfs: every access is one pread/pwrite of exactly its width (:mod:`shims`).

    ``trace``: a list that receives ``(op, width_bits, offset)`` for every pread/pwrite actually made, with
    the width taken from the byte count handed to the system call (tests).
    """

    def __init__(self, path: str, size: int | None = None, trace: list | None = None):
        self.path = self.name = str(path)
        try:
            self._fd = os.open(self.path, os.O_RDWR | getattr(os, "O_CLOEXEC", 0))
        except OSError as exc:
            raise HalFault(f"cannot open {self.path}: {exc.strerror}{_permission_hint(exc)}") from None
        self.size = int(size) if size is not None else os.fstat(self._fd).st_size
        self._pread, self._pwrite = os.pread, os.pwrite
        if trace is not None:
            def pread(fd, n, offset):
                trace.append(("r", 8 * n, offset))
                return os.pread(fd, n, offset)

            def pwrite(fd, data, offset):
                trace.append(("w", 8 * len(data), offset))
                return os.pwrite(fd, data, offset)
            self._pread, self._pwrite = pread, pwrite

    # inlined bounds/alignment test (a tick makes ~25 of these); _check raises with the reason
    def read8(self, offset: int) -> int:
        if not 0 <= offset < self.size:
            _check(offset, 1, self.size, self.path)
        return pread_reg(self._fd, 1, offset, self.path, self._pread)

    def read16(self, offset: int) -> int:
        if offset & 1 or not 0 <= offset < self.size - 1:
            _check(offset, 2, self.size, self.path)
        return pread_reg(self._fd, 2, offset, self.path, self._pread)

    def read32(self, offset: int) -> int:
        if offset & 3 or not 0 <= offset < self.size - 3:
            _check(offset, 4, self.size, self.path)
        return pread_reg(self._fd, 4, offset, self.path, self._pread)

    def write8(self, offset: int, value: int) -> None:
        if not 0 <= offset < self.size:
            _check(offset, 1, self.size, self.path)
        pwrite_reg(self._fd, 1, offset, value, self.path, self._pwrite)

    def write16(self, offset: int, value: int) -> None:
        if offset & 1 or not 0 <= offset < self.size - 1:
            _check(offset, 2, self.size, self.path)
        pwrite_reg(self._fd, 2, offset, value, self.path, self._pwrite)

    def write32(self, offset: int, value: int) -> None:
        if offset & 3 or not 0 <= offset < self.size - 3:
            _check(offset, 4, self.size, self.path)
        pwrite_reg(self._fd, 4, offset, value, self.path, self._pwrite)

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


class _MappedRegion:
    """Exact-width access to a mapping through the load/store functions of :mod:`pneu.drivers.shims`.

    The mapping (an ``mmap`` of a BAR, of a register file, or of anonymous memory) is pinned by a ctypes
    export while the region is open; each access is a bounds and alignment check, then one shim call on
    ``base + offset``. ``trace``: a list that receives ``(op, width_bits, offset)`` per shim call (tests).
    """

    def __init__(self, mapping: mmap.mmap, size: int, name: str, trace: list | None = None):
        self.name, self.size = name, size
        self._end16, self._end32 = size - 1, size - 3  # an aligned access at offset o fits when o < these
        self._map = mapping
        self._anchor = ctypes.c_char.from_buffer(mapping)
        self._base = ctypes.addressof(self._anchor)
        acc = mapped_access()
        fns = {(op, w): getattr(acc, f"{'load' if op == 'r' else 'store'}{w}") for op in "rw" for w in (8, 16, 32)}
        if trace is not None:
            base = self._base

            def traced(op, w, fn):
                if op == "r":
                    return lambda address: (trace.append(("r", w, address - base)), fn(address))[1]
                return lambda address, value: (trace.append(("w", w, address - base)), fn(address, value))[1]
            fns = {key: traced(*key, fn) for key, fn in fns.items()}
        self._ld8, self._ld16, self._ld32 = fns["r", 8], fns["r", 16], fns["r", 32]
        self._st8, self._st16, self._st32 = fns["w", 8], fns["w", 16], fns["w", 32]

    # the bounds/alignment test is inlined (a tick makes a dozen of these); _check raises with the reason
    def read8(self, offset: int) -> int:
        if not 0 <= offset < self.size:
            _check(offset, 1, self.size, self.name)
        return self._ld8(self._base + offset)

    def read16(self, offset: int) -> int:
        if offset & 1 or not 0 <= offset < self._end16:
            _check(offset, 2, self.size, self.name)
        return self._ld16(self._base + offset)

    def read32(self, offset: int) -> int:
        if offset & 3 or not 0 <= offset < self._end32:
            _check(offset, 4, self.size, self.name)
        return self._ld32(self._base + offset)

    def write8(self, offset: int, value: int) -> None:
        if not 0 <= offset < self.size:
            _check(offset, 1, self.size, self.name)
        self._st8(self._base + offset, value & 0xFF)

    def write16(self, offset: int, value: int) -> None:
        if offset & 1 or not 0 <= offset < self._end16:
            _check(offset, 2, self.size, self.name)
        self._st16(self._base + offset, value & 0xFFFF)

    def write32(self, offset: int, value: int) -> None:
        if offset & 3 or not 0 <= offset < self._end32:
            _check(offset, 4, self.size, self.name)
        self._st32(self._base + offset, value & 0xFFFFFFFF)

    def close(self) -> None:
        if self._map is not None:
            self._anchor = None  # release the export, or the mmap cannot close
            self._base = 0
            self._map.close()
            self._map = None
            fd = getattr(self, "_fd", -1)
            if fd >= 0:
                os.close(fd)
                self._fd = -1


class MemoryRegion:
    """Registers in this process's memory, zero-initialised: emulator state and tests, never a card.

    Plain typed-memoryview item access: nothing but this process sees these bytes, so the width of the
    machine access does not matter here, and a tick of the emulated rig makes a dozen of these."""

    def __init__(self, size: int, name: str = "memory"):
        self.name, self.size = name, int(size)
        mv = memoryview(bytearray(self.size))
        self._b = mv
        self._h = mv[: self.size - self.size % 2].cast("H")
        self._i = mv[: self.size - self.size % 4].cast("I")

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

    def close(self) -> None:
        pass


def _map_file(path: str, size: int):
    try:
        fd = os.open(path, os.O_RDWR | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise HalFault(f"cannot map {path}: {exc.strerror}{_permission_hint(exc)}") from None
    try:
        return fd, mmap.mmap(fd, size, mmap.MAP_SHARED, mmap.PROT_READ | mmap.PROT_WRITE)
    except OSError as exc:
        os.close(fd)
        raise HalFault(f"cannot map {path}: {exc.strerror}{_permission_hint(exc)}") from None
    except ValueError as exc:  # mmap of a file shorter than size
        os.close(fd)
        raise HalFault(f"cannot map {path}: {exc}") from None


class MmioRegion(_MappedRegion):
    """A memory BAR mmap'ed from the device's sysfs ``resourceN`` file (REGISTERS.md 2)."""

    def __init__(self, path: str, size: int, trace: list | None = None):
        self.path = str(path)
        self._fd, mapping = _map_file(self.path, size)
        super().__init__(mapping, size, self.path, trace)


class FileRegion(_MappedRegion):
    """Registers kept in a regular file and mmap'ed shared: another process sees every write at once.

    ``create=True`` makes (or extends) the file to ``size`` zero bytes; otherwise it must exist.
    """

    def __init__(self, path: str, size: int, create: bool = False, trace: list | None = None):
        if create:
            try:
                with open(path, "ab") as fh:
                    if os.fstat(fh.fileno()).st_size < size:
                        fh.truncate(size)
            except OSError as exc:
                raise HalFault(f"cannot create register file {path}: {exc.strerror}") from None
        elif not os.path.exists(path):
            raise HalFault(f"{path}: no such register file")
        self.path = str(path)
        self._fd, mapping = _map_file(self.path, size)
        super().__init__(mapping, size, self.path, trace)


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
    addresses: dict = field(default_factory=dict)  # card key -> PCI address (or "emulator"), for messages

    def close(self) -> None:
        for region in self.owned:
            try:
                region.close()
            except Exception:  # closing must not hide the reason we are closing
                pass
        self.owned.clear()
