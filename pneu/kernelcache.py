"""numba's compile cost: paid once per machine ahead of use, and announced wherever it can still happen.

numba compiles a kernel for the host CPU on its first call and keeps the machine code in an on-disk cache
keyed on the source file, the numba version and the CPU (name and features). A cold cache makes the first
`pneuctl sim` of a fresh install take ~40 s instead of ~2 s, so:

- `pneuctl warm` (run by `make demo`, `make test` and the rig installation) compiles every kernel group by
  running its real workload once, then writes a stamp per group;
- a command that needs a group whose stamp is missing or stale (an edited kernel, a new CPU, another numba)
  says so on one line, warms that group first, then runs as fast as a warm one;
- pneud compiles its loop's kernels in the loop process's warm-up, before it enters the 1 kHz loop and
  before it reports READY, and logs the same line when the stamp is cold.

A stamp holds a digest of everything numba keys the cache on plus the group's sources; it sits where numba
puts its cache for the same user ($NUMBA_CACHE_DIR when set, else the package's __pycache__ when it is
writable, else the user's cache directory), so a stamp never claims a cache this user cannot load.
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path

_PKG = Path(__file__).resolve().parent

# Each group: the packages (or single modules, by file name) whose kernels its workload compiles, and the measured cold compile time on this
# project's 2-core VMs (README, "First run"), for the announcement.
GROUPS: dict[str, tuple[tuple[str, ...], str]] = {
    "planner": (("planning",), "the planner's kernels, ~10 s"),
    "loop": (("control", "rt", "daemon", "sim", "jobparse.py"),
             "the control loop's and the simulated rig's kernels, ~40 s"),
}


def _cpu_key() -> str:
    try:
        import llvmlite.binding as llvm
        import numba
        return "|".join((numba.__version__, llvm.get_host_cpu_name(), llvm.get_host_cpu_features().flatten(),
                         sys.version.split()[0]))
    except Exception:  # numba or llvmlite unusable: nothing can be cached, every stamp is cold
        return "no-numba"


def digest(group: str) -> str:
    """What a warm cache of ``group`` depends on: numba/llvm/CPU/Python and every source file of its packages."""
    if group not in GROUPS:
        raise KeyError(f"unknown kernel group {group!r} (known: {', '.join(GROUPS)})")
    h = hashlib.sha256(_cpu_key().encode())
    for sub in GROUPS[group][0]:
        for f in _sources(sub):
            src = f.read_bytes()
            if b"numba" in src:  # a kernel module, or one that inlines kernels (numba keys on the file alone)
                h.update(str(f.relative_to(_PKG)).encode())
                h.update(src)
    return h.hexdigest()


def _sources(sub: str) -> list[Path]:
    path = _PKG / sub
    return [path] if path.suffix == ".py" else sorted(path.rglob("*.py"))


def _writable(d: Path) -> bool:
    try:
        d.mkdir(parents=True, exist_ok=True)
        probe = d / f".probe-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
        return True
    except OSError:
        return False


def stamp_dir() -> Path:
    """Where numba keeps this user's cache (numba.core.caching's locator order), and our stamps with it."""
    env = os.environ.get("NUMBA_CACHE_DIR")
    if env:
        return Path(env) / "pneu-stamps"
    in_tree = _PKG / "__pycache__"
    if _writable(in_tree):
        return in_tree
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "pneu"


def _stamp(group: str) -> Path:
    return stamp_dir() / f"kernels-{group}.stamp"


def is_warm(group: str) -> bool:
    try:
        return _stamp(group).read_text() == digest(group)
    except OSError:
        return False


def cold(groups) -> list[str]:
    return [g for g in groups if not is_warm(g)]


def purge(group: str) -> int:
    """Drop numba's cached machine code of ``group``'s packages; returns how many files went.

    numba keys a cached kernel on its own source file only, yet bakes in the constants it reads from other
    modules (slot indices, enums): an edit there leaves a stale kernel that numba would load silently. A
    stale stamp (pneu.kernelcache.digest covers every kernel module of the group) therefore drops the
    group's whole cache before it is compiled again, in the package's __pycache__ and under $NUMBA_CACHE_DIR.
    """
    subs = GROUPS[group][0]
    files = []
    env = os.environ.get("NUMBA_CACHE_DIR")
    packages = [sub for sub in subs if not sub.endswith(".py")]
    modules = [sub[:-3] + "." for sub in subs if sub.endswith(".py")]  # numba names a module's files stem.func-...
    if env:  # numba then keeps every cache there (its user-provided locator comes first), under the source path
        marks = tuple(f"{os.sep}pneu{os.sep}{sub}{os.sep}" for sub in packages)
        if Path(env).is_dir():
            files = [f for f in Path(env).rglob("*.nb[ic]") if any(m in str(f) for m in marks)
                     or (str(f.parent).endswith(f"{os.sep}pneu") and f.name.startswith(tuple(modules)))]
    else:
        for sub in packages:
            for d in (_PKG / sub).rglob("__pycache__"):
                files += list(d.glob("*.nbi")) + list(d.glob("*.nbc"))
        for stem in modules:
            files += [f for f in (_PKG / "__pycache__").glob(stem + "*") if f.suffix in (".nbi", ".nbc")]
    n = 0
    for f in files:
        try:
            f.unlink()
            n += 1
        except OSError:  # read-only install or already gone: numba recompiles in memory
            pass
    return n


def mark_warm(group: str) -> None:
    try:
        d = stamp_dir()
        d.mkdir(parents=True, exist_ok=True)
        _stamp(group).write_text(digest(group))
    except OSError:  # a read-only install: the next command announces again, which is the truth there
        pass


def announcement(groups, prog: str) -> str | None:
    """The one line a command prints before a compile, or None when every group is warm."""
    todo = cold(groups)
    if not todo:
        return None
    what = "; ".join(GROUPS[g][1] for g in todo)
    return f"{prog}: compiling for this CPU, first run only: {what} (`pneuctl warm` does it ahead)"


def watch_compiles(report) -> bool:
    """Call ``report(name)`` whenever numba compiles anything from now on in this process (numba's
    "numba:compile" event). The loop process installs it after its warm-up: a compile inside a tick would
    stall the 1 kHz loop for seconds, so it must be seen, not guessed. Costs nothing while nothing compiles."""
    try:
        from numba.core import event
    except Exception:
        return False

    class _Compiles(event.Listener):
        def on_start(self, ev):
            pass

        def on_end(self, ev):
            disp = (ev.data or {}).get("dispatcher")
            report(getattr(getattr(disp, "py_func", None), "__qualname__", repr(disp)))

    event.register("numba:compile", _Compiles())
    return True
