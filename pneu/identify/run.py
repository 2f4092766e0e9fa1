"""One identification: the steps in order on a rig, a progress line per step with its ETA, the result as
the identified.yaml mapping (pneu.identified). Ctrl-C between or inside programs centres the valves."""

from __future__ import annotations

import datetime
import hashlib
import sys
import time
from pathlib import Path

from pneu.errors import UserError
from pneu.identify.steps import ALIASES, SECTION, STEPS


class SupplyNotConfirmed(UserError):
    """A flow step was asked for without the operator confirming the air supply is on."""


def select(only: str | None) -> list[str]:
    if not only:
        return list(STEPS)
    names = [s.strip() for s in only.split(",") if s.strip()]
    for n in names:
        if n not in STEPS and n not in ALIASES:
            raise UserError(f"--only {n!r}: unknown step (steps: {', '.join(list(STEPS) + list(ALIASES))})")
    names = [m for n in names for m in ALIASES.get(n, (n,))]
    if names:
        names.append("verify")  # what was measured is verified before the controller takes it
    return [n for n in STEPS if n in names]  # always in the dependency order


def plan_text(names) -> str:
    total = sum(STEPS[n][1] for n in names)
    lines = [f"{n:10s} ~{STEPS[n][1]:4.0f} s of rig time{'  (air supply on)' if STEPS[n][2] else ''}  "
             f"{STEPS[n][0].__doc__.strip().splitlines()[0]}" for n in names]
    return "\n".join(lines + [f"total ~{total:.0f} s"])


def identify(rig, cfg, names, known=None, supply_confirmed: bool = False, hal_name: str = "",
             out=None) -> tuple[dict, dict]:
    """Run the named steps on ``rig``; returns (identified mapping, raw data per step for the figures).
    ``known``: an earlier identification whose values stand in for steps not run now. Progress lines go
    to ``out`` (default: sys.stdout as it is at the call, not at import)."""
    out = sys.stdout if out is None else out
    if any(STEPS[n][2] for n in names) and not supply_confirmed:
        raise SupplyNotConfirmed("the valve, chamber and friction steps open the valves: confirm the air supply "
                                 "is on (--supply-on) after pneud reports SAFE")
    known = {k: v for k, v in (known or {}).items() if k not in ("meta", "verification")}
    results, raws = {}, {}
    total_eta = sum(STEPS[n][1] for n in names)
    t_start = rig.elapsed_s
    done_eta = 0.0
    for idx, name in enumerate(names):
        fn, eta, _ = STEPS[name]
        print(f"[{idx + 1}/{len(names)}] {name}: ~{eta:.0f} s (all remaining ~{total_eta - done_eta:.0f} s)",
              file=out, flush=True)
        t0, w0 = rig.elapsed_s, time.perf_counter()
        key = SECTION.get(name, name)
        section, raw = fn(rig, {**known, **results})
        if section is None:  # the step could not run on this rig (verify through pneud): it says so
            print(f"      {name}: not available on this rig; the file records no {key}", file=out, flush=True)
            continue
        raws[key] = raw
        results[key] = section
        done_eta += eta
        print(f"      {name}: done in {rig.elapsed_s - t0:.1f} s of rig time ({time.perf_counter() - w0:.1f} s wall)",
              file=out, flush=True)
    cfg_text = Path(cfg.path.split(" (")[0]).read_bytes() if Path(cfg.path.split(" (")[0]).exists() else b""
    meta = {"format": 1, "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "config": cfg.path, "config_sha256": hashlib.sha256(cfg_text).hexdigest(), "hal": hal_name,
            "supply_bar_abs": float(cfg.pneumatics.supply_bar_abs), "steps": list(names),
            "rig_time_s": round(rig.elapsed_s - t_start, 2)}
    # steps not run now keep the previous identification's values
    data = {"meta": meta}
    for key in dict.fromkeys(SECTION.get(n, n) for n in STEPS):
        if key in results:
            data[key] = _plain(results[key])
        elif key in known:
            data[key] = known[key]
    return data, raws


def _plain(obj):
    """numpy scalars and arrays to plain YAML types."""
    import numpy as np
    if isinstance(obj, dict):
        return {k: _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    return obj
