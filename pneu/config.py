"""The rig configuration: `config/rig.yaml`, loaded once and validated strictly.

An unknown key, a missing key, a wrong type or a physically impossible value stops loading with a
:class:`pneu.errors.ConfigError` that names the file and the dotted key (Klipper's configfile habit).
Consumers read what they need in their constructor and keep plain numbers, never the config object.
"""

from __future__ import annotations

import difflib
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import yaml

from pneu.errors import ConfigError

_REPO_CONFIG = Path(__file__).resolve().parents[1] / "config" / "rig.yaml"
_PCI_ADDRESS = re.compile(r"^[0-9a-fA-F]{4}:[0-9a-fA-F]{2}:[0-9a-fA-F]{2}\.[0-7]$")


@dataclass(frozen=True)
class Field:
    """One leaf of the schema: its type and the range a physical value may take."""

    kind: type | tuple
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False  # lo excluded (strictly greater)
    length: int | None = None  # for lists
    item: "Field | None" = None  # for lists
    check: Callable[[Any], str | None] | None = None  # extra check: returns a reason or None
    auto: bool = False  # the string "auto" is allowed too: the value is derived from the rig's quantities


def _num(lo=None, hi=None, lo_open=False):
    return Field(float, lo, hi, lo_open)


def _pos():
    return Field(float, 0.0, None, True)


def _pos_or_auto():
    return Field(float, 0.0, None, True, auto=True)


def _int(lo=None, hi=None):
    return Field(int, lo, hi)


def _list(item: Field, length: int):
    return Field(list, length=length, item=item)


def _address(value: Any) -> str | None:
    if value == "auto" or _PCI_ADDRESS.match(str(value)):
        return None
    return f"expected 'auto' or a PCI address like 0000:05:01.0, got {value!r}"


def _endpoint(value: Any) -> str | None:
    if value == "auto" or re.match(r"^(ipc|tcp)://.+", str(value)):
        return None
    return f"expected 'auto', ipc://PATH or tcp://HOST:PORT, got {value!r}"


def _chamber(value: Any) -> str | None:
    return None if value in ("a", "b") else f"expected 'a' or 'b', got {value!r}"


SCHEMA: dict[str, dict[str, Field]] = {
    "rig": {"name": Field(str)},
    "geometry": {
        "base_radius_mm": _pos(),
        "platform_radius_mm": _num(0.0),
        "rod_length_mm": _pos(),
        "guide_angle_deg": _num(0.0, 90.0, lo_open=True),
        "platform_offset_deg": _num(-180.0, 180.0),
        "azimuths_deg": _list(_num(-360.0, 360.0), 3),
        "min_rod_guide_cos": _num(0.0, 1.0, lo_open=True),
        "min_rod_frame_det": _num(0.0, 1.0, lo_open=True),
    },
    "cylinders": {
        "bore_mm": _pos(),
        "stroke_mm": _pos(),
        "stroke_origin_mm": _num(),
        "dead_volume_a_cm3": _pos(),
        "dead_volume_b_cm3": _pos(),
    },
    "pneumatics": {
        "supply_bar_abs": _pos(),
        "ambient_bar_abs": _pos(),
        "air_temperature_k": _pos(),
        "heat_ratio": _num(1.0, 1.67),
        "gas_constant_j_per_kg_k": _pos(),
    },
    "valves": {
        "min_v": _num(),
        "max_v": _num(),
        "centre_v": _num(),
        "sonic_conductance_m3_per_s_pa": _pos(),
        "critical_pressure_ratio": _num(0.0, 0.999),
        "bandwidth_hz": _pos(),
        "line_delay_min_s": _num(0.0, 0.02),
        "line_delay_max_s": _num(0.0, 0.02),
        "positive_v_fills_chamber": Field(str, check=_chamber),
    },
    "sensors": {
        "pressure_full_scale_bar": _pos(),
        "pressure_full_scale_v": _pos(),
        "encoder_resolution_um": _pos(),
        "pressure_lag_s": _num(0.0, 0.02),
        "encoder_counts_increase_downward": Field(bool),
    },
    "daq": {
        "ao_card": Field(str),
        "valve_channels": _list(_int(0, 3), 3),
        "ai_card": Field(str),
        "pressure_channels": _list(_list(_int(0, 15), 2), 3),
        "extruder_do_bit": _int(0, 15),
        "counter_card": Field(str),
        "encoder_counters": _list(_int(0, 3), 3),
        "pci1720_address": Field(str, check=_address),
        "pci1710_address": Field(str, check=_address),
        "pci6601_address": Field(str, check=_address),
    },
    "masses": {
        "moving_mass_kg": _pos(),
        "platform_mass_kg": _pos(),
        "rod_pair_mass_kg": _num(0.0),
        "gravity_m_per_s2": _num(0.0),
    },
    "bed": {"z_mm": _num(), "centre_x_mm": _num(), "centre_y_mm": _num()},
    "control": {
        "period_s": _num(1e-5, 0.1),
        "inner_kp_v_per_bar": _num(0.0),
        "inner_ki_v_per_bar_s": _num(0.0),
        "inner_kb_per_s": _num(0.0),
        "outer_kp_per_s2": _num(0.0),
        "outer_kd_per_s": _num(0.0),
        "outer_ki_per_s3": _num(0.0),
        "outer_integral_limit_mm_s2": _num(0.0),
        "derivative_filter_hz": _pos(),
        "best_derivative_filter_hz": _pos(),
        "pressure_loop_hz": _pos(),
        "pressure_loop_margin_deg": _num(0.0, 89.0),
        "pressure_loop_ki_per_s2": _num(0.0),
        "valve_dead_band": _num(0.0, 0.5),
        "friction_coulomb_n": _num(0.0),
        "friction_coulomb_per_bar_n": _num(0.0),
        "friction_breakaway_ratio": _num(1.0),
        "friction_stribeck_speed_mm_s": _pos(),
        "friction_viscous_n_s_per_m": _num(0.0),
        "friction_lead_s": _num(0.0, 0.2),
        "friction_adapt_gain_per_mm_s": _num(0.0),
        "friction_adapt_lambda_per_s": _pos(),
        "hold_s": _num(0.0),
        "settle_window_s": _num(0.0),
        "prime_loops": _int(0, 10),
        "prime_radius_mm": _pos(),
        "prime_speed_mm_s": _pos(),
        "prime_lift_mm": _num(0.0),
    },
    "limits": {
        "soft_min_y_mm": _num(0.0),
        "soft_max_y_mm": _pos(),
        "max_speed_mm_s": _pos(),
        "max_accel_mm_s2": _pos(),
        "max_jerk_mm_s3": _pos(),
        "max_joint_speed_mm_s": _pos(),
        "max_joint_accel_mm_s2": _pos(),
        "corner_tolerance_mm": _pos(),
        "print_speed_mm_s": _pos(),
        "travel_speed_mm_s": _pos(),
        "following_error_min_mm": _pos_or_auto(),
        "following_error_per_mm_s": _num(0.0),
        "max_job_points": _int(1),
    },
    "daemon": {  # the pneud process: transport, access, scheduling and its watchdog
        "command_endpoint": Field(str, check=_endpoint),
        "telemetry_endpoint": Field(str, check=_endpoint),
        "runtime_dir": Field(str),
        "state_dir": Field(str),
        "keys_dir": Field(str),
        "max_message_bytes": _int(1024),
        "status_rate_hz": _num(1.0, 200.0),
        "telemetry_ring_s": _num(1.0, 600.0),
        "rt_fifo": Field(bool),
        "rt_priority": _int(1, 99),
        "rt_cpu": _int(-1, 1023),
        "spin_s": _num(0.0, 0.01),
        "late_threshold_s": _pos(),
        "watchdog_late_ticks": _int(1),
        "watchdog_max_gap_s": _pos(),
    },
    "homing": {  # pneu.rt.homing, and the park pose after it
        "speed_mm_s": _pos(),
        "max_valve_offset_v": _pos(),
        "kp_v_per_mm": _pos(),
        "lead_mm": _pos(),
        "stall_window_s": _pos(),
        "stall_mm": _pos(),
        "stroke_tolerance_mm": _pos(),
        "park_height_mm": _num(0.0),
    },
    "motion": {  # the loop's own moves and its path-rate ramps (pneu.rt.loop)
        "move_speed_mm_s": _pos(),
        "pause_ramp_s": _pos(),
    },
    "safety": {  # the per-tick checks: pneu.rt.safety (every state) and pneu.rt.plausibility (a job's path)
        "encoder_jump_mm": _pos(),
        "pressure_min_bar": _num(),
        "pressure_max_bar": _pos(),
        "pressure_open_bar": _num(0.0),
        "pressure_stuck_ticks": _int(2),
        "pressure_stuck_short_ticks": _int(2),
        "pressure_stuck_gap_bar": _pos(),
        "pressure_stuck_sibling_ticks": _int(2),
        "pressure_stuck_sibling_bar": _pos(),
        # rig quantities the plausibility bounds are built from (docs/security.md, "Fault checks from physics")
        "pressure_noise_bar": _pos(),
        "pressure_noise_min_bar": _pos(),
        "pressure_offset_bar": _num(0.0, 1.0),
        "pressure_gain_error": _num(0.0, 0.2),
        "noise_k": _num(1.0, 20.0),
        "valve_null_band": _num(0.0, 0.5),
        "valve_flow_gain_lo": _num(0.05, 1.0),
        "frozen_breakaway_n": _list(_num(0.0, 1000.0), 3),
        "frozen_gravity_n": _num(0.0, 500.0),
        "frozen_coupling_n": _num(0.0, 500.0),
        "frozen_window_ticks": _int(1, 20),
        "model_window_ticks": _int(1, 8),
        "supply_model_ticks": _int(1),
        "supply_common_ticks": _int(1),
        "supply_fall_bar": _pos(),
        "supply_drop_bar": _pos(),
        "supply_drop_ticks": _int(1),
        "valve_check_ticks": _int(1),
        "valve_saturated_v": _pos(),
    },
}


# Keys of the ``daemon`` section that live elsewhere now: one line naming the new place, not "unknown key"
MOVED_FROM_DAEMON = {
    "homing_speed_mm_s": "homing.speed_mm_s",
    "homing_max_valve_offset_v": "homing.max_valve_offset_v",
    "homing_kp_v_per_mm": "homing.kp_v_per_mm",
    "homing_lead_mm": "homing.lead_mm",
    "homing_stall_window_s": "homing.stall_window_s",
    "homing_stall_mm": "homing.stall_mm",
    "homing_stroke_tolerance_mm": "homing.stroke_tolerance_mm",
    "park_height_mm": "homing.park_height_mm",
    "move_speed_mm_s": "motion.move_speed_mm_s",
    "pause_ramp_s": "motion.pause_ramp_s",
    "encoder_jump_mm": "safety.encoder_jump_mm",
    "pressure_min_bar": "safety.pressure_min_bar",
    "pressure_max_bar": "safety.pressure_max_bar",
    "pressure_open_bar": "safety.pressure_open_bar",
    "pressure_stuck_ticks": "safety.pressure_stuck_ticks",
    "pressure_stuck_short_ticks": "safety.pressure_stuck_short_ticks",
    "pressure_stuck_gap_bar": "safety.pressure_stuck_gap_bar",
    "pressure_stuck_sibling_ticks": "safety.pressure_stuck_sibling_ticks",
    "pressure_stuck_sibling_bar": "safety.pressure_stuck_sibling_bar",
    "model_window_ticks": "safety.model_window_ticks",
    "supply_model_ticks": "safety.supply_model_ticks",
    "supply_common_ticks": "safety.supply_common_ticks",
    "supply_fall_bar": "safety.supply_fall_bar",
    "supply_drop_bar": "safety.supply_drop_bar",
    "supply_drop_ticks": "safety.supply_drop_ticks",
    "valve_check_ticks": "safety.valve_check_ticks",
    "valve_saturated_v": "safety.valve_saturated_v",
}
_UNUSED_OPTION = "the controller options observer, eso and sliding_mode were measured and not kept (docs/control.md)"
_FROZEN_RULES = ("a piston held by static friction looks the same (docs/security.md, \"Frozen encoder\"): the frozen "
                 "encoder is the force and mass balance, safety.frozen_breakaway_n and safety.pressure_noise_bar ...")
_NOISE_RULES = ("the chamber-model envelope's thresholds follow from safety.pressure_noise_bar and safety.noise_k "
                "(docs/security.md, \"Valve stuck, supply lost\")")
REMOVED_KEYS = {
    **{(section, key): _NOISE_RULES for section in ("daemon", "safety")
       for key in ("model_residual_bar", "supply_common_bar")},
    **{(section, key): _FROZEN_RULES for section in ("daemon", "safety")
       for key in ("frozen_ref_travel_mm", "frozen_moving_mm_s", "frozen_moving_ticks", "frozen_open_v",
                   "frozen_open_ticks", "frozen_valve_offset_v", "frozen_time_s")},
    **{(section, "model_delay_max_ticks"): ("the envelope's look-back follows from the loop delay: "
                                            "valves.line_delay_max_s, valves.bandwidth_hz, sensors.pressure_lag_s "
                                            "(docs/security-derivations.md, \"Valve stuck open\")")
       for section in ("daemon", "safety")},
    **{(section, "frozen_delay_ticks"): ("the frozen encoder's mass balance looks back over the commands that can "
                                         "still act, as the envelope does: valves.line_delay_max_s, valves.bandwidth_hz, "
                                         "sensors.pressure_lag_s (docs/security-derivations.md, \"Frozen encoder\")")
       for section in ("daemon", "safety")},
    **{(section, "valve_against_mm"): ("the saturated-command backstop is the pressure force along the push "
                                       "(docs/security-derivations.md, \"Valve stuck\"): safety.valve_check_ticks")
       for section in ("daemon", "safety")},
    ("control", "observer_hz"): _UNUSED_OPTION,
    ("control", "sliding_force_n"): _UNUSED_OPTION,
    ("control", "sliding_lambda_per_s"): _UNUSED_OPTION,
    ("control", "sliding_layer_mm"): _UNUSED_OPTION,
}


class Section:
    """Read-only attribute view of one validated mapping."""

    def __init__(self, name: str, values: dict[str, Any]):
        object.__setattr__(self, "_name", name)
        object.__setattr__(self, "_values", dict(values))

    def __getattr__(self, key: str) -> Any:
        try:
            return self._values[key]
        except KeyError:
            raise AttributeError(f"config section {self._name!r} has no key {key!r}") from None

    def __setattr__(self, key, value):
        raise AttributeError("configuration is read-only")

    def as_dict(self) -> dict[str, Any]:
        return dict(self._values)


class RigConfig:
    """The whole validated configuration: ``cfg.geometry.rod_length_mm`` and so on."""

    def __init__(self, data: dict[str, dict[str, Any]], path: str):
        self.path = path
        self._data = data
        for name, values in data.items():
            setattr(self, name, Section(name, values))

    def as_dict(self) -> dict[str, dict[str, Any]]:
        return {k: dict(v) for k, v in self._data.items()}

    def with_overrides(self, overrides: dict[str, dict[str, Any]]) -> "RigConfig":
        """A new, re-validated configuration with some keys replaced (for tests and tools)."""
        data = self.as_dict()
        for section, values in overrides.items():
            data.setdefault(section, {}).update(values)
        return validate(data, self.path + " (with overrides)")


def _suggest(key: str, choices) -> str:
    close = difflib.get_close_matches(key, list(choices), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _check_value(value: Any, spec: Field, where: str) -> Any:
    if spec.auto and value == "auto":
        return value
    if spec.kind is list:
        if not isinstance(value, list):
            raise ConfigError(f"{where}: expected a list of {spec.length}, got {type(value).__name__} {value!r}")
        if len(value) != spec.length:
            raise ConfigError(f"{where}: expected {spec.length} items, got {len(value)}")
        return [_check_value(v, spec.item, f"{where}[{i}]") for i, v in enumerate(value)]
    if spec.kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            wanted = "a number or 'auto'" if spec.auto else "a number"
            raise ConfigError(f"{where}: expected {wanted}, got {type(value).__name__} {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"{where}: must be finite, got {value!r}")
    elif spec.kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {type(value).__name__} {value!r}")
    elif spec.kind is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
    elif spec.kind is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {type(value).__name__} {value!r}")
    if spec.lo is not None and (value < spec.lo or (spec.lo_open and value == spec.lo)):
        rel = ">" if spec.lo_open else ">="
        raise ConfigError(f"{where}: must be {rel} {spec.lo:g}, got {value!r}")
    if spec.hi is not None and value > spec.hi:
        raise ConfigError(f"{where}: must be <= {spec.hi:g}, got {value!r}")
    if spec.check is not None:
        reason = spec.check(value)
        if reason:
            raise ConfigError(f"{where}: {reason}")
    return value


def _cross_checks(d: dict[str, dict[str, Any]], path: str) -> None:
    """Relations between keys that make a rig physically impossible."""

    def fail(key: str, reason: str):
        raise ConfigError(f"{path}: {key}: {reason}")

    cyl, lim, val, pn = d["cylinders"], d["limits"], d["valves"], d["pneumatics"]
    # The stroke origin is the value of d_i at y_i = 0; the guide's reference point A_i (d = 0) must
    # lie on the stroke, otherwise the thesis's d_i convention (Eq. 4.2) is outside the hardware.
    if not (-cyl["stroke_mm"] <= cyl["stroke_origin_mm"] <= 0.0):
        fail("cylinders.stroke_origin_mm",
             f"must lie on the stroke, in [-{cyl['stroke_mm']:g}, 0] mm, got {cyl['stroke_origin_mm']:g}")
    if lim["soft_max_y_mm"] > cyl["stroke_mm"]:
        fail("limits.soft_max_y_mm", f"exceeds the {cyl['stroke_mm']:g} mm stroke")
    if lim["soft_min_y_mm"] >= lim["soft_max_y_mm"]:
        fail("limits.soft_min_y_mm", "must be below limits.soft_max_y_mm")
    if not (val["min_v"] < val["centre_v"] < val["max_v"]):
        fail("valves.centre_v", "must lie strictly between valves.min_v and valves.max_v")
    if val["line_delay_min_s"] > val["line_delay_max_s"]:
        fail("valves.line_delay_min_s", "must not exceed valves.line_delay_max_s")
    if pn["supply_bar_abs"] <= pn["ambient_bar_abs"]:
        fail("pneumatics.supply_bar_abs", "must exceed pneumatics.ambient_bar_abs")
    g = d["geometry"]
    if g["platform_radius_mm"] >= g["base_radius_mm"]:
        fail("geometry.platform_radius_mm", "must be smaller than geometry.base_radius_mm")
    az = d["geometry"]["azimuths_deg"]
    if len({round(a % 360.0, 9) for a in az}) != 3:
        fail("geometry.azimuths_deg", "the three limbs need distinct azimuths")
    used = [c for pair in d["daq"]["pressure_channels"] for c in pair]
    if len(set(used)) != len(used):
        fail("daq.pressure_channels", "a channel is used twice")
    for key in ("valve_channels", "encoder_counters"):
        if len(set(d["daq"][key])) != 3:
            fail(f"daq.{key}", "a channel is used twice")
    if lim["travel_speed_mm_s"] > lim["max_speed_mm_s"] or lim["print_speed_mm_s"] > lim["max_speed_mm_s"]:
        fail("limits.max_speed_mm_s", "print and travel speeds must not exceed it")


def validate(data: Any, path: str) -> RigConfig:
    """Validate a parsed YAML document against :data:`SCHEMA`."""
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of sections at the top level")
    old = data.get("daemon")
    for key in old if isinstance(old, dict) else ():
        if key in MOVED_FROM_DAEMON:
            raise ConfigError(f"{path}: daemon.{key}: moved to {MOVED_FROM_DAEMON[key]}")
    for section, key in REMOVED_KEYS:
        if isinstance(data.get(section), dict) and key in data[section]:
            raise ConfigError(f"{path}: {section}.{key}: removed ({REMOVED_KEYS[section, key]})")
    for section in data:
        if section not in SCHEMA:
            raise ConfigError(f"{path}: {section}: unknown section{_suggest(str(section), SCHEMA)}")
    out: dict[str, dict[str, Any]] = {}
    for section, fields in SCHEMA.items():
        if section not in data:
            raise ConfigError(f"{path}: {section}: missing section")
        values = data[section]
        if not isinstance(values, dict):
            raise ConfigError(f"{path}: {section}: expected a mapping, got {type(values).__name__}")
        for key in values:
            if key not in fields:
                raise ConfigError(f"{path}: {section}.{key}: unknown key{_suggest(str(key), fields)}")
        checked = {}
        for key, spec in fields.items():
            if key not in values or values[key] is None:
                raise ConfigError(f"{path}: {section}.{key}: missing value")
            checked[key] = _check_value(values[key], spec, f"{path}: {section}.{key}")
        out[section] = checked
    _cross_checks(out, path)
    return RigConfig(out, path)


def default_path() -> Path:
    """$PNEU_CONFIG, else /etc/pneu/rig.yaml, else the repository's config/rig.yaml."""
    env = os.environ.get("PNEU_CONFIG")
    if env:
        return Path(env)
    etc = Path("/etc/pneu/rig.yaml")
    if etc.exists():
        return etc
    return _REPO_CONFIG


def read_yaml(p: Path, what: str):
    """A YAML file's data, or a one-line ConfigError naming the file (and the line): ``what`` names the
    file's role in the not-found message ("configuration", "identification")."""
    try:
        text = p.read_text()
    except FileNotFoundError:
        raise ConfigError(f"{p}: {what} file not found") from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{p}: not a text YAML file (byte {exc.start} is not UTF-8)") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{p}:{where}: not valid YAML: {getattr(exc, 'problem', exc)}") from None
    return data


def load(path: str | os.PathLike | None = None) -> RigConfig:
    """Load and validate a rig configuration file (the default one when ``path`` is None)."""
    p = Path(path) if path is not None else default_path()
    return validate(read_yaml(p, "configuration"), str(p))


_DEFAULT: RigConfig | None = None


def default() -> RigConfig:
    """The default configuration, loaded once per process."""
    global _DEFAULT
    if _DEFAULT is None:
        _DEFAULT = load()
    return _DEFAULT


def valve_sign(cfg) -> float:
    """+1 when a valve command above centre fills chamber A (``valves.positive_v_fills_chamber: a``), -1
    when it fills B: the one place that maps the wiring to the sign the controller, the fallback loop,
    homing, the plausibility envelope and the simulated rig use (PLANT.md 1.3)."""
    return 1.0 if cfg.valves.positive_v_fills_chamber == "a" else -1.0


def piston_area_m2(cfg) -> float:
    """The cylinders' piston area (m^2) from ``cylinders.bore_mm``: the one place the controller's model,
    the plausibility checks, the identification and its program player take it from."""
    return math.pi * (cfg.cylinders.bore_mm * 1e-3) ** 2 / 4.0
