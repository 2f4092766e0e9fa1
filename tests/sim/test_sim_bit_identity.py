"""Same seed, same Feedback, bit for bit, across refactors of SimHal's per-tick path.

The reference (tests/sim/data/fixed_seed_runs.npz) was recorded from the SimHal of commit b7d608b, before
the sensor pipeline moved into the plant's numba call; the controller is tuned against this simulator, so
a speed-up must not change one bit of what read() returns. Two runs:

- "mismatched": seed 3, random start, homed zero, 2 s of moving valve commands (sines plus noise), the
  extruder toggling, safe() and advance() in between;
- "hard": seed 5 (3 ms line delay), 0.6 s with every sensor, valve, supply and stall fault of
  pneu.sim.faults injected along the way.

Every tick records the whole Feedback (t_s, seq, counts, pistons_mm, pressures_bar, digital_in) and the
channel registers (ADC codes, 32-bit counters, DAC codes); the final plant state is compared as well.
Regenerate only on purpose (a deliberate physics change): ``.venv/bin/python tests/sim/test_sim_bit_identity.py --write``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from pneu.sim.backend import SimHal

DATA = Path(__file__).resolve().parent / "data" / "fixed_seed_runs.npz"
FIELDS = ("t_s", "seq", "counts", "pistons_mm", "pressures_bar", "digital_in", "adc_codes", "counter_raw",
          "applied_codes")


def _commands(n, seed):
    t = np.arange(n) * 1e-3
    rng = np.random.default_rng(seed)
    u = 5.0 + 1.5 * np.sin(2 * np.pi * np.array([0.9, 1.3, 0.6]) * t[:, None] + np.array([0.0, 2.0, 4.0]))
    u += 0.3 * rng.standard_normal((n, 3))
    u[::97] = rng.uniform(-1.0, 11.0, size=u[::97].shape)  # clipped at the valve range now and then
    return u


def _run(hal, ticks, u, events=None):
    rec = {k: [] for k in FIELDS}
    events = events or {}
    for k in range(ticks):
        action = events.get(k)
        if action == "safe":
            hal.safe()
        elif action == "advance":
            hal.advance(3)
        elif action is not None:
            name, params = action
            hal.inject(name, **params)
        fb = hal.read()
        for f in ("t_s", "seq", "digital_in"):
            rec[f].append(getattr(fb, f))
        for f in ("counts", "pistons_mm", "pressures_bar"):
            rec[f].append(getattr(fb, f).copy())
        rec["adc_codes"].append(hal.adc_codes.copy())
        rec["counter_raw"].append(hal.counter_raw.copy())
        hal.write(u[k], bool((k // 50) % 2))
        rec["applied_codes"].append(hal.applied_codes.copy())
    out = {f: np.array(v) for f, v in rec.items()}
    out["final_x"] = hal.x.copy()
    return out


def record(cfg) -> dict:
    """Both reference runs as one flat dict of arrays ("<run>/<field>")."""
    runs = {}
    hal = SimHal(cfg, profile="mismatched", seed=3, start="random")
    hal.start()
    hal.set_zero(hal.known_zero_counts())
    runs["mismatched"] = _run(hal, 2000, _commands(2000, 11), {700: "safe", 1200: "advance"})
    hal.close()
    hal = SimHal(cfg, profile="hard", seed=5, start="home")
    hal.start()
    hal.set_zero(hal.known_zero_counts())
    faults = {
        60: ("encoder_jump", {"axis": 1, "counts": -7000}),
        90: ("pressure_stuck", {"axis": 0, "chamber": 1}),
        120: ("pressure_open", {"axis": 2, "chamber": 0}),
        150: ("pressure_out_of_range", {"axis": 1, "chamber": 1}),
        200: ("tick_stall", {"duration_s": 0.02}),
        260: ("encoder_frozen", {"axis": 2}),
        330: ("valve_stuck_open", {"axis": 0, "spool": 0.6}),
        400: ("supply_lost", {}),
        450: "safe",
    }
    runs["hard"] = _run(hal, 600, _commands(600, 12), faults)
    hal.close()
    return {f"{run}/{k}": v for run, d in runs.items() for k, v in d.items()}


def test_fixed_seed_runs_are_bit_identical_to_the_reference(cfg):
    ref = np.load(DATA)
    got = record(cfg)
    assert sorted(got) == sorted(ref.files)
    for key in ref.files:
        want, have = ref[key], got[key]
        assert have.dtype == want.dtype and have.shape == want.shape, key
        # array_equal on the raw bytes: -0.0 vs 0.0 or a 1-ulp difference would both fail
        assert have.tobytes() == want.tobytes(), f"{key}: first difference at flat index " \
            f"{int(np.flatnonzero(have.ravel() != want.ravel())[0]) if have.size else -1}"
    # the runs really exercised the pipeline: motion, wraps of nothing hidden, faults visible
    assert np.ptp(ref["mismatched/pistons_mm"], axis=0).min() > 5.0
    assert np.all(ref["hard/adc_codes"][-1][0, 1] == ref["hard/adc_codes"][95][0, 1])  # pressure_stuck
    assert ref["hard/adc_codes"][-1][2, 0] == 0 and ref["hard/adc_codes"][-1][1, 1] == 4095
    assert ref["hard/t_s"][201] - ref["hard/t_s"][200] > 0.015                          # the stall


if __name__ == "__main__":
    if "--write" not in sys.argv:
        sys.exit("usage: test_sim_bit_identity.py --write   (overwrites the reference)")
    from pneu import config
    DATA.parent.mkdir(exist_ok=True)
    np.savez_compressed(DATA, **record(config.load()))
    print(f"wrote {DATA} ({DATA.stat().st_size} bytes)")
