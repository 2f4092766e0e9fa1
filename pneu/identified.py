"""identified.yaml: what `pneuctl identify` measured on the rig, validated strictly on load (like rig.yaml),
and how the measured values replace the config's nominal ones (docs/identify.md).

The file is written by pneu.identify, kept beside its predecessors (``history/identified-<date>.yaml``),
loaded by pneud at start (the path is in ``status``) and by ``pneuctl sim --identified``. A section that
was not measured is absent; :func:`apply` only replaces what was measured:

| file key | replaces (config) | used by |
|---|---|---|
| valves.dead_band - 2 dead_band_sigma + valve_hysteresis (per valve; mean of 3 in the config) | Controller.dead_band, control.valve_dead_band | the best scheme's dead-band skip |
| valves.null_offset | (new) Controller.null_offset | the command's null-offset compensation |
| valves.sonic_conductance_* (mean) | valves.sonic_conductance_m3_per_s_pa | the pressure loop's valve model, the plausibility envelope |
| valves.critical_pressure_ratio_assumed (with C) | valves.critical_pressure_ratio | the same, the b C was measured with |
| chambers.dead_volume_* (mean) | cylinders.dead_volume_a/b_cm3 | the pressure loop's chamber model |
| friction.coulomb_n, pressure_sum_bar | control.friction_coulomb_n (F_C0 = F_C - k sum) | friction feed-forward |
| friction.viscous_n_s_per_m, stribeck_speed_mm_s (where a steady pass saw it) | control.friction_viscous_n_s_per_m, friction_stribeck_speed_mm_s | friction feed-forward |
| breakaway.breakaway_n / friction.coulomb_n | control.friction_breakaway_ratio | friction feed-forward |
| sensors.pressure_noise_bar (largest) | safety.pressure_noise_bar | the plausibility envelope's thresholds, the frozen encoder |
| sensors.pressure_noise_bar (least) x (1 - 3 pressure_noise_rel_sigma) | safety.pressure_noise_min_bar | the stuck sensor's repeated-code runs |
| breakaway.breakaway_n x 1.3 | safety.frozen_breakaway_n | the frozen encoder's force balance, FERROR's standstill allowance (auto) |
| valves.dead_band + null_offset + 3 sigma each (largest) | safety.valve_null_band | the frozen encoder's mass balance |
| valves.sonic_conductance_* (least) x (1 - 3 flow_fit_rms) / the mean | safety.valve_flow_gain_lo | the frozen encoder's mass balance |
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import yaml

from pneu.config import read_yaml, valve_sign
from pneu.errors import ConfigError

FORMAT = 1
FILE_NAME = "identified.yaml"


def _num(lo=-math.inf, hi=math.inf):
    return ("num", lo, hi)


def _vec(n, lo=-math.inf, hi=math.inf):
    return ("vec", n, lo, hi)


SCHEMA = {
    "meta": {"format": ("int",), "date": ("str",), "config": ("str",), "config_sha256": ("str",),
             "hal": ("str",), "supply_bar_abs": _num(1.0, 12.0), "steps": ("list",), "rig_time_s": _num(0.0)},
    "sensors": {"pressure_noise_bar": ("mat", 3, 2, 0.0, 1.0), "pressure_noise_rel_sigma": _num(0.0, 1.0),
                "encoder_noise_um": _vec(3, 0.0, 1000.0), "rest_pressure_bar": ("mat", 3, 2, -2.0, 12.0)},
    "valves": {"null_offset": _vec(3, -0.2, 0.2), "null_offset_sigma": _vec(3, 0.0, 1.0),
               "dead_band": _vec(3, 0.0, 0.3), "dead_band_sigma": _vec(3, 0.0, 1.0),
               "sonic_conductance_pos_m3_per_s_pa": _vec(3, 1e-11, 1e-7),
               "sonic_conductance_neg_m3_per_s_pa": _vec(3, 1e-11, 1e-7),
               "flow_fit_rms": _vec(3, 0.0, 1.0), "critical_pressure_ratio_assumed": _num(0.0, 1.0),
               "sonic_conductance_rel_sigma": _vec(3, 0.0, 10.0), "valve_hysteresis": _vec(3, 0.0, 0.1),
               "flow_map_exponent": _vec(3, 0.3, 3.0), "pulses_cut": _vec(3, 0.0, 1000.0)},
    "chambers": {"dead_volume_a_cm3": _vec(3, 0.0, 500.0), "dead_volume_b_cm3": _vec(3, 0.0, 500.0),
                 "dead_volume_a_sigma_cm3": _vec(3, 0.0, 500.0), "dead_volume_b_sigma_cm3": _vec(3, 0.0, 500.0),
                 "delay_s": _vec(3, 0.0, 0.1)},
    "breakaway": {"breakaway_n": _vec(3, 0.0, 1000.0), "gravity_n": _vec(3), "pressure_sum_bar": _vec(3, -2.0, 24.0)},
    "friction": {"coulomb_n": _vec(3, 0.0, 1000.0), "coulomb_sigma_n": _vec(3, 0.0, 1000.0),
                 "viscous_n_s_per_m": _vec(3, -1000.0, 10000.0), "viscous_sigma_n_s_per_m": _vec(3, 0.0, 10000.0),
                 "stribeck_speed_mm_s": _vec(3, 0.0, 1000.0), "friction_fit_rms_n": _vec(3, 0.0, 1000.0),
                 "pressure_sum_bar": _vec(3, -2.0, 24.0), "levels_n": ("list",), "speeds_mm_s": ("list",),
                 "steady_speeds_mm_s": ("list",)},
    "verification": {"path": ("str",), "trials": ("list",), "applied": ("list",)},
}
# keys a file may lack (written by an earlier pneu): the value they qualify is then not trusted
OPTIONAL = {("valves", "sonic_conductance_rel_sigma"), ("valves", "valve_hysteresis"), ("valves", "flow_map_exponent"),
            ("valves", "pulses_cut"),
            ("friction", "steady_speeds_mm_s")}


def _check(value, spec, where):
    kind = spec[0]
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
    elif kind == "str":
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
    elif kind == "list":
        if not isinstance(value, list):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
    elif kind == "num":
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ConfigError(f"{where}: expected a finite number, got {value!r}")
        if not spec[1] <= value <= spec[2]:
            raise ConfigError(f"{where}: {value} outside {spec[1]}..{spec[2]}")
    elif kind == "vec":
        if not isinstance(value, list) or len(value) != spec[1]:
            raise ConfigError(f"{where}: expected a list of {spec[1]} numbers, got {value!r}")
        for i, v in enumerate(value):
            _check(v, ("num", spec[2], spec[3]), f"{where}[{i}]")
    elif kind == "mat":
        if not isinstance(value, list) or len(value) != spec[1]:
            raise ConfigError(f"{where}: expected {spec[1]} rows of {spec[2]}, got {value!r}")
        for i, row in enumerate(value):
            _check(row, ("vec", spec[2], spec[3], spec[4]), f"{where}[{i}]")


def validate(data, path: str) -> dict:
    """The parsed mapping, checked: known sections and keys only, every key of a present section there,
    values of the right shape and range. One ConfigError line naming the file and the key otherwise."""
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of sections at the top level")
    if "meta" not in data:
        raise ConfigError(f"{path}: meta: missing section")
    for section, values in data.items():
        keys = SCHEMA.get(section)
        if keys is None:
            raise ConfigError(f"{path}: {section}: unknown section (known: {', '.join(SCHEMA)})")
        if not isinstance(values, dict):
            raise ConfigError(f"{path}: {section}: expected a mapping")
        for key, value in values.items():
            if key not in keys:
                raise ConfigError(f"{path}: {section}.{key}: unknown key")
            _check(value, keys[key], f"{path}: {section}.{key}")
        for key in keys:
            if key not in values and (section, key) not in OPTIONAL:
                raise ConfigError(f"{path}: {section}.{key}: missing key")
    ver = data.get("verification")
    if ver is not None:
        for g in ver["applied"]:
            if g not in GROUPS:
                raise ConfigError(f"{path}: verification.applied: unknown group {g!r} (groups: {', '.join(GROUPS)})")
    if data["meta"]["format"] != FORMAT:
        raise ConfigError(f"{path}: meta.format: {data['meta']['format']} (this pneu reads format {FORMAT})")
    return data


def load(path) -> dict:
    p = Path(path)
    return validate(read_yaml(p, "identification"), str(p))


def save(data: dict, state_dir) -> Path:
    """Write ``identified.yaml`` into ``state_dir`` (atomically), the previous one moved to history/."""
    validate(data, FILE_NAME)
    d = Path(state_dir)
    d.mkdir(parents=True, exist_ok=True)
    target = d / FILE_NAME
    if target.exists():
        hist = d / "history"
        hist.mkdir(exist_ok=True)
        try:
            old_date = load(target)["meta"]["date"].replace(":", "").replace("-", "")
        except ConfigError:
            old_date = "unreadable"
        dest = hist / f"identified-{old_date}.yaml"
        n = 1
        while dest.exists():
            dest = hist / f"identified-{old_date}-{n}.yaml"
            n += 1
        os.replace(target, dest)
    tmp = target.with_suffix(".yaml.tmp")
    tmp.write_text("# written by pneuctl identify (docs/identify.md); do not edit by hand\n"
                   + yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=110))
    os.replace(tmp, target)
    return target


def previous(state_dir) -> dict | None:
    """The newest identification in ``state_dir``/history, or None."""
    hist = Path(state_dir) / "history"
    files = sorted(hist.glob("identified-*.yaml"), key=lambda p: p.stat().st_mtime) if hist.is_dir() else []
    for p in reversed(files):
        try:
            return load(p)
        except ConfigError:
            continue
    return None


def overrides(ident: dict, cfg) -> dict:
    """Config overrides (section -> key -> value) from an identification: the means of measured per-axis
    values where the config holds one number (see the module's table), for the groups :func:`decisions`
    lets through (trusted, and kept by the verification); the others keep the config's nominal values."""
    out: dict[str, dict] = {}
    use = {g: d["use"] for g, d in decisions(ident, cfg).items()}
    v = ident.get("valves")
    if v and use["valves"]:
        out.setdefault("control", {})["valve_dead_band"] = float(np.mean(dead_band(ident, cfg)))
    if v and use["conductance"]:
        c = 0.5 * (np.mean(v["sonic_conductance_pos_m3_per_s_pa"]) + np.mean(v["sonic_conductance_neg_m3_per_s_pa"]))
        out.setdefault("valves", {})["sonic_conductance_m3_per_s_pa"] = float(c)
        # C and b come as a pair: the pulses measure C psi(p_d/p_u; b) at their pressure ratios (0.6-0.78), and
        # C is that divided by the flow function of the b the identification assumed; a model with another b
        # would pass another flow there (PLANT.md 1.1: +-0.05 in b moves psi(0.7) by 3-4 %)
        out["valves"]["critical_pressure_ratio"] = float(v["critical_pressure_ratio_assumed"])
    ch = ident.get("chambers")
    if ch and use["chambers"]:
        out.setdefault("cylinders", {}).update(
            dead_volume_a_cm3=float(max(0.5, np.mean(ch["dead_volume_a_cm3"]))),
            dead_volume_b_cm3=float(max(0.5, np.mean(ch["dead_volume_b_cm3"]))))
    line = line_delay_s(ident, cfg)
    if line is not None:
        # the onset is a line fit on the 1 kHz samples of the rise: known within one tick either way
        tick = cfg.control.period_s
        out.setdefault("valves", {}).update(line_delay_min_s=max(0.0, line - tick), line_delay_max_s=line + tick)
    saf = _safety_overrides(ident, cfg)
    if saf:
        out["safety"] = saf
    f = ident.get("friction")
    if f and use["friction"]:
        k = cfg.control.friction_coulomb_per_bar_n
        fc = np.array(f["coulomb_n"])
        fc0 = fc - k * np.array(f["pressure_sum_bar"])  # F_C = F_C0 + k (P1 + P2), PLANT.md 2.1
        ctl = out.setdefault("control", {})
        ctl["friction_coulomb_n"] = float(max(0.0, np.mean(fc0)))
        ctl["friction_viscous_n_s_per_m"] = float(max(0.0, np.mean(f["viscous_n_s_per_m"])))
        ctl["friction_stribeck_speed_mm_s"] = stribeck_speed_mm_s(ident, cfg)
        b = ident.get("breakaway")
        if b:
            ratio = float(np.mean(np.array(b["breakaway_n"]) / np.maximum(fc, 1e-6)))
            # the feed-forward's ratio stays below the measured one: a full breakaway pulse that arrives a
            # few ms early kicks the piston (docs/control.md: 1.2 measured best against the plant's 1.45)
            ctl["friction_breakaway_ratio"] = float(max(1.0, min(ratio, cfg.control.friction_breakaway_ratio)))
    return out


STRIBECK_SEEN = 1.5  # a pass at v <= 1.5 v_s carries exp(-(v/v_s)^2) >= e^-2.25 ~ 10 % of F_S - F_C (PLANT.md 2.1)


def stribeck_speed_mm_s(ident: dict, cfg) -> float:
    """The feed-forward's Stribeck speed: the mean over the axes whose fit saw it, the config's for the
    others. The curve F_C + (F_S - F_C) exp(-(v/v_s)^2) + sigma2 v is fitted to steady friction only
    (steps.friction_estimate: speed bins above the speed where the Stribeck term is negligible, and the
    cruise means of steady passes below it; their speeds are ``steady_speeds_mm_s``); where the slowest
    of them is faster than STRIBECK_SEEN v_s the exponential is below 10 % of F_S - F_C at every measured
    speed, the fit's v_s is wherever its grid lands (2 mm/s on every stiction-profile axis whose slowest
    steady pass was 30 mm/s, against 10 mm/s true) and says nothing about the plant: the low-speed hump a
    stop and a reversal pass through then keeps the nominal shape."""
    f = ident["friction"]
    vs = np.asarray(f["stribeck_speed_mm_s"], dtype=float)
    steady = f.get("steady_speeds_mm_s")
    seen = np.zeros(3, dtype=bool)
    if steady is not None:
        for i in range(3):
            speeds = [abs(float(x)) for x in (steady[i] if i < len(steady) else [])]
            seen[i] = bool(speeds) and min(speeds) <= STRIBECK_SEEN * vs[i]
    used = np.where(seen, vs, cfg.control.friction_stribeck_speed_mm_s)
    return float(min(100.0, max(1.0, np.mean(used))))


SPOOL_DAMPING = 0.7   # zeta of the MPYE spool (PLANT.md 1.3: zeta ~ 0.7)


def spool_delay_s(bandwidth_hz: float, damping: float = SPOOL_DAMPING) -> float:
    """Low-frequency equivalent dead time of a second-order lag (its phase -2 zeta w / w_n for w << w_n)."""
    return 2.0 * damping / (2.0 * math.pi * bandwidth_hz)


def line_delay_s(ident: dict | None, cfg) -> float | None:
    """The valve-to-chamber line delay (s) an identification measured, None if it did not: the largest
    axis's command-to-pressure dead time (identify's chambers step: DAC tick + spool + line + sensor lag,
    docs/identify.md) less the DAC tick, the spool's equivalent delay and the sensor lag (pneu.control.delay
    adds them back). The largest axis: the pressure loop's margin rule needs the longest delay."""
    d = np.asarray(((ident or {}).get("chambers") or {}).get("delay_s", []), dtype=float)
    if d.size == 0 or not np.isfinite(d).all() or d.max() <= 0.0:
        return None
    rest = cfg.control.period_s + spool_delay_s(cfg.valves.bandwidth_hz) + cfg.sensors.pressure_lag_s
    return float(min(0.02, max(0.0, d.max() - rest)))


BREAKAWAY_SPREAD = 1.3  # breakaway per direction and chamber pressure around one measured pull: +-30 % (PLANT.md 2.2)


def _safety_overrides(ident: dict, cfg) -> dict:
    """The rig quantities of the plausibility bounds (docs/security.md, "Rig quantities") from an
    identification: the largest measured pressure noise, the measured breakaway with its spread, the
    largest dead band plus null offset with three sigmas of each."""
    out = {}
    s = ident.get("sensors")
    if s and "pressure_noise_bar" in s:
        out["pressure_noise_bar"] = float(max(1e-4, np.max(s["pressure_noise_bar"])))
        rel = float(s.get("pressure_noise_rel_sigma", 0.0))
        out["pressure_noise_min_bar"] = float(max(1e-4, np.min(s["pressure_noise_bar"]) * max(0.0, 1.0 - 3.0 * rel)))
    b = ident.get("breakaway")
    if b:
        out["frozen_breakaway_n"] = [float(BREAKAWAY_SPREAD * abs(x)) for x in b["breakaway_n"]]
    v = ident.get("valves")
    if v:
        band = (np.asarray(v["dead_band"]) + 3.0 * np.asarray(v["dead_band_sigma"])
                + np.abs(v["null_offset"]) + 3.0 * np.asarray(v["null_offset_sigma"]))
        out["valve_null_band"] = float(min(0.5, np.max(band)))
        # the edges' flows within three fit residuals of the identified conductances, the least of them
        c = np.concatenate([v["sonic_conductance_pos_m3_per_s_pa"], v["sonic_conductance_neg_m3_per_s_pa"]])
        c_cfg = 0.5 * (np.mean(v["sonic_conductance_pos_m3_per_s_pa"]) + np.mean(v["sonic_conductance_neg_m3_per_s_pa"]))
        lo = np.min(c) / c_cfg * (1.0 - 3.0 * float(np.max(v["flow_fit_rms"])))
        out["valve_flow_gain_lo"] = float(min(1.0, max(0.05, lo)))
    return out


# What the controller takes from an identification, in groups that are trusted and verified together:
# valves = per-valve null offset and dead band; conductance = the valve model's C; chambers = the dead
# volumes; friction = the feed-forward's Coulomb, viscous, Stribeck speed and breakaway ratio.
GROUPS = ("valves", "conductance", "chambers", "friction")
# A value is trusted when its 1-sigma uncertainty is within the accuracy issue 16 asks of it (the
# tolerance its use in the controller was specified with): a value known worse than that is no better
# founded than the config's nominal, which PLANT.md's ranges already bound.
TRUST_REL = {"conductance": 0.10, "chambers": 0.20, "coulomb": 0.15, "viscous": 0.30}
NULL_SIGMA_MAX = 0.005   # half the 0.01 tolerance on the null offset (fraction of half range)


def _valve_trust(v) -> np.ndarray:
    """Per valve: its null offset and dead band are both known well enough to use."""
    band, sig = np.asarray(v["dead_band"], dtype=float), np.asarray(v["dead_band_sigma"], dtype=float)
    nsig = np.asarray(v["null_offset_sigma"], dtype=float)
    return (sig <= np.maximum(0.2 * band, HYSTERESIS_BAND)) & (nsig <= NULL_SIGMA_MAX)


def trust(ident: dict | None, cfg) -> dict:
    """group -> (trusted, reason in words) from the recorded uncertainties alone."""
    out = {}
    ident = ident or {}
    v = ident.get("valves")
    if not v:
        out["valves"] = out["conductance"] = (False, "not measured")
    else:
        ok = _valve_trust(v)
        out["valves"] = (bool(ok.any()), "per valve: " + ", ".join(
            f"{'ABC'[i]} {'used' if ok[i] else 'nominal'} (dead band {v['dead_band'][i]:.4f} +- {v['dead_band_sigma'][i]:.4f},"
            f" null {v['null_offset'][i]:+.4f} +- {v['null_offset_sigma'][i]:.4f})" for i in range(3)))
        rel = v.get("sonic_conductance_rel_sigma")
        if rel is None:
            out["conductance"] = (False, "no uncertainty recorded")
        else:
            worst = float(np.max(rel))
            out["conductance"] = (worst <= TRUST_REL["conductance"],
                                  f"relative sigma up to {100 * worst:.1f} % (trusted within {100 * TRUST_REL['conductance']:.0f} %)")
    ch = ident.get("chambers")
    if not ch:
        out["chambers"] = (False, "not measured")
    else:
        rels = []
        for side in ("a", "b"):
            m = float(np.mean(ch[f"dead_volume_{side}_cm3"]))
            s = float(np.sqrt(np.sum(np.square(ch[f"dead_volume_{side}_sigma_cm3"])))) / 3.0  # sigma of the mean
            rels.append(s / m if m > 0 else math.inf)
        worst = max(rels)
        out["chambers"] = (worst <= TRUST_REL["chambers"], f"mean dead volumes A {rels[0] * 100:.0f} %, B {rels[1] * 100:.0f} % "
                           f"relative sigma (trusted within {100 * TRUST_REL['chambers']:.0f} %)")
    f = ident.get("friction")
    if not f:
        out["friction"] = (False, "not measured")
    else:
        fc, fs = np.asarray(f["coulomb_n"], dtype=float), np.asarray(f["coulomb_sigma_n"], dtype=float)
        vi, vs = np.asarray(f["viscous_n_s_per_m"], dtype=float), np.asarray(f["viscous_sigma_n_s_per_m"], dtype=float)
        rc = float(np.sqrt(np.sum(fs ** 2)) / 3.0 / max(np.mean(fc), 1e-9))
        rv = float(np.sqrt(np.sum(vs ** 2)) / 3.0 / max(abs(np.mean(vi)), 1e-9))
        out["friction"] = (rc <= TRUST_REL["coulomb"] and rv <= TRUST_REL["viscous"],
                           f"mean Coulomb {100 * rc:.1f} %, viscous {100 * rv:.1f} % relative sigma (trusted within "
                           f"{100 * TRUST_REL['coulomb']:.0f} / {100 * TRUST_REL['viscous']:.0f} %)")
    return out


def decisions(ident: dict | None, cfg) -> dict:
    """group -> {"use": bool, "why": str}: a group is used when it is trusted (:func:`trust`) and, if the
    identification ran its verification (pneu.identify.verify), the verification kept it (the rig tracked
    its verification path no worse with it than without)."""
    tr = trust(ident, cfg)
    ver = (ident or {}).get("verification")
    out = {}
    for g in GROUPS:
        ok, why = tr[g]
        if ok and ver is not None and g not in ver["applied"]:
            ok, why = False, why + "; the verification path tracked worse with it: nominal kept"
        elif not ok and why != "not measured":
            why += ": nominal kept"
        out[g] = {"use": bool(ok), "why": why}
    return out


def summary(ident: dict | None, cfg) -> list[str]:
    """One line per group: used or nominal, and why (for status, the log and ``identify --show``)."""
    return [f"{g}: {'identified' if d['use'] else 'nominal'} ({d['why']})" for g, d in decisions(ident, cfg).items()]


def apply(cfg, ident: dict | None):
    """The configuration with the identified values in place (``cfg`` itself when ``ident`` is None)."""
    if not ident:
        return cfg
    return cfg.with_overrides(overrides(ident, cfg))


def dead_band(ident: dict | None, cfg) -> np.ndarray:
    """Per-valve dead band (fraction of half range) for the controller's dead-band skip: the overlap plus
    the spool's backlash where it was measured (a command leaving the centre opens the valve that far from
    the null: estimators.edge_fit)."""
    if not ident or "valves" not in ident or not _valves_used(ident, cfg):
        return np.full(3, cfg.control.valve_dead_band)
    v = ident["valves"]
    ok = _valve_trust(v)
    # the band less BAND_SIGMAS of its sigma: the skip jumps a command leaving the centre to the band's edge,
    # so a band over-estimated opens the valve by the excess at every zero crossing of the demanded flow
    # (a flow step the pressure loop then reverses: the hunting of docs/identify.md's knife edge, 0.0005-0.001
    # of band), while one under-estimated leaves a residual overlap the pressure loop's integrator crosses
    overlap = np.maximum(0.0, np.asarray(v["dead_band"], dtype=float)
                         - BAND_SIGMAS * np.asarray(v["dead_band_sigma"], dtype=float))
    band = overlap + np.asarray(v.get("valve_hysteresis", [0.0] * 3), dtype=float)
    return np.where(ok, band, cfg.control.valve_dead_band)


BAND_SIGMAS = 2.0  # one-sided 97.7 %: the band the controller skips is over-estimated on ~1 valve in 44


HYSTERESIS_BAND = 0.003  # spool hysteresis, fraction of half range (PLANT.md 1.3, 5: <= ~0.3 %)


def null_offset_v(ident: dict | None, cfg) -> np.ndarray:
    """Per-valve null offset in volts (the command that centres the spool is centre + this), 0 for a valve
    not trusted. A valve without a measurable overlap has its null only from where the flow crosses zero,
    which the closed-centre leak flow shifts (estimators.edge_fit): its null sigma says so, and the trust
    gate (NULL_SIGMA_MAX) keeps such a valve at 0."""
    if not ident or "valves" not in ident or not _valves_used(ident, cfg):
        return np.zeros(3)
    v = ident["valves"]
    half = 0.5 * (cfg.valves.max_v - cfg.valves.min_v)
    null = np.asarray(v["null_offset"], dtype=float)
    if "valve_hysteresis" in v:
        trusted = _valve_trust(v)
    else:  # a file of an earlier pneu (its fit put a valve without overlap's null anywhere on the leak's line)
        trusted = (np.asarray(v["dead_band"]) > HYSTERESIS_BAND + 2.0 * np.asarray(v["dead_band_sigma"])) & _valve_trust(v)
    # the null is a command fraction toward filling A (identify.programs.command_volts): volts by the wiring
    return np.where(trusted, null, 0.0) * half * valve_sign(cfg)


def _valves_used(ident, cfg) -> bool:
    ver = ident.get("verification")
    return ver is None or "valves" in ver["applied"]
