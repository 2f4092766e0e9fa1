#!/usr/bin/env python3
"""One full PciHal read + write cycle on the register emulators: Python-side cost per tick (issue 7 target <= 150 us).

A tick is read() (latch 3 counters, scan 6 pressures with tag checks, DI) plus write() (3 codes + strobe; the
extruder toggles every 100 ticks so the DO path is exercised). The emulators' own work is included, so this is
an upper bound on the Python cost with cards. Printed: median and p99 per cycle, with the emulators' access log
off (as a daemon would run) and on (as the tests run), and the register accesses per tick.

Also printed: the measured cost of one 2-byte pread on a tmpfs file, times the I/O-port accesses per tick, as an
estimate of the syscall share on the real cards (each I/O-port register access is one pread/pwrite through sysfs;
the kernel's port access itself is not included).

Before / after the width-exact shims (issue 19), side by side in the same run: the same cycle, with every driver
access also made through a card access path onto tmpfs files of the BARs' sizes (pread/pwrite for the
PCI-1720U/1710UL, a mapping for the PCI-6601's MITE and TIO). "before" uses the pre-shim access path (memoryview item access on the mappings, struct-packed
pread/pwrite), "after" the shims of pneu.drivers.shims. The emulators still answer the reads; the extra path
is the cost a tick pays to reach the registers.
"""

from __future__ import annotations

import gc
import json
import os
import statistics
import sys
import tempfile
import time

import numpy as np

import mmap
import struct

from pneu import config
from pneu.drivers.pcihal import EmulatedPciHal
from pneu.drivers.regions import CardRegions, FileRegion, IoPortRegion


class MemoryviewMapping:
    """The pre-shim mapped access (baseline): one typed memoryview item per access."""

    def __init__(self, buffer):
        mv = memoryview(buffer)
        self.size = len(mv)
        self._b, self._h, self._i = mv.cast("B"), mv.cast("H"), mv.cast("I")

    def read8(self, o): return self._b[o]
    def read16(self, o): return self._h[o >> 1]
    def read32(self, o): return self._i[o >> 2]
    def write8(self, o, v): self._b[o] = v & 0xFF
    def write16(self, o, v): self._h[o >> 1] = v & 0xFFFF
    def write32(self, o, v): self._i[o >> 2] = v & 0xFFFFFFFF


class StructPread:
    """The pre-shim I/O-port access (baseline): struct-packed pread/pwrite of exactly the width."""

    _U16, _U32 = struct.Struct("<H"), struct.Struct("<I")

    def __init__(self, path):
        self._fd = os.open(path, os.O_RDWR)
        self.size = os.fstat(self._fd).st_size

    def read8(self, o): return os.pread(self._fd, 1, o)[0]
    def read16(self, o): return self._U16.unpack(os.pread(self._fd, 2, o))[0]
    def read32(self, o): return self._U32.unpack(os.pread(self._fd, 4, o))[0]
    def write8(self, o, v): os.pwrite(self._fd, bytes((v & 0xFF,)), o)
    def write16(self, o, v): os.pwrite(self._fd, self._U16.pack(v & 0xFFFF), o)
    def write32(self, o, v): os.pwrite(self._fd, self._U32.pack(v & 0xFFFFFFFF), o)


class Mirrored:
    """Each access goes through ``path`` (the access mechanism under test) and then to the emulator."""

    def __init__(self, emulator, path):
        self.emulator, self.path, self.size = emulator, path, emulator.size

    def read8(self, o): self.path.read8(o); return self.emulator.read8(o)
    def read16(self, o): self.path.read16(o); return self.emulator.read16(o)
    def read32(self, o): self.path.read32(o); return self.emulator.read32(o)
    def write8(self, o, v): self.path.write8(o, v); self.emulator.write8(o, v)
    def write16(self, o, v): self.path.write16(o, v); self.emulator.write16(o, v)
    def write32(self, o, v): self.path.write32(o, v); self.emulator.write32(o, v)


def access_path_hal(cfg, shims: bool, tmp: str):
    """EmulatedPciHal whose register traffic also goes through the pre-shim or the shim access path."""
    hal = EmulatedPciHal(cfg, analog_in=None, log=False)
    cards = hal.cards
    paths = {}
    for name, size in (("ao", 0x20), ("ai", 0x20), ("mite", 0x1000), ("tio", 0x1000)):
        fname = os.path.join(tmp, f"{name}-{'shim' if shims else 'base'}")
        with open(fname, "wb") as fh:
            fh.write(bytes(size))
        if name in ("ao", "ai"):
            paths[name] = IoPortRegion(fname) if shims else StructPread(fname)
        elif shims:
            paths[name] = FileRegion(fname, size)
        else:
            fd = os.open(fname, os.O_RDWR)
            paths[name] = MemoryviewMapping(mmap.mmap(fd, size))
    state = MemoryviewMapping(bytearray(0x40))  # the emulator's own memory: the same in both variants
    for off in range(0, 0x40, 2):
        state.write16(off, cards.ao.state.read16(off))
    cards.ao.state = state
    hal._regions = CardRegions(ao=Mirrored(cards.ao, paths["ao"]), ai=Mirrored(cards.ai, paths["ai"]),
                               mite=Mirrored(cards.counter.mite, paths["mite"]),
                               tio=Mirrored(cards.counter.tio, paths["tio"]),
                               tio_phys=cards.counter.tio_phys, tio_len=cards.counter.tio_len,
                               addresses={k: "emulator" for k in ("pci1720", "pci1710", "pci6601")})
    return hal


def cycle_times(log: bool, n: int = 20000, warmup: int = 500, hal=None) -> tuple[np.ndarray, int]:
    cfg = config.default()
    if hal is None:
        hal = EmulatedPciHal(cfg, analog_in=None, log=log)
    hal.cards.ai.input_v[:6] = [3.0, 2.0, 3.1, 2.1, 3.2, 2.2]
    hal.start()
    ctr = hal.cards.counter
    valves = np.array([5.5, 4.5, 5.2])
    times = np.empty(n)
    perf = time.perf_counter
    gc.disable()  # as the daemon's loop does: no collector pauses inside a tick
    try:
        for i in range(warmup + n):
            ctr.move(0, 3)
            t0 = perf()
            hal.read()
            hal.write(valves, (i // 100) & 1 == 1)
            t1 = perf()
            if i >= warmup:
                times[i - warmup] = t1 - t0
            if log and i % 1000 == 0:
                hal.cards.clear_logs()
        hal.cards.clear_logs()
        hal.read()
        hal.write(valves, False)
        accesses = sum(len(r.log or []) for r in (hal.cards.ao, hal.cards.ai, hal.cards.counter.mite,
                                                  hal.cards.counter.tio))
        io_accesses = sum(len(r.log or []) for r in (hal.cards.ao, hal.cards.ai))
    finally:
        gc.enable()
        hal.close()
    return times * 1e6, (accesses, io_accesses)


def pread_cost_us(n: int = 20000) -> float:
    with tempfile.NamedTemporaryFile(dir="/dev/shm" if os.path.isdir("/dev/shm") else None) as fh:
        fh.write(bytes(32))
        fh.flush()
        fd = os.open(fh.name, os.O_RDWR)
        try:
            samples = []
            for _ in range(5):
                t0 = time.perf_counter()
                for _ in range(n):
                    os.pread(fd, 2, 6)
                samples.append((time.perf_counter() - t0) / n * 1e6)
        finally:
            os.close(fd)
    return statistics.median(samples)


def main() -> dict:
    res = {}
    cfg = config.default()
    tmp = "/dev/shm" if os.path.isdir("/dev/shm") else tempfile.gettempdir()
    with tempfile.TemporaryDirectory(dir=tmp) as d:
        both = {}
        for rep in range(3):  # interleaved, so load changes hit both alike
            for shims in (False, True):
                t, _ = cycle_times(False, n=5000, warmup=300, hal=access_path_hal(cfg, shims, d))
                both.setdefault(shims, []).append(t)
        for shims in (False, True):
            t = np.concatenate(both[shims])
            key = "access_path_after_shims" if shims else "access_path_before_shims"
            res[key] = {"median_us": float(np.median(t)), "p99_us": float(np.percentile(t, 99)), "cycles": len(t)}
        b, a = res["access_path_before_shims"]["median_us"], res["access_path_after_shims"]["median_us"]
        res["access_path_ratio_after_before"] = a / b
        print(f"hal cycle + every access through a card access path (tmpfs BAR files): before shims (memoryview, "
              f"struct pread) median {b:.1f} us, after shims median {a:.1f} us, ratio {a / b:.2f} "
              f"(target <= 150 us)")
    for log in (False, True):
        t, (accesses, io_accesses) = cycle_times(log)
        key = "log_on" if log else "log_off"
        res[key] = {"median_us": float(np.median(t)), "p90_us": float(np.percentile(t, 90)),
                    "p99_us": float(np.percentile(t, 99)), "cycles": len(t)}
        print(f"hal cycle (read+write, emulators, access log {'on ' if log else 'off'}): "
              f"median {res[key]['median_us']:.1f} us  p90 {res[key]['p90_us']:.1f} us  p99 {res[key]['p99_us']:.1f} us"
              f"  over {len(t)} cycles (target <= 150 us; p99 includes preemption on a loaded machine)")
    res["register_accesses_per_tick"] = accesses
    res["io_port_accesses_per_tick"] = io_accesses
    res["pread_2_bytes_us"] = pread_cost_us()
    print(f"register accesses per tick: {accesses} ({io_accesses} on the I/O-port cards); one 2-byte pread "
          f"{res['pread_2_bytes_us']:.2f} us -> ~{io_accesses * res['pread_2_bytes_us']:.0f} us of syscalls "
          f"per tick on the real cards (estimate)")
    return res


if __name__ == "__main__":
    out = main()
    if "--json" in sys.argv:
        json.dump(out, sys.stdout)
