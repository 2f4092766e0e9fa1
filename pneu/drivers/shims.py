"""Width-exact register access: the one place where a driver's access becomes a bus cycle (issue 19).

Every register access of the drivers ends in one of these, chosen by the BAR's space (REGISTERS.md 2):

- **I/O-port BARs**: :func:`pread_reg` / :func:`pwrite_reg`, one ``os.pread`` / ``os.pwrite`` of exactly 1,
  2 or 4 bytes at offset = register offset on the device's sysfs ``resourceN`` file. The kernel turns an
  aligned 1/2/4-byte access into one inb/inw/inl or outb/outw/outl (KSYS, pci-sysfs.c); any other size or a
  misaligned offset never reaches it (the regions check first).
- **Memory BARs** (and regular files mapped the same way: the emulators' shared state, tests):
  :data:`load8`, :data:`load16`, :data:`load32`, :data:`store8`, :data:`store16`, :data:`store32`, ctypes
  function pointers to six two-instruction x86-64 functions, each exactly one load or one store of its
  width at the address it is given (the machine code is in :data:`_X86_64_CODE`, with its assembly).

Why not ctypes' own ``c_uint16`` / ``c_uint32`` objects on the mapping: their setters *read the location
before writing it* (CPython's ``_ctypes`` ``H_set`` / ``I_set`` keep the neighbouring bits of a bit field;
on CPython 3.11 / GCC 12 they compile to ``movzwl (%rbp),%edi`` before ``mov %ax,(%rbp)``), an extra read of
a write-only register, and on a FIFO or strobe address a read has effects. A ``memoryview`` or ``struct``
access leaves the width to how the interpreter was compiled (issue 19, item 2). A function that is one
``mov`` of a fixed width, called through ctypes, is exact whatever compiled the interpreter, and the call
cannot be merged with or dropped like a plain C access (the "volatile" of a C driver).

The code page is written while mapped read-write and then switched to read+execute with ``mprotect``
(never writable and executable at once). It exists only on x86-64 (where the rig's I/O-port cards live,
too); elsewhere :func:`mapped_access` raises :class:`pneu.hal.HalFault` saying so.
"""

from __future__ import annotations

import ctypes
import mmap
import os
import platform

from pneu.hal.base import HalFault

# System V x86-64 ABI: address in %rdi, value in %esi, result in %eax.
_X86_64_CODE = {
    "load8": bytes.fromhex("0fb607c3"),    # movzbl (%rdi),%eax ; ret
    "load16": bytes.fromhex("0fb707c3"),   # movzwl (%rdi),%eax ; ret
    "load32": bytes.fromhex("8b07c3"),     # mov    (%rdi),%eax ; ret
    "store8": bytes.fromhex("408837c3"),   # mov    %sil,(%rdi) ; ret
    "store16": bytes.fromhex("668937c3"),  # mov    %si,(%rdi)  ; ret
    "store32": bytes.fromhex("8937c3"),    # mov    %esi,(%rdi) ; ret
}
_SLOT = 16  # bytes per function in the code page (aligned entry points)

# PYFUNCTYPE: called with the GIL held (releasing it around one instruction costs more than the instruction)
_LOAD = ctypes.PYFUNCTYPE(ctypes.c_uint32, ctypes.c_void_p)
_STORE = ctypes.PYFUNCTYPE(None, ctypes.c_void_p, ctypes.c_uint32)


class MappedAccess:
    """The six width-exact functions: ``load{8,16,32}(address) -> int``, ``store{8,16,32}(address, value)``."""

    def __init__(self):
        if platform.machine().lower() not in ("x86_64", "amd64"):
            raise HalFault(f"width-exact memory-BAR access is implemented for x86-64 only, not "
                           f"{platform.machine() or 'this machine'}")
        libc = ctypes.CDLL(None, use_errno=True)
        mprotect = libc.mprotect
        mprotect.argtypes = (ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int)
        mprotect.restype = ctypes.c_int
        self._page = mmap.mmap(-1, mmap.PAGESIZE, prot=mmap.PROT_READ | mmap.PROT_WRITE)
        for i, code in enumerate(_X86_64_CODE.values()):
            self._page[i * _SLOT:i * _SLOT + len(code)] = code
        # the buffer export pins the page for the life of the process (it is never closed)
        self._anchor = ctypes.c_char.from_buffer(self._page)
        base = ctypes.addressof(self._anchor)
        if mprotect(base, mmap.PAGESIZE, mmap.PROT_READ | mmap.PROT_EXEC) != 0:
            err = ctypes.get_errno()
            raise HalFault(f"cannot make the register-access code executable: {os.strerror(err)}")
        for i, name in enumerate(_X86_64_CODE):
            proto = _LOAD if name.startswith("load") else _STORE
            setattr(self, name, proto(base + i * _SLOT))
        self._self_test()

    def _self_test(self) -> None:
        """Each store changes exactly its own bytes and each load returns exactly its own, on a scratch word."""
        scratch = (ctypes.c_uint8 * 8)(*range(0xA0, 0xA8))
        a = ctypes.addressof(scratch)
        self.store16(a + 2, 0x1234)
        self.store8(a + 5, 0x1FF)
        self.store32(a + 4, self.load32(a + 4) ^ 0x0F000000)
        expect = [0xA0, 0xA1, 0x34, 0x12, 0xA4, 0xFF, 0xA6, 0xA7 ^ 0x0F]
        if list(scratch) != expect or self.load16(a + 2) != 0x1234 or self.load8(a + 5) != 0xFF:
            raise HalFault(f"register-access self-test failed: {list(scratch)} != {expect}")


_mapped: MappedAccess | None = None


def mapped_access() -> MappedAccess:
    """The process-wide :class:`MappedAccess` (built on first use)."""
    global _mapped
    if _mapped is None:
        _mapped = MappedAccess()
    return _mapped


_PREAD_ERR = "{path}: {bits}-bit read at 0x{offset:x} failed: {err}"


def pread_reg(fd: int, nbytes: int, offset: int, path: str, pread=os.pread) -> int:
    """One little-endian register of ``nbytes`` (1, 2 or 4) read by one pread of exactly that size."""
    try:
        data = pread(fd, nbytes, offset)
    except OSError as exc:
        raise HalFault(_PREAD_ERR.format(path=path, bits=8 * nbytes, offset=offset, err=exc.strerror)) from None
    if len(data) != nbytes:
        raise HalFault(f"{path}: {8 * nbytes}-bit read at 0x{offset:x} returned {len(data)} bytes")
    return int.from_bytes(data, "little")


def pwrite_reg(fd: int, nbytes: int, offset: int, value: int, path: str, pwrite=os.pwrite) -> None:
    """One little-endian register of ``nbytes`` (1, 2 or 4) written by one pwrite of exactly that size."""
    data = (value & ((1 << (8 * nbytes)) - 1)).to_bytes(nbytes, "little")
    try:
        n = pwrite(fd, data, offset)
    except OSError as exc:
        raise HalFault(f"{path}: {8 * nbytes}-bit write at 0x{offset:x} failed: {exc.strerror}") from None
    if n != nbytes:
        raise HalFault(f"{path}: {8 * nbytes}-bit write at 0x{offset:x} wrote {n} bytes")
