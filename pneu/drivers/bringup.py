"""Bring-up measurements of the facts no public source confirms (REGISTERS.md 3.3, 4.3, 1, 5.6; issue 19).

Each step measures one fact on the open cards (a :class:`pneu.drivers.pcihal.PciHal` after ``configure``)
and returns a :class:`FactResult`: what was measured, whether the card behaves as the drivers assume, and
what to do otherwise (docs/bring-up.md, "Facts to confirm"). ``pneuctl hw check`` runs them, asks the
operator where a step needs wiring or motion, and writes the results to the bring-up report.

All steps run with the air off. The valve channels stay at their centre code throughout: the loopback
steps drive only the spare AO channel (wired to a spare AI), and every strobe they write commits the
valve channels' latches, which hold the centre code the backend wrote.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

from pneu.drivers import pci1710 as ai_regs
from pneu.drivers import pci1720 as ao_regs

AS_ASSUMED, DIFFERS, NOT_RUN, INCONCLUSIVE = "as assumed", "differs", "not run", "inconclusive"

# An AO code read back through the AI: both 12-bit, 2.44 mV per code on 0-10 V; the cards' stated
# accuracies are a few LSB each, so readings within 0.1 V are "the same voltage" and the test levels
# below are >= 2 V apart, far outside that.
LOOPBACK_TOL_V = 0.1
# Moving an axis by hand to a gauge: about +-1 mm over 10 mm, so counts within 20 % of the expected
# number are "this scaling"; X4, X2 and X1 differ by factors of 2 and are not confused at that tolerance.
MOVE_TOL = 0.2


@dataclass
class FactResult:
    key: str
    fact: str
    reference: str           # where REGISTERS.md states it as unsure
    verdict: str             # AS_ASSUMED, DIFFERS, NOT_RUN or INCONCLUSIVE
    outcome: str             # one sentence: what the card did
    action: str = ""         # what to do about it (empty when as assumed)
    measured: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return asdict(self)

    def line(self) -> str:
        text = f"{self.key}: {self.verdict.upper()}: {self.outcome}"
        return text + (f" -> {self.action}" if self.action else "")


def _settle() -> None:
    time.sleep(1e-3)  # DAC settling is ~2 us (K20); 1 ms leaves room for the isolation and the AI input


def check_loopback_channels(valve_channels, pressure_channels, ao_channel: int, ai_channel: int) -> None:
    """ValueError unless the loopback uses a spare AO and a spare AI (1..15: the MUX step scans AI n-1..n)."""
    if ao_channel in valve_channels or not 0 <= ao_channel < ao_regs.N_CHANNELS:
        raise ValueError(f"--loopback-ao {ao_channel}: must be the spare AO channel (0..3, not a valve's "
                         f"{list(valve_channels)})")
    used = {c for pair in pressure_channels for c in pair}
    if ai_channel in used or not 1 <= ai_channel < ai_regs.N_CHANNELS:
        raise ValueError(f"--loopback-ai {ai_channel}: must be a spare AI channel 1..15, not a pressure "
                         f"channel {sorted(used)}")


class Loopback:
    """The spare AO channel wired to a spare AI channel, read back through the PCI-1710UL."""

    def __init__(self, hal, ao_channel: int, ai_channel: int):
        check_loopback_channels(hal.valve_channels, hal.pressure_channels, ao_channel, ai_channel)
        self.hal, self.ao_channel, self.ai_channel = hal, ao_channel, ai_channel
        self.ao, self.ai = hal.ao, hal.ai

    def code(self, volts: float, range_code: int = ao_regs.RANGE_0_10V) -> int:
        full = {ao_regs.RANGE_0_5V: 5.0, ao_regs.RANGE_0_10V: 10.0}[range_code]
        return min(max(round(volts * 4096 / full), 0), 4095)

    def volts(self) -> float:
        code = self.ai.read_channel(self.ai_channel)
        return 10.0 * code / 4096  # 0-10 V unipolar (REGISTERS.md 4.2)

    def setup(self) -> None:
        self.ai.stop()
        self.ai.set_range(self.ai_channel, ai_regs.RANGE_0_10V)
        # in synchronized mode with a strobe: the range is in effect whether or not it waits for one
        self.ao.set_sync_mode(True)
        self.ao.set_ranges(ao_regs.RANGE_0_10V, channels=(self.ao_channel,))
        self.ao.region.write8(ao_regs.SYNC_STROBE, 0)

    def restore(self) -> None:
        """Spare output to 0 V, synchronized mode as configured, valves centred, the backend's scan again."""
        hal = self.hal
        self.ao.set_sync_mode(False)
        self.ao.write_code(self.ao_channel, 0)
        self.ao.set_sync_mode(True)
        self.ao.centre(hal.cal.centre_code)
        self.ai.start_scan(hal.scan_first, hal.scan_last)


def _near(a: float, b: float) -> bool:
    return abs(a - b) <= LOOPBACK_TOL_V


def check_loopback_seen(lb: Loopback) -> FactResult | None:
    """Immediate mode, AO = 2 V: the AI must read it, or the wire is not where the check expects."""
    lb.ao.set_sync_mode(False)
    lb.ao.write_code(lb.ao_channel, lb.code(2.0))
    _settle()
    v = lb.volts()
    if _near(v, 2.0):
        return None
    return FactResult("loopback", f"AO{lb.ao_channel} wired to AI{lb.ai_channel}", "bring-up wiring", INCONCLUSIVE,
                      f"AI{lb.ai_channel} reads {v:.3f} V with AO{lb.ao_channel} at 2.000 V",
                      "check the wire (and the AO/AI numbers given to the check), then run it again",
                      {"ao_v": 2.0, "ai_v": round(v, 4)})


def _around_strobe(lb: Loopback) -> tuple[float, float]:
    """The loopback voltage read after settling, then again after a 0x09 strobe write."""
    _settle()
    before = lb.volts()
    lb.ao.region.write8(ao_regs.SYNC_STROBE, 0)
    _settle()
    return before, lb.volts()


# The three strobe facts: (fact, where REGISTERS.md states it as unsure, (before_v, after_v) as assumed,
# (before_v, after_v) that means it differs (None: any voltage), and each verdict's (outcome, action);
# outcomes are formatted with the voltages read before and after the strobe.
_STROBE_FACTS = {
    "sync_holds": (
        "PCI-1720U in synchronized mode (0x0F = 1) holds written data until the 0x09 strobe",
        "REGISTERS.md 3.3, 6.1", (2.0, 8.0), (8.0, None), {
            AS_ASSUMED: ("the output stayed at 2 V until the strobe, then went to 8 V", ""),
            DIFFERS: ("the output went to 8 V on the data write, before the strobe",
                      "the three valves then change one after another within a tick (a few us "
                      "apart): harmless for the control; note it in REGISTERS.md 3.3"),
            INCONCLUSIVE: ("read {before:.3f} V before and {after:.3f} V after the strobe (expected 2 or 8 V)",
                           "repeat; if it persists, do not run pneud: the valve card does not follow")}),
    "range_at_once": (
        "a range change in synchronized mode takes effect at once (not at the strobe)",
        "REGISTERS.md 3.3", (4.0, 4.0), (8.0, 4.0), {
            AS_ASSUMED: ("8 V became 4 V when the range was written, before the strobe", ""),
            DIFFERS: ("the range change waited for the strobe",
                      "none needed: centring writes range, codes, then the strobe, so the valves go "
                      "0 -> 5 V either way (pci1720.py); note it in REGISTERS.md 3.3"),
            INCONCLUSIVE: ("read {before:.3f} V before and {after:.3f} V after the strobe (expected 4 or 8 V)",
                           "repeat the check")}),
    "strobe_immediate": (
        "writing the 0x09 strobe in immediate mode leaves the outputs as they are",
        "REGISTERS.md 3.3 (K20 never writes it)", (6.0, 6.0), (6.0, None), {
            AS_ASSUMED: ("the output stayed at 6 V through the strobe", ""),
            DIFFERS: ("the strobe moved the output from 6 V to {after:.3f} V",
                      "do not run pneud: Pci1720.centre must not strobe in immediate mode (skip the "
                      "0x09 write when 0x0F reads 0); report it with this file"),
            INCONCLUSIVE: ("the immediate write read back {before:.3f} V (expected 6 V)", "repeat the check")}),
}


def _strobe_fact(key: str, lb: Loopback, measured: dict) -> FactResult:
    """Read the loopback around a strobe and judge fact ``key`` of _STROBE_FACTS: AS_ASSUMED when both
    readings match its assumed voltages, else DIFFERS when they match its other ones, else INCONCLUSIVE.
    ``measured`` gets the two readings."""
    before, after = _around_strobe(lb)
    fact, reference, assumed, differs, outcomes = _STROBE_FACTS[key]

    def matches(expected) -> bool:
        return all(v is None or _near(x, v) for x, v in zip((before, after), expected))

    verdict = AS_ASSUMED if matches(assumed) else DIFFERS if matches(differs) else INCONCLUSIVE
    outcome, action = outcomes[verdict]
    measured = dict(measured, before_strobe_v=round(before, 4), after_strobe_v=round(after, 4))
    return FactResult(key, fact, reference, verdict, outcome.format(before=before, after=after), action, measured)


def sync_strobe(lb: Loopback) -> list[FactResult]:
    """REGISTERS.md 3.3 / 6.1: does sync mode hold data until the strobe, does a range change wait for it,
    and what does the strobe do in immediate mode (PciHal's open writes it there)."""
    ao, ch = lb.ao, lb.ao_channel
    out = []
    # 1. sync mode: 2 V -> 8 V written, read before and after the strobe
    ao.set_sync_mode(False)
    ao.write_code(ch, lb.code(2.0))
    ao.set_sync_mode(True)
    ao.write_code(ch, lb.code(8.0))
    out.append(_strobe_fact("sync_holds", lb, {"old_v": 2.0, "new_v": 8.0}))
    # 2. range change in sync mode: 8 V on 0-10 V is 4 V on 0-5 V
    ao.set_ranges(ao_regs.RANGE_0_5V, channels=(ch,))
    out.append(_strobe_fact("range_at_once", lb, {"code_v_0_10": 8.0}))
    ao.set_ranges(ao_regs.RANGE_0_10V, channels=(ch,))
    ao.region.write8(ao_regs.SYNC_STROBE, 0)
    # 3. the strobe in immediate mode (PciHal.open centres in immediate mode and writes the strobe)
    ao.set_sync_mode(False)
    ao.write_code(ch, lb.code(6.0))
    out.append(_strobe_fact("strobe_immediate", lb, {"set_v": 6.0}))
    return out


def mux_advance(lb: Loopback, passes: int = 2) -> FactResult:
    """REGISTERS.md 4.3: a software-triggered scan start..stop (start != stop) walks the MUX one channel per
    trigger. Scan AI(n-1)..AI(n) with AI n on the loopback at a different voltage each pass."""
    ai, first, last = lb.ai, lb.ai_channel - 1, lb.ai_channel
    ai.set_range(first, ai_regs.RANGE_0_10V)
    ai.set_range(last, ai_regs.RANGE_0_10V)
    lb.ao.set_sync_mode(False)
    tags, values, set_v = [], [], []
    for k in range(passes):
        v = 2.5 + 5.0 * (k % 2)
        lb.ao.write_code(lb.ao_channel, lb.code(v))
        _settle()
        ai.start_scan(first, last)
        for _ in range(2):
            tag, code = ai.read_raw()
            tags.append(tag)
            values.append(round(10.0 * code / 4096, 4))
            set_v.append(v)
        ai.stop()
    expected = [first, last] * passes
    m = {"scan": [first, last], "tags": tags, "expected_tags": expected, "volts": values, "ao_v": set_v}
    fact = "a software-triggered scan with start != stop advances the MUX one channel per trigger"
    follows = all(_near(values[i], set_v[i]) for i in range(len(tags)) if tags[i] == last)
    if tags == expected and follows:
        return FactResult("mux_advance", fact, "REGISTERS.md 4.3", AS_ASSUMED,
                          f"tags {tags}; AI{last} followed AO{lb.ao_channel} ({set_v[1]:g} / {set_v[3]:g} V)",
                          measured=m)
    if all(t == first for t in tags):
        return FactResult("mux_advance", fact, "REGISTERS.md 4.3", DIFFERS,
                          f"every sample came from AI{first} (tags {tags}): the MUX does not advance",
                          "run pneud with `--hal-opt ai_mux_per_channel=true` (one MUX write per channel); "
                          "the tag check would otherwise stop every tick", m)
    return FactResult("mux_advance", fact, "REGISTERS.md 4.3", INCONCLUSIVE,
                      f"tags {tags} (expected {expected}), volts {values}",
                      "repeat; if it persists use `--hal-opt ai_mux_per_channel=true` and report it", m)


def subsystem_id(sysfs_root="/sys", emulated: bool = False) -> FactResult:
    """REGISTERS.md 1 / 6.3: the PCI-1710UL reports subsystem 1000:D101 (only Advantech's driver lists it)."""
    fact = "the PCI-1710UL reports subsystem ID 1000:d101"
    if emulated:
        return FactResult("subsystem_id", fact, "REGISTERS.md 1, 6.3", NOT_RUN,
                          "emulated cards have no PCI IDs", "run the check on the rig PC")
    from pneu.drivers import discovery as dsc
    found = [d for d in dsc.list_devices(sysfs_root) if (d.vendor, d.device) == (dsc.ADVANTECH, 0x1710)]
    m = {"devices": [{"address": d.address, "subsystem": f"{d.subsystem_vendor:04x}:{d.subsystem_device:04x}",
                      "variant": d.variant()} for d in found]}
    if any((d.subsystem_vendor, d.subsystem_device) == (0x1000, 0xD101) for d in found):
        return FactResult("subsystem_id", fact, "REGISTERS.md 1, 6.3", AS_ASSUMED,
                          "found " + ", ".join(f"{x['address']} {x['subsystem']}" for x in m["devices"]), measured=m)
    if found:
        return FactResult("subsystem_id", fact, "REGISTERS.md 1, 6.3", DIFFERS,
                          "13fe:1710 found with subsystem " + ", ".join(x["subsystem"] for x in m["devices"]),
                          "if the board's label says PCI-1710UL, record this subsystem ID in REGISTERS.md 1 and "
                          "in discovery.py's family table (an HG subsystem means a different gain table: "
                          "do not use it)", m)
    return FactResult("subsystem_id", fact, "REGISTERS.md 1, 6.3", INCONCLUSIVE, "no 13fe:1710 device found",
                      "seat the card and run `pneuctl hw probe`", m)


def classify_motion(down_counts: int, up_counts: int, expected: int) -> tuple[str, str, str]:
    """(verdict, outcome, action) of an axis moved down by hand a known distance and back up.

    ``down_counts``/``up_counts`` are raw count changes with the configured sign applied (so + = the way
    the configuration says counts grow when moving down); ``expected`` = distance / resolution."""
    r1, r2 = down_counts / expected, up_counts / expected

    def near(r, target):
        return abs(r - target) <= MOVE_TOL * abs(target)

    if abs(r1) < 0.05 and abs(r2) < 0.05:
        return (DIFFERS, "no counts: A does not reach the counter, or the counter is not armed",
                "check the A wiring (SOURCE pin, REGISTERS.md 5.5); if wired right, the source select is "
                "wrong (REGISTERS.md 5.6): report it with this file")
    if r1 * r2 > 0:
        return (DIFFERS, "the count moved the same way down and up: B does not set the count direction",
                "check the B wiring (UP_DOWN pin); if wired right, the second-gate value that routes B is "
                "wrong (REGISTERS.md 5.4, 5.6 step 9): report it with this file")
    for factor, name in ((1.0, "X4"), (0.5, "X2"), (0.25, "X1")):
        if near(abs(r1), factor) and near(abs(r2), factor):
            if name != "X4":
                return (DIFFERS, f"{name} scaling: {abs(r1):.2f} of the expected counts",
                        "X4 is not in effect (counting mode 0x2003 with alternate sync, REGISTERS.md 5.6 "
                        "step 7): report it with this file; do not change encoder_resolution_um to hide it")
            if r1 > 0:
                return (AS_ASSUMED, "X4, counting direction as configured", "")
            return (DIFFERS, "X4, but counting the other way", "flip sensors.encoder_counts_increase_downward "
                    "in rig.yaml (or swap A and B at the connector)")
    return (INCONCLUSIVE, f"down {r1:+.2f}, up {r2:+.2f} of the expected counts",
            "repeat the move against a gauge block or a dial indicator")


def encoder_motion(axis: int, down_counts: int, up_counts: int, distance_mm: float, cal) -> FactResult:
    expected = round(distance_mm / cal.mm_per_count)
    signed_down, signed_up = cal.count_sign * down_counts, cal.count_sign * up_counts
    verdict, outcome, action = classify_motion(signed_down, signed_up, expected)
    name = "ABC"[axis]
    return FactResult(f"encoder_{name}", f"encoder {name}: X4 counting with A on SOURCE and B routed to up/down",
                      "REGISTERS.md 5.5, 5.6, 6.4", verdict, outcome, action,
                      {"distance_mm": distance_mm, "expected_counts": expected,
                       "down_counts": down_counts, "up_counts": up_counts,
                       "counts_increase_downward": cal.count_sign > 0})
