"""A small ctypes shim over the Linux real-time calls the loop needs (no C extension to build).

- :func:`sleep_until_ns`: ``clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)``. An absolute deadline
  does not drift: a late wake-up shortens the next sleep instead of shifting every later tick.
- :func:`wait_until_ns`: the same, waking ``spin_ns`` early and spinning on the clock to the deadline.
  The wake-up from a sleep is where the lateness comes from (timer and scheduler latency, and on a VM
  the hypervisor waking an idle vCPU): measured here with a bare loop under SCHED_FIFO, sleeping to the
  deadline gave p50 41 us / p99 155 us, waking 300 us early and spinning p50 0.2 us / p99 0.4-7 us.
- :func:`lock_memory`: ``mlockall(MCL_CURRENT | MCL_FUTURE)`` so no page fault stalls a tick.
- :func:`set_fifo`: ``sched_setscheduler(SCHED_FIFO)``.
- :func:`set_parent_death_signal`: ``prctl(PR_SET_PDEATHSIG)``, so the loop process learns at once
  when the daemon's API process dies and can centre the valves.
- :func:`sd_notify`: the systemd notification protocol (one datagram to ``$NOTIFY_SOCKET``); a no-op
  when not started by systemd.

Each setup call returns ``(ok, message)`` instead of raising: the daemon must keep running without
real-time rights, but say so loudly (status ``rt.warnings`` and the log).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import os
import socket
import time

CLOCK_MONOTONIC = 1
TIMER_ABSTIME = 1
MCL_CURRENT = 1
MCL_FUTURE = 2
PR_SET_PDEATHSIG = 1


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


_libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
_nanosleep = getattr(_libc, "clock_nanosleep", None)
if _nanosleep is not None:
    _nanosleep.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec), ctypes.POINTER(_Timespec)]
    _nanosleep.restype = ctypes.c_int

# One preallocated timespec: the loop sleeps 1000 times a second and must not allocate per call.
_deadline = _Timespec(0, 0)
_deadline_ref = ctypes.byref(_deadline)


def monotonic_ns() -> int:
    return time.monotonic_ns()  # CLOCK_MONOTONIC, the same clock clock_nanosleep waits on


def sleep_until_ns(deadline_ns: int) -> None:
    """Sleep until CLOCK_MONOTONIC reaches ``deadline_ns`` (returns at once if it already has)."""
    if _nanosleep is None:  # not Linux/glibc: relative sleep, less precise but correct
        rest = deadline_ns - time.monotonic_ns()
        if rest > 0:
            time.sleep(rest * 1e-9)
        return
    _deadline.tv_sec = deadline_ns // 1_000_000_000
    _deadline.tv_nsec = deadline_ns % 1_000_000_000
    while True:
        rc = _nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, _deadline_ref, None)
        if rc != errno.EINTR:  # clock_nanosleep returns the error number itself, not -1
            return


def wait_until_ns(deadline_ns: int, spin_ns: int) -> None:
    """Sleep until ``deadline_ns - spin_ns``, then spin on CLOCK_MONOTONIC until ``deadline_ns``. The cost
    is a core busy for ``spin_ns`` of every period; ``spin_ns = 0`` is a plain :func:`sleep_until_ns`."""
    if spin_ns <= 0:
        sleep_until_ns(deadline_ns)
        return
    sleep_until_ns(deadline_ns - spin_ns)
    clock = time.monotonic_ns
    while clock() < deadline_ns:
        pass


def lock_memory() -> tuple[bool, str]:
    if _libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0:
        return True, "memory locked (mlockall)"
    err = ctypes.get_errno()
    return False, (f"mlockall failed: {os.strerror(err)}; page faults may delay ticks "
                   "(raise LimitMEMLOCK / ulimit -l)")


def set_fifo(priority: int) -> tuple[bool, str]:
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        return True, f"SCHED_FIFO priority {priority}"
    except (PermissionError, OSError) as exc:
        return False, (f"SCHED_FIFO priority {priority} refused ({exc.strerror or exc}); the loop runs "
                       "with normal priority (set LimitRTPRIO / CPUSchedulingPolicy=fifo or run with CAP_SYS_NICE)")


def set_affinity(cpu: int) -> tuple[bool, str]:
    try:
        os.sched_setaffinity(0, {cpu})
        return True, f"pinned to CPU {cpu}"
    except OSError as exc:
        return False, f"cannot pin to CPU {cpu}: {exc.strerror}"


def avoid_cpu(cpu: int) -> tuple[bool, str]:
    """Keep this process (and what it forks later) off ``cpu``, the loop's: its Python work then never
    shares that core's time or caches with the loop (a light form of isolcpus)."""
    try:
        others = os.sched_getaffinity(0) - {cpu}
        if not others:
            return False, f"only CPU {cpu} is available: the API process shares it with the loop"
        os.sched_setaffinity(0, others)
        return True, f"API process kept off CPU {cpu} (on {sorted(others)})"
    except (AttributeError, OSError) as exc:
        return False, f"could not keep the API process off CPU {cpu}: {exc}"


def set_parent_death_signal(sig: int) -> bool:
    prctl = getattr(_libc, "prctl", None)
    if prctl is None:
        return False
    return prctl(PR_SET_PDEATHSIG, ctypes.c_ulong(sig), 0, 0, 0) == 0


def sd_notify(message: str) -> bool:
    """Send ``message`` (e.g. ``READY=1``, ``WATCHDOG=1``, ``STATUS=...``) to systemd, if it listens."""
    path = os.environ.get("NOTIFY_SOCKET")
    if not path:
        return False
    if path.startswith("@"):  # abstract namespace socket
        path = "\0" + path[1:]
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC) as sock:
            sock.sendto(message.encode(), path)
        return True
    except OSError:
        return False


def watchdog_interval_s() -> float | None:
    """Half of systemd's WatchdogSec (``$WATCHDOG_USEC``) when the watchdog is on for this process."""
    usec = os.environ.get("WATCHDOG_USEC")
    pid = os.environ.get("WATCHDOG_PID")
    if not usec or (pid and pid.isdigit() and int(pid) != os.getpid()):
        return None
    try:
        return int(usec) * 1e-6 / 2.0
    except ValueError:
        return None
