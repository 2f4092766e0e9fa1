#!/usr/bin/env python3
"""Cost of one plausibility tick (pneu.rt.plausibility.Plausibility.check), side by side with a baseline
version of the module in the same run: the same synthetic printing ticks (three axes, chamber pressures
swinging with the valve commands, axis A's count standing still in stretches of 60 ticks so the frozen
encoder's force and mass balance run) through both.

    bench/bench_plausibility.py --baseline BASE.py --baseline-states STATES.py --baseline-config BASE_RIG.yaml
                                [--ticks 20000 --repeats 5]

BASE.py is a copy of an earlier pneu/rt/plausibility.py (e.g. `git show c914b9b:pneu/rt/plausibility.py`),
STATES.py the pneu/rt/states.py it imports and BASE_RIG.yaml the rig.yaml it reads its keys from. Prints the median and p99 per tick (us) of each and
their ratio.
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _ticks(n: int, seed: int = 1):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1e-3
    u = 5.0 + 2.5 * np.sin(2 * np.pi * np.outer(t, [1.0, 1.3, 0.7]))
    p = np.empty((n, 3, 2))
    p[:, :, 0] = 3.0 + 0.6 * np.sin(2 * np.pi * np.outer(t, [1.0, 1.3, 0.7]) - 0.3)
    p[:, :, 1] = 6.0 - p[:, :, 0]
    p += rng.normal(0.0, 0.0075, p.shape)
    p = np.round(p / 0.00244) * 0.00244
    y = 250.0 + 20.0 * np.sin(2 * np.pi * np.outer(t, [1.0, 1.3, 0.7]))
    counts = np.round(y * 1000.0).astype(np.int64)
    for k0 in range(0, n, 200):  # axis A's count stands still for 60 ticks of every 200
        counts[k0:k0 + 60, 0] = counts[k0, 0]
    return u, p, y, counts


def _time(checker, fb, u, p, y, counts, repeats):
    zeros = np.zeros(3)
    per = []
    for _ in range(repeats):
        checker.reset()
        for k in range(len(u)):
            fb.counts[:] = counts[k]
            fb.pressures_bar[:] = p[k]
            fb.pistons_mm[:] = y[k]
            t0 = time.perf_counter_ns()
            checker.check(fb, u[k], y[k], y[k], zeros, 1e-3)
            per.append(time.perf_counter_ns() - t0)
    a = np.array(per[len(u):]) * 1e-3  # the first repeat warms the caches
    return float(np.median(a)), float(np.percentile(a, 99))


def main(argv=None) -> int:
    from pneu import config
    from pneu.hal.base import Feedback
    from pneu.rt.plausibility import Plausibility
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", required=True)
    ap.add_argument("--baseline-config", required=True)
    ap.add_argument("--baseline-states", required=True)
    ap.add_argument("--ticks", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args(argv)
    import pneu.rt.states as states_now
    st_spec = importlib.util.spec_from_file_location("states_baseline", a.baseline_states)
    states_base = importlib.util.module_from_spec(st_spec)
    st_spec.loader.exec_module(states_base)
    sys.modules["pneu.rt.states"] = states_base  # the baseline module imports its own margin names
    try:
        spec = importlib.util.spec_from_file_location("plausibility_baseline", a.baseline)
        base_mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(base_mod)
    finally:
        sys.modules["pneu.rt.states"] = states_now
    cfg = config.default()
    import yaml
    raw = yaml.safe_load(Path(a.baseline_config).read_text())

    class _Sec:
        def __init__(self, d):
            self.__dict__.update(d)

    class _Cfg:
        pass
    base_cfg = _Cfg()
    for name in ("pneumatics", "valves", "cylinders"):
        setattr(base_cfg, name, getattr(cfg, name))
    base_cfg.safety = _Sec(raw["safety"])
    base_cfg.valves = cfg.valves
    from pneu.config import valve_sign  # noqa: F401  (the baseline imports it too)
    fb = Feedback()
    u, p, y, counts = _ticks(a.ticks)
    new = Plausibility(cfg)
    old = base_mod.Plausibility(base_cfg)
    for chk in (new, old):  # compile outside the timing
        _time(chk, fb, u[:100], p[:100], y[:100], counts[:100], 2)
    rows = []
    for name, chk in (("baseline", old), ("this tree", new)):
        rows.append((name,) + _time(chk, fb, u, p, y, counts, a.repeats))
    for name, med, p99 in rows:
        print(f"{name:10s} median {med:6.2f} us  p99 {p99:6.2f} us per tick")
    print(f"ratio (this tree / baseline): median {rows[1][1] / rows[0][1]:.2f}, p99 {rows[1][2] / rows[0][2]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
