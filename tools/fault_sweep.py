"""Detection latency of a simulated-rig fault over the instant it strikes: the fault is injected at many
instants of a printed job and each run reports how many ticks after the fault's *effect onset* the daemon's
loop tripped. The measure (and the onset rules) of tests/faults/test_injected_faults.py, which runs one
instant through a real pneud; here the daemon's own RtLoop runs headless (pneu.rt.headless: in-process,
virtual time), so a sweep of 40 instants takes about ten seconds and repeats bit for bit.

Onset rules (what makes a signal wrong, or the motion leave its fault-free band):

- ``encoder_frozen``: the true piston has moved more than 0.1 mm (100 counts) from where the counter froze,
  more than a healthy encoder on a sticking seal shows;
- ``pressure_stuck``: the sensor's noise-free value has left the frozen reading by 0.03 bar (4 sigma of
  the simulated noise);
- ``supply_lost``: a noise-free chamber pressure leaves the fault-free run's, at the same plant time, by
  0.03 bar (the headless runs repeat bit for bit up to the injection, so the fault-free run is the
  faulty one's twin). tests/faults/test_injected_faults.py, which has no twin, takes the mean of the six
  falling below 4.15 bar, the fault-free minimum over prints: at instants where the mean runs near that
  minimum it calls the onset early;
- ``valve_stuck_open``: the axis' following error exceeds the controller's fault-free band (0.6 mm);
- the others (a jump, an open circuit, out of range): the first faulty sample.

``python -m tools.fault_sweep encoder_frozen:axis=0 --n 40`` prints one line per instant and the spread.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass

import numpy as np

from pneu.errors import UserError
from pneu.sim import faults as sim_faults
from pneu.sim import layout
from pneu.sim.backend import SimHal

FROZEN_BAND_MM = 0.1
NOISE_BAND_BAR = 0.03
MEAN_BAND_BAR = 4.15
TRACKING_BAND_MM = 0.6


class TruthHal(SimHal):
    """SimHal that keeps, per read, the plant time, the true pistons (mm), the noise-free sensor values
    (bar, each sensor's gain and offset applied) and what the sensors read, in arrays of ``n`` reads."""

    def __init__(self, cfg, n: int, **kw):
        super().__init__(cfg, **kw)
        self.t = np.zeros(n)
        self.y = np.zeros((n, 3))
        self.p = np.zeros((n, 3, 2))
        self.p_read = np.zeros((n, 3, 2))
        self.k = 0

    def _do_read(self):
        fb = super()._do_read()
        k = self.k
        if k < len(self.t):
            x = self.x
            self.t[k] = x[layout.X_T]
            self.y[k] = (x[layout.X_Q:layout.X_Q + 3] - self.params.scalars[layout.SC_ORIGIN]) * 1e3
            self.pressures_noise_free_bar_into(self.p[k])
            self.p_read[k] = fb.pressures_bar
            self.k = k + 1
        return fb


@dataclass
class Instant:
    at_s: float
    onset: int | None      # ticks after the injection (None: no effect seen before the run ended)
    trip: int | None       # ticks after the injection (None: never detected)
    kind: str              # the daemon's fault name
    message: str = ""      # and its text
    unseen_mm: float = float("nan")  # encoder_frozen: the true piston's travel past the frozen reading at the trip

    @property
    def latency(self) -> int | None:
        return None if self.trip is None or self.onset is None else self.trip - self.onset


def _onset(spec: sim_faults.Fault, hal: TruthHal, tel: dict, a: int, n: int, twin: TruthHal | None) -> int | None:
    """Ticks after the injection (read index ``a``) at which the fault's effect appears, or None when it
    never appears before the run ends (the trip came first: "before its effect", never a latency)."""
    name, par = spec.name, spec.params
    if name == "encoder_frozen":
        ax = int(par.get("axis", 0))
        hit = np.abs(hal.y[a:n, ax] - hal.y[a, ax]) > FROZEN_BAND_MM
    elif name == "pressure_stuck":
        ax, ch = int(par.get("axis", 0)), int(par.get("chamber", 0))
        hit = np.abs(hal.p_read[a:n, ax, ch] - hal.p[a:n, ax, ch]) > NOISE_BAND_BAR
    elif name == "supply_lost" and twin is not None:
        m = min(n, twin.k)
        hit = np.abs(hal.p[a:m] - twin.p[a:m]).reshape(-1, 6).max(axis=1) > NOISE_BAND_BAR
    elif name == "supply_lost":
        hit = hal.p[a:n].reshape(-1, 6).mean(axis=1) < MEAN_BAND_BAR
    elif name == "valve_stuck_open":
        ax = int(par.get("axis", 0))
        rows = np.searchsorted(hal.t[:n], tel["t_s"] - 1e-9)  # telemetry tick -> read index
        err = np.abs(tel["q_ref_mm"][:, ax] - tel["q_mm"][:, ax])
        late = (rows >= a) & (err > TRACKING_BAND_MM)
        return int(rows[np.argmax(late)]) - a if late.any() else None
    else:
        return 0
    return int(np.argmax(hit)) if hit.any() else None


def run_instant(cfg, kin, job, spec: sim_faults.Fault, at_s: float, seed: int = 3, n_reads: int = 1 << 20,
                profile: str = "nominal", twin: TruthHal | None = None) -> Instant:
    """One headless print with ``spec`` injected at plant time ``at_s``; ``twin``: the fault-free run
    of the same job, seed and profile (:func:`fault_free`)."""
    from pneu.rt.headless import run_headless
    f = sim_faults.make_fault(spec.name, at_s, **spec.params)
    hal = TruthHal(cfg, n_reads, seed=seed, clock="virtual", start="home", faults=[f], profile=profile)
    try:
        res = run_headless(job, hal, cfg, kin, record_truth=False)
    finally:
        hal.close()
    n = hal.k
    a = int(np.searchsorted(hal.t[:n], at_s - 1e-9))
    if not res.faults:
        return Instant(at_s, None, None, "none", "")
    trip = int(np.searchsorted(hal.t[:n], res.faults[0]["t_s"] - 1e-9))
    unseen = float("nan")
    if spec.name == "encoder_frozen":
        ax = int(spec.params.get("axis", 0))
        unseen = float(abs(hal.y[min(trip, n - 1), ax] - hal.y[a, ax]))
    return Instant(at_s, _onset(spec, hal, res.telemetry, a, n, twin), trip - a, res.faults[0]["kind"],
                   res.faults[0]["message"], unseen)


def fault_free(cfg, kin, job, seed: int = 3, profile: str = "nominal"):
    """The fault-free run: its TruthHal (the twin of every faulty run) and the plant times of its first
    and last extruding tick."""
    from pneu.rt.headless import run_headless
    hal = TruthHal(cfg, 1 << 20, seed=seed, clock="virtual", start="home", profile=profile)
    try:
        res = run_headless(job, hal, cfg, kin, record_truth=False)
    finally:
        hal.close()
    ext = np.flatnonzero(res.telemetry["extrude"])
    return hal, float(res.telemetry["t_s"][ext[0]]), float(res.telemetry["t_s"][ext[-1]])


def sweep(cfg, kin, job, spec: sim_faults.Fault, n: int = 40, frac=(0.1, 0.9), seed: int = 3,
          profile: str = "nominal") -> list[Instant]:
    """``n`` instants spread evenly over ``frac`` of the extruding span of the job."""
    twin, t0, t1 = fault_free(cfg, kin, job, seed, profile)
    times = np.linspace(t0 + frac[0] * (t1 - t0), t0 + frac[1] * (t1 - t0), n)
    return [run_instant(cfg, kin, job, spec, float(t), seed, twin.k + 100, profile, twin) for t in times]


def main(argv=None) -> int:
    from pneu import config
    from pneu.kinematics import DeltaKinematics
    from pneu.planning import samples

    ap = argparse.ArgumentParser(prog="python -m tools.fault_sweep", description=__doc__.splitlines()[0])
    ap.add_argument("fault", help="a pneu.sim.faults.parse_cli word without @time, e.g. encoder_frozen:axis=0")
    ap.add_argument("--job", default="circle", help="a sample name (pneu.planning.samples)")
    ap.add_argument("--n", type=int, default=40)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--profile", default="nominal", help="the simulated rig's profile (pneu.sim.params.PROFILES)")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="what-if config setting, e.g. safety.valve_flow_gain_lo=0.85 (an identified rig's values)")
    args = ap.parse_args(argv)
    cfg = config.default()
    if args.set:
        over: dict = {}
        for item in args.set:
            path, _, value = item.partition("=")
            sec, _, key = path.partition(".")
            num = [int(x) if x.strip().lstrip("-").isdigit() else float(x) for x in value.split(",")]
            over.setdefault(sec, {})[key] = num if "," in value else num[0]
        cfg = cfg.with_overrides(over)
    kin = DeltaKinematics.from_config(cfg)
    try:
        job = samples.load(args.job, cfg)
        spec = sim_faults.parse_cli(args.fault)
    except UserError as exc:  # an unknown fault, parameter or sample: one line, nothing run
        print(f"sweep: error: {exc}", file=sys.stderr)
        return 2
    out = sweep(cfg, kin, job, spec, args.n, seed=args.seed, profile=args.profile)
    for r in out:
        if r.trip is None:
            print(f"at {r.at_s:8.3f} s: not detected")
        elif r.onset is None:
            print(f"at {r.at_s:8.3f} s: tripped before any effect, +{r.trip:4d} ticks after injection ({r.message})")
        else:
            unseen = "" if r.unseen_mm != r.unseen_mm else f", {r.unseen_mm:.1f} mm unseen"
            print(f"at {r.at_s:8.3f} s: onset +{r.onset:4d}, trip +{r.trip:4d} ticks after injection: "
                  f"{r.latency:4d} after onset{unseen} ({r.message})")
    lat = [r.latency for r in out if r.latency is not None]
    early = sum(r.trip is not None and r.onset is None for r in out)
    if early:
        print(f"{spec.name}: {early} of {len(out)} instants tripped before the effect appeared")
    if lat:
        q = np.percentile(lat, [0, 50, 90, 100])
        print(f"{spec.name}: {len(lat)} of {len(out)} instants detected; ticks after onset min {q[0]:.0f} / "
              f"median {q[1]:.0f} / p90 {q[2]:.0f} / max {q[3]:.0f}")
        kinds = sorted({r.kind for r in out if r.trip is not None})
        print(f"{spec.name}: detected as " + ", ".join(f"{k} {sum(r.kind == k for r in out)}" for k in kinds))
        unseen = [r.unseen_mm for r in out if r.unseen_mm == r.unseen_mm]
        if unseen:
            print(f"{spec.name}: unseen travel at the trip min {min(unseen):.1f} / median {np.median(unseen):.1f} / "
                  f"max {max(unseen):.1f} mm")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
