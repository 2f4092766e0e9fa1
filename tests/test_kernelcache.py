"""The compile cost is paid ahead and announced where it can still happen (pneu.kernelcache, pneuctl warm)."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np

from pneu import kernelcache


def test_stamp_follows_numba_cache_location_and_key(tmp_path, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    assert kernelcache.stamp_dir() == tmp_path / "pneu-stamps"
    assert not kernelcache.is_warm("planner") and kernelcache.cold(["planner", "loop"]) == ["planner", "loop"]
    line = kernelcache.announcement(["planner"], "pneuctl")
    assert line.startswith("pneuctl: compiling for this CPU, first run only: the planner's kernels")
    kernelcache.mark_warm("planner")
    assert kernelcache.is_warm("planner") and kernelcache.announcement(["planner"], "pneuctl") is None
    # another CPU (or numba) is another cache: the stamp no longer matches
    monkeypatch.setattr(kernelcache, "_cpu_key", lambda: "other-cpu")
    assert not kernelcache.is_warm("planner")


def test_a_compile_after_the_watch_is_installed_is_reported():
    from numba import njit

    seen = []
    assert kernelcache.watch_compiles(seen.append)

    @njit
    def fresh_kernel(x):
        return x * 2.0

    assert fresh_kernel(np.float64(1.5)) == 3.0
    assert "test_a_compile_after_the_watch_is_installed_is_reported.<locals>.fresh_kernel" in seen
    n = len(seen)
    fresh_kernel(np.float64(2.0))  # same types: no compile
    assert len(seen) == n


def test_cold_plan_announces_once_then_runs_silently(tmp_path):
    """A fresh cache (a new machine, as CI's): the first `pneuctl plan` says it compiles, the second does not."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    cmd = [sys.executable, "-m", "pneu.cli.main", "plan", "sample:cuboid", "-o", str(tmp_path / "job.json")]
    first = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert first.returncode == 0, first.stderr
    assert first.stderr.splitlines()[0].startswith("pneuctl: compiling for this CPU, first run only: the planner")
    assert "planner kernels ready" in first.stderr
    second = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert second.returncode == 0, second.stderr
    assert "compiling" not in second.stderr


def test_a_stale_group_drops_its_numba_cache_only(tmp_path, monkeypatch):
    """numba keys a kernel on its own file but bakes in constants of others: a stale stamp drops the group's
    cached code (here under $NUMBA_CACHE_DIR, laid out as numba does: the source directory's path)."""
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    planning = tmp_path / str(kernelcache._PKG / "planning").lstrip("/")
    rt = tmp_path / str(kernelcache._PKG / "rt").lstrip("/")
    for d in (planning, rt):
        d.mkdir(parents=True)
        (d / "walk.walk-24.py311.nbi").write_text("")
        (d / "walk.walk-24.py311.1.nbc").write_text("")
    assert kernelcache.purge("planner") == 2
    assert not list(planning.iterdir()) and len(list(rt.iterdir())) == 2  # the loop group's files stay
