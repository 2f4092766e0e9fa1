"""`pneuctl identify --show`: the identification and, in words, what changed since the previous one."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from pneu import identified
from pneu.errors import ConfigError

# (section, key, what it means, relative change worth a word, the maintenance hint when it rises)
WATCH = (
    ("friction", "coulomb_n", "Coulomb friction", 0.15, "seals or band wearing or drying: check lubrication"),
    ("breakaway", "breakaway_n", "breakaway force", 0.20, "stiction rising: seals ageing, contamination"),
    ("friction", "viscous_n_s_per_m", "viscous friction", 0.30, "lubricant thickening or guide preload"),
    ("valves", "dead_band", "valve dead band", 0.20, "spool wear or contamination"),
    ("chambers", "dead_volume_a_cm3", "upper dead volume", 0.20, "a fitting or tube changed, or a leak"),
    ("chambers", "dead_volume_b_cm3", "lower dead volume", 0.20, "a fitting or tube changed, or a leak"),
    ("sensors", "pressure_noise_bar", "pressure-sensor noise", 0.30, "a sensor or its cable degrading"),
)


def changes(new: dict, old: dict) -> list[str]:
    """Sentences for every watched value that moved more than its threshold on some axis."""
    out = []
    for section, key, what, thr, hint in WATCH:
        if section not in new or section not in old:
            continue
        a = np.asarray(new[section][key], dtype=float).reshape(-1)
        b = np.asarray(old[section][key], dtype=float).reshape(-1)
        for i, (x, y) in enumerate(zip(a, b)):
            if abs(y) < 1e-12:
                continue
            rel = (x - y) / abs(y)
            if abs(rel) > thr:
                label = "ABC"[i] if a.size == 3 else f"{'ABC'[i // 2]}{i % 2 + 1}"
                verb = "rose" if rel > 0 else "fell"
                out.append(f"{what} on {label} {verb} {abs(rel) * 100:.0f} % ({y:.4g} -> {x:.4g})"
                           + (f": {hint}" if rel > 0 else ""))
    if "valves" in new and "valves" in old:
        d = np.abs(np.asarray(new["valves"]["null_offset"]) - np.asarray(old["valves"]["null_offset"]))
        for i in np.flatnonzero(d > 0.005):
            out.append(f"valve null offset on {'ABC'[i]} moved {d[i]:.4f} of half range: spool drift or a new valve")
    return out


def show(state_dir, cfg) -> str:
    path = Path(state_dir) / identified.FILE_NAME
    if not path.exists():
        raise ConfigError(f"{path}: no identification yet (run pneuctl identify)")
    new = identified.load(path)
    text = [f"# {path}", yaml.safe_dump(new, sort_keys=False, default_flow_style=None, width=110).rstrip(),
            "what the controller uses (trusted: 1-sigma within issue 16's tolerance; kept by the verification):"]
    text += [f"- {line}" for line in identified.summary(new, cfg)]
    old = identified.previous(state_dir)
    if old is None:
        text.append("no previous identification to compare with")
    else:
        said = changes(new, old)
        text.append(f"since the previous identification ({old['meta']['date']}):")
        text += [f"- {s}" for s in said] or ["- nothing moved beyond its threshold"]
    return "\n".join(text)
