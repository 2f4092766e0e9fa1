"""Same seed, same Feedback, across refactors of SimHal's per-tick path, on any x86-64 machine.

The reference (tests/sim/data/fixed_seed_runs.npz) was recorded from the SimHal of commit b7d608b, before
the sensor pipeline moved into the plant's numba call; the controller is tuned against this simulator, so
a speed-up must not change what read() returns. Two runs:

- "mismatched": seed 3, random start, homed zero, 2 s of moving valve commands (sines plus noise), the
  extruder toggling, safe() and advance() in between;
- "hard": seed 5 (3 ms line delay), 0.6 s with every sensor, valve, supply and stall fault of
  pneu.sim.faults injected along the way.

Every tick records the whole Feedback (t_s, seq, counts, pistons_mm, pressures_bar, digital_in) and the
channel registers (ADC codes, 32-bit counters, DAC codes); the final plant state is compared as well.

What must hold where:
- on one machine, two runs are equal bit for bit (numba compiles one machine code, the seeds fix the noise);
- against the stored reference, recorded on another CPU: numba compiles for the host CPU (instruction
  selection, fused multiply-adds, libm), so the last bits of the continuous plant state differ. Measured
  between the Intel Xeon that recorded it and an AMD EPYC: every sensor, counter and DAC code equal, the
  final state within 5e-14 of each state group's magnitude. The test allows ``STATE_RTOL`` = 1e-9 of the
  group's magnitude (2e4 x that rounding) and, for the quantized channels, at most ``MAX_FLIPS`` readings
  one code apart (a rounding difference that lands on a quantization edge). A physics change is far
  outside that: one friction parameter changed by 1e-6 relative fails it (tested below).
Regenerate only on purpose (a deliberate physics change): ``.venv/bin/python tests/sim/test_sim_bit_identity.py --write``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from pneu.sim import layout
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


def record(cfg, tweak=None) -> dict:
    """Both reference runs as one flat dict of arrays ("<run>/<field>"); ``tweak(hal)`` may change the plant
    after construction (the test of the tolerance)."""
    runs = {}
    hal = SimHal(cfg, profile="mismatched", seed=3, start="random")
    if tweak is not None:
        tweak(hal)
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


STATE_RTOL = 1e-9
MAX_FLIPS = 3
# the plant state's slots by quantity (pneu.sim.layout), each compared against its own magnitude
STATE_GROUPS = ((layout.X_Q, 3), (layout.X_P, 3), (layout.X_V, 6), (layout.X_S, 3), (layout.X_SD, 3), (layout.X_MA, 6), (layout.X_TA, 6),
                (layout.X_Z, 3), (layout.X_PS, 1), (layout.X_LAG, 6), (layout.X_T, 1), (layout.X_HYS, 3))
EXACT = ("t_s", "seq", "digital_in", "applied_codes")
QUANTIZED = {"counts": 1.0, "counter_raw": 1.0, "adc_codes": 1.0, "pistons_mm": 1e-3}  # one code / 1 um


def _differences(ref, got, lsb_bar: float) -> list[str]:
    """What in ``got`` departs from ``ref`` by more than another CPU's rounding can explain (empty: agree)."""
    bad = []
    if sorted(got) != sorted(ref):
        return [f"keys differ: {sorted(set(got) ^ set(ref))}"]
    for key in sorted(ref):
        run, field = key.split("/")
        want, have = np.asarray(ref[key]), np.asarray(got[key])
        if have.dtype != want.dtype or have.shape != want.shape:
            bad.append(f"{key}: dtype/shape {have.dtype}{have.shape} != {want.dtype}{want.shape}")
            continue
        if field == "final_x":
            covered = sum(n for _, n in STATE_GROUPS)
            assert covered == layout.X_HYS + 3 == want.size, "a state slot is not in STATE_GROUPS"
            for start, n in STATE_GROUPS:
                w, h = want[start:start + n], have[start:start + n]
                tol = STATE_RTOL * max(float(np.abs(w).max()), np.finfo(float).tiny)
                d = float(np.abs(h - w).max())
                if not d <= tol:
                    bad.append(f"{key}[{start}:{start + n}]: differs by {d:.3g} > {tol:.3g}")
            continue
        if field in EXACT:
            if have.tobytes() != want.tobytes():
                bad.append(f"{key}: not equal (first at flat index {int(np.flatnonzero(have.ravel() != want.ravel())[0])})")
            continue
        lsb = lsb_bar if field == "pressures_bar" else QUANTIZED[field]
        d = np.abs(have.astype(float) - want.astype(float)).ravel()
        flips = np.flatnonzero(d > 0)
        if flips.size > MAX_FLIPS or (flips.size and d.max() > lsb * (1 + 1e-9)):
            bad.append(f"{key}: {flips.size} readings differ, by up to {d.max():.3g} (allowed {MAX_FLIPS} of one code)")
    return bad


def _lsb_bar(cfg) -> float:
    hal = SimHal(cfg, profile="nominal", seed=0, start="home")
    return hal.cal.bar_per_v * hal.cal.adc_full_scale_v / 4096.0


def test_two_runs_on_this_machine_are_bit_identical(cfg):
    a, b = record(cfg), record(cfg)
    for key in a:
        # the raw bytes: -0.0 vs 0.0 or a 1-ulp difference would both fail
        assert a[key].tobytes() == b[key].tobytes(), key


def test_fixed_seed_runs_agree_with_the_reference_on_any_cpu(cfg):
    ref = np.load(DATA)
    got = record(cfg)
    assert _differences({k: ref[k] for k in ref.files}, got, _lsb_bar(cfg)) == []
    # the runs really exercised the pipeline: motion, wraps of nothing hidden, faults visible
    assert np.ptp(ref["mismatched/pistons_mm"], axis=0).min() > 5.0
    assert np.all(ref["hard/adc_codes"][-1][0, 1] == ref["hard/adc_codes"][95][0, 1])  # pressure_stuck
    assert ref["hard/adc_codes"][-1][2, 0] == 0 and ref["hard/adc_codes"][-1][1, 1] == 4095
    assert ref["hard/t_s"][201] - ref["hard/t_s"][200] > 0.015                          # the stall


def test_a_one_ppm_physics_change_breaks_the_agreement(cfg):
    """The tolerance is no blanket: axis A's Coulomb friction 1e-6 higher (relative) fails it."""
    def tweak(hal):
        hal.params.axis[layout.AX_FC0, 0] *= 1.0 + 1e-6

    ref = np.load(DATA)
    bad = _differences({k: ref[k] for k in ref.files}, record(cfg, tweak), _lsb_bar(cfg))
    assert any(b.startswith("mismatched/final_x") for b in bad), bad


if __name__ == "__main__":
    if "--write" not in sys.argv:
        sys.exit("usage: test_sim_bit_identity.py --write   (overwrites the reference)")
    from pneu import config
    DATA.parent.mkdir(exist_ok=True)
    np.savez_compressed(DATA, **record(config.load()))
    print(f"wrote {DATA} ({DATA.stat().st_size} bytes)")
