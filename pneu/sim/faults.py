"""Fault injection for the simulated rig (issue 8 item 1). Each fault starts at plant time ``at_s``.

=====================  ===========================================================  ====================
name                   effect                                                       parameters
=====================  ===========================================================  ====================
encoder_frozen         the axis's 32-bit counter stops changing                      axis
encoder_jump           the counter jumps by ``counts`` and stays offset              axis, counts
pressure_stuck         the sensor's ADC code freezes at its value at onset           axis, chamber
pressure_open          open circuit: the sensor reads 0 V (ADC code 0)               axis, chamber
pressure_out_of_range  the sensor drives > full scale; the ADC clips to code 4095    axis, chamber
valve_stuck_open       the spool sticks at ``spool`` (default +1, fully open) and     axis, spool
                       ignores commands and safe()
supply_lost            the regulator output drops to ambient (hose off / supply     -
                       valve closed); the line empties through the valves
tick_stall             one tick takes ``duration_s`` (5-50 ms): realtime -> read()   duration_s
                       sleeps that long; virtual -> that write() is not applied and
                       the plant advances ``duration_s`` with the old command
=====================  ===========================================================  ====================

axis is 0/1/2 (A/B/C), chamber 0 = P1 (upper, A) / 1 = P2 (lower, B).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from pneu.errors import UserError

FAULTS = {
    "encoder_frozen": {"axis": 0},
    "encoder_jump": {"axis": 0, "counts": 5000},
    "pressure_stuck": {"axis": 0, "chamber": 0},
    "pressure_open": {"axis": 0, "chamber": 0},
    "pressure_out_of_range": {"axis": 0, "chamber": 0},
    "valve_stuck_open": {"axis": 0, "spool": 1.0},
    "supply_lost": {},
    "tick_stall": {"duration_s": 0.02},
}


class FaultError(UserError):
    """A fault specification that names an unknown fault or parameter."""


@dataclass
class Fault:
    name: str
    at_s: float
    params: dict = field(default_factory=dict)
    active: bool = False
    done: bool = False          # one-shot faults (tick_stall) after they fired
    latched: object = None      # value captured at onset (frozen counter, stuck code)


def make_fault(name: str, at_s: float = 0.0, **params) -> Fault:
    if name not in FAULTS:
        raise FaultError(f"unknown sim fault {name!r}: use one of {', '.join(sorted(FAULTS))}")
    defaults = FAULTS[name]
    unknown = set(params) - set(defaults)
    if unknown:
        raise FaultError(f"sim fault {name}: unknown parameter(s) {', '.join(sorted(unknown))}; "
                         f"allowed: {', '.join(defaults) or 'none'}")
    merged = dict(defaults)
    merged.update(params)
    if "axis" in merged and merged["axis"] not in (0, 1, 2):
        raise FaultError(f"sim fault {name}: axis must be 0, 1 or 2, got {merged['axis']!r}")
    if "chamber" in merged and merged["chamber"] not in (0, 1):
        raise FaultError(f"sim fault {name}: chamber must be 0 (P1) or 1 (P2), got {merged['chamber']!r}")
    if name == "tick_stall" and not 0.0 < float(merged["duration_s"]) <= 1.0:
        raise FaultError(f"sim fault tick_stall: duration_s must be in (0, 1] s, got {merged['duration_s']!r}")
    return Fault(name, float(at_s), merged)


def parse(spec) -> Fault:
    """A fault from a name, a ``Fault``, or a mapping ``{"name": ..., "at_s": ..., **params}``."""
    if isinstance(spec, Fault):
        return spec
    if isinstance(spec, str):
        return make_fault(spec)
    if isinstance(spec, dict):
        d = dict(spec)
        name = d.pop("name", None)
        if name is None:
            raise FaultError(f"sim fault {spec!r}: missing 'name'")
        return make_fault(name, d.pop("at_s", 0.0), **d)
    raise FaultError(f"sim fault {spec!r}: expected a name or a mapping")


def parse_cli(word: str) -> Fault:
    """A fault from one command-line word: ``name[@at_s][:key=value,...]``, e.g.
    ``encoder_jump@0.5:axis=1,counts=-7000`` or ``supply_lost@2``."""
    head, _, tail = word.partition(":")
    name, _, at = head.partition("@")
    try:
        at_s = float(at) if at else 0.0
    except ValueError:
        raise FaultError(f"sim fault {word!r}: onset {at!r} is not a number of seconds") from None
    params = {}
    for item in filter(None, tail.split(",")):
        key, eq, value = item.partition("=")
        if not eq:
            raise FaultError(f"sim fault {word!r}: expected key=value, got {item!r}")
        try:
            params[key.strip()] = int(value) if value.strip().lstrip("+-").isdigit() else float(value)
        except ValueError:
            raise FaultError(f"sim fault {word!r}: {key}={value!r} is not a number") from None
    return make_fault(name.strip(), at_s, **params)
