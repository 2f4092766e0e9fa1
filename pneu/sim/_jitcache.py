"""Keep numba's on-disk cache of the plant kernels consistent across modules.

numba keys a cached function on its own source file only; the plant inlines kernels from valve.py,
chamber.py, friction.py and multibody.py, so an edit there would leave a stale compiled plant. At import
we hash all kernel sources and, when the hash changed, drop this package's cached objects (*.nbi/*.nbc).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

_HERE = Path(__file__).resolve().parent
_KERNEL_SOURCES = ("layout.py", "valve.py", "chamber.py", "friction.py", "multibody.py", "plant.py", "sensors.py", "tick.py",
                  "stiction.py")


def refresh() -> None:
    digest = hashlib.sha256()
    for name in _KERNEL_SOURCES:
        digest.update((_HERE / name).read_bytes())
    cache_dir = _HERE / "__pycache__"
    stamp = cache_dir / "kernels.sha256"
    want = digest.hexdigest()
    try:
        if stamp.read_text() == want:
            return
    except OSError:
        pass
    try:
        cache_dir.mkdir(exist_ok=True)
        for f in list(cache_dir.glob("*.nbi")) + list(cache_dir.glob("*.nbc")):
            f.unlink(missing_ok=True)
        stamp.write_text(want)
    except OSError:  # read-only install: numba falls back to compiling in memory
        pass
