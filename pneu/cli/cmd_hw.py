"""`pneuctl hw probe` and `pneuctl hw check`: bring-up of the PCI cards (docs/bring-up.md).

probe  lists the rig's cards found in sysfs (IDs, variant, BARs, resource-file permissions, bound kernel
       driver) or says why none was found; it only reads sysfs and always exits 0.
check  opens the PCI backend (each card enabled and verified, valves centred first), reads every channel
       with the air off and judges the readings; then measures, step by step and with the operator's
       confirmation where a step needs a wire or a hand on an axis, each register fact no source confirms
       (:mod:`pneu.drivers.bringup`; docs/bring-up.md "Facts to confirm"), and writes the results to the
       bring-up report (JSON); then, only after the operator types PULSE (or with --yes), drives each valve
       briefly off centre and checks that the matching encoder and chamber pressures respond. Whatever
       happens, the backend is closed on the way out, which centres the valves and switches the extruder off.
       ``--answers FILE`` answers the confirmations from a JSON object instead of the keyboard (tests).
"""

from __future__ import annotations

import json
import os
import sys
import time

import numpy as np

from pneu.cli.common import load_config

AIR_OFF_MAX_BAR = 0.5      # gauge pressure above this with the air off: sensor offset, or air on
MIN_RESPONSE_COUNTS = 10   # encoder counts (1 um each) a pulse must move the piston
MIN_RESPONSE_BAR = 0.05    # pressure change a pulse must cause in one of the axis's chambers


def register(sub) -> None:
    p = sub.add_parser("hw", help="bring-up of the PCI cards: probe, check")
    hw = p.add_subparsers(dest="hw_command", metavar="HW_COMMAND")
    pr = hw.add_parser("probe", help="list the rig's PCI cards found in sysfs, or say why none was found")
    pr.add_argument("--sysfs", default="/sys", help="sysfs root (default /sys)")
    pr.set_defaults(func=run_probe)
    ck = hw.add_parser("check", help="read every channel (air off), then pulse each valve after confirmation")
    ck.add_argument("--yes", action="store_true", help="pulse without asking (needed when not interactive)")
    ck.add_argument("--pulse-v", type=float, default=5.5, help="valve voltage of a pulse (default 5.5 V)")
    ck.add_argument("--pulse-s", type=float, default=0.1, help="pulse length (default 0.1 s)")
    ck.add_argument("--samples", type=int, default=100, help="samples read with the air off (default 100)")
    ck.add_argument("--emulator", metavar="FILE", help="run on the file-backed card emulators")
    ck.add_argument("--loopback-ao", type=int, default=3, help="spare AO wired to --loopback-ai (default 3)")
    ck.add_argument("--loopback-ai", type=int, default=15, help="spare AI the loopback wire goes to (default 15)")
    ck.add_argument("--move-mm", type=float, default=10.0,
                    help="distance each axis is moved by hand for the encoder steps (default 10 mm)")
    ck.add_argument("--answers", metavar="FILE", help="answer the confirmations from a JSON object (non-interactive)")
    ck.add_argument("--report", metavar="FILE", default="bring-up-report.json",
                    help="bring-up report written here (default bring-up-report.json)")
    ck.add_argument("--sysfs", default="/sys", help="sysfs root (default /sys)")
    ck.set_defaults(func=run_check_cmd)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


# ============================================================================ probe
def _access(path) -> str:
    if not os.path.exists(path):
        return "missing"
    r, w = os.access(path, os.R_OK), os.access(path, os.W_OK)
    return "read-write" if r and w else ("read-only" if r else "no access")


def probe_lines(sysfs_root="/sys") -> list[str]:
    from pneu.drivers import discovery as dsc
    root = dsc.devices_dir(sysfs_root)
    if not root.is_dir():
        return [f"no PCI sysfs at {root}: this machine (or container) shows no PCI devices; no cards can be found"]
    devices = dsc.list_devices(sysfs_root)
    lines = [f"PCI sysfs: {root} ({len(devices)} devices)"]
    lock = dsc.lockdown_state(sysfs_root)
    lines.append(f"kernel lockdown: {lock or 'not reported'}"
                 + ("  -> sysfs BAR access will be refused; boot without lockdown (Secure Boot)" if lock
                    in ("integrity", "confidentiality") else ""))
    # no capability is checked on a resourceN file's read, write or mmap (drivers/pci/pci-sysfs.c): its mode
    # (0600 root) decides, and the installed udev rule gives group pneu read-write (docs/bring-up.md 0)
    found = 0
    for key, kind in dsc.CARDS.items():
        matches = [d for d in devices if d.matches(kind)]
        for dev in matches:
            found += 1
            lines.append(f"{kind.label:<11} {dev.address}  {dev.ids}  driver: {dev.driver or 'none'}"
                         + (f"  -> unbind: echo {dev.address} > /sys/bus/pci/drivers/{dev.driver}/unbind"
                            if dev.driver else ""))
            for index in kind.bars:
                bar = dev.bars.get(index)
                if bar is None:
                    lines.append(f"    BAR{index} not assigned")
                    continue
                lines.append(f"    {bar.describe()}  {dev.resource_path(index)}: {_access(dev.resource_path(index))}")
            if key == "pci6601":
                enable = dev.path / "enable"
                state = enable.read_text().strip() if enable.exists() else "?"
                lines.append(f"    enable: {state}" + ("" if state == "1" else " (PciHal enables memory decoding on open)"))
        if not matches:
            siblings = [d for d in devices if (d.vendor, d.device) == (kind.vendor, kind.device)]
            for dev in siblings:
                lines.append(f"{kind.label:<11} not found; {dev.variant()} at {dev.address} ({dev.ids}) is a "
                             f"different board and is not used")
            if not siblings:
                lines.append(f"{kind.label:<11} not found (no {kind.vendor:04x}:{kind.device:04x} device)")
    if found == 0:
        lines.append("no rig cards found: this is not the rig PC, the cards are not seated, or sysfs hides them")
    return lines


def run_probe(args) -> int:
    for line in probe_lines(args.sysfs):
        print(line)
    return 0


# ============================================================================ check
def _read_for(hal, seconds: float, period_s: float, on_sample=None):
    """Samples for ``seconds`` at ``period_s``: (counts (n,3), pressures (n,3,2))."""
    counts, pressures = [], []
    t_end = time.monotonic() + seconds
    while True:
        fb = hal.read()
        counts.append(fb.counts.copy())
        pressures.append(fb.pressures_bar.copy())
        if on_sample is not None:
            on_sample()
        # at least two samples: the last command written must be read back once, even when a busy machine
        # let the whole window pass during the first sleep
        if time.monotonic() >= t_end and len(counts) >= 2:
            break
        time.sleep(period_s)
    return np.array(counts), np.array(pressures)


def check_air_off(hal, cfg, samples: int, out) -> bool:
    """Read every channel with the air off; True when every reading is plausible."""
    period = cfg.control.period_s
    counts, pressures = [], []
    for _ in range(max(1, samples)):
        fb = hal.read()
        counts.append(fb.counts.copy())
        pressures.append(fb.pressures_bar.copy())
        time.sleep(period)
    counts, pressures = np.array(counts), np.array(pressures)
    ok = True
    full = cfg.sensors.pressure_full_scale_bar
    for axis, name in enumerate("ABC"):
        drift = int(counts[:, axis].max() - counts[:, axis].min())
        print(f"encoder {name} (counter {cfg.daq.encoder_counters[axis]}): counts {int(counts[-1, axis])}, "
              f"spread {drift} over {len(counts)} samples", file=out)
        for chamber, label in enumerate(("P1 upper", "P2 lower")):
            p = pressures[:, axis, chamber]
            channel = cfg.daq.pressure_channels[axis][chamber]
            verdict = "ok"
            if p.max() >= 0.99 * full:
                verdict, ok = "AT FULL SCALE: sensor out of range or wiring fault", False
            elif abs(p.mean()) > AIR_OFF_MAX_BAR:
                verdict, ok = f"above {AIR_OFF_MAX_BAR} bar with the air off: air on, or sensor offset", False
            print(f"pressure {name} {label} (AI{channel}): mean {p.mean():+.3f} bar, "
                  f"range {p.min():+.3f}..{p.max():+.3f}  {verdict}", file=out)
    print(f"digital inputs: 0x{hal.feedback.digital_in:04x}", file=out)
    return ok


def pulse_valves(hal, cfg, pulse_v: float, pulse_s: float, out) -> bool:
    """Each valve off centre for ``pulse_s``, the others centred; True when every axis responded alone."""
    centre = cfg.valves.centre_v
    period = cfg.control.period_s
    ok = True
    for axis, name in enumerate("ABC"):
        base = hal.read()
        base_counts, base_p = base.counts.copy(), base.pressures_bar.copy()
        command = np.full(3, centre)
        command[axis] = pulse_v
        try:
            hal.write(command, False)
            counts, pressures = _read_for(hal, pulse_s, period, on_sample=lambda: hal.write(command, False))
        finally:
            hal.write(np.full(3, centre), False)
        counts2, pressures2 = _read_for(hal, 0.05, period)
        counts = np.concatenate([counts, counts2])
        pressures = np.concatenate([pressures, pressures2])
        moved = np.abs(counts - base_counts).max(axis=0)
        dp = np.abs(pressures - base_p).max(axis=0)  # (3, 2)
        responded = moved[axis] >= MIN_RESPONSE_COUNTS and dp[axis].max() >= MIN_RESPONSE_BAR
        others = [i for i in range(3) if i != axis and moved[i] >= MIN_RESPONSE_COUNTS and moved[i] > moved[axis]]
        if others:
            verdict = f"encoder {'/'.join('ABC'[i] for i in others)} moved more: valve or encoder channels swapped?"
        elif not responded:
            verdict = "NO RESPONSE (air off? valve, encoder or sensor wiring?)"
        else:
            verdict = "ok"
        ok &= verdict == "ok"
        print(f"pulse valve {name} (AO{cfg.daq.valve_channels[axis]}) {pulse_v:g} V for {pulse_s * 1e3:.0f} ms: "
              f"encoder moved {int(moved[axis])} counts, chamber pressures changed "
              f"{dp[axis, 0]:.3f}/{dp[axis, 1]:.3f} bar; other axes {int(moved[(axis + 1) % 3])}, "
              f"{int(moved[(axis + 2) % 3])} counts  {verdict}", file=out)
    return ok


# ============================================================================ facts
class Operator:
    """Asks the person at the rig. ``confirm(key, prompt)`` -> True when they did what the prompt says."""

    def confirm(self, key: str, prompt: str) -> bool:
        if not sys.stdin.isatty():
            return False
        print("\n" + prompt)
        try:
            return input("Type yes when done, anything else to skip: ").strip().lower() == "yes"
        except EOFError:
            return False


class ScriptedOperator(Operator):
    """Answers from a mapping key -> bool, or key -> callable run in place of the person (tests: it moves an
    emulated axis) and then counted as yes. Keys not given are answered no. ``asked`` lists the prompts."""

    def __init__(self, answers: dict):
        self.answers = dict(answers)
        self.asked: list[tuple[str, str]] = []

    def confirm(self, key: str, prompt: str) -> bool:
        self.asked.append((key, prompt))
        answer = self.answers.get(key, False)
        if callable(answer):
            answer()
            return True
        return bool(answer)


def load_answers(path: str) -> ScriptedOperator:
    from pneu.errors import UserError
    try:
        with open(path) as fh:
            answers = json.load(fh)
    except OSError as exc:
        raise UserError(f"--answers {path}: {exc.strerror}") from None
    except json.JSONDecodeError as exc:
        raise UserError(f"--answers {path}: line {exc.lineno}: {exc.msg}") from None
    if not isinstance(answers, dict) or not all(isinstance(v, bool) for v in answers.values()):
        raise UserError(f"--answers {path}: expected a JSON object of step -> true/false")
    return ScriptedOperator(answers)


def check_facts(hal, cfg, operator: Operator, out, loopback_ao=3, loopback_ai=15, move_mm=10.0,
                sysfs_root="/sys", emulated=False) -> list:
    """Every unconfirmed fact, measured on the open backend (air off). Returns the FactResults."""
    from pneu.drivers import bringup as bu
    results = [bu.subsystem_id(sysfs_root, emulated)]
    print(results[-1].line(), file=out)
    lb = bu.Loopback(hal, loopback_ao, loopback_ai)
    wired = operator.confirm("loopback_wired", (
        f"Air off. Wire PCI-1720U AO{loopback_ao} (spare, no valve on it) to PCI-1710UL AI{loopback_ai} "
        f"(spare; single-ended, AIGND to AGND). Nothing moves in this step."))
    loop_keys = [("sync_holds", "REGISTERS.md 3.3, 6.1"), ("range_at_once", "REGISTERS.md 3.3"),
                 ("strobe_immediate", "REGISTERS.md 3.3"), ("mux_advance", "REGISTERS.md 4.3")]
    if wired:
        lb.setup()
        try:
            problem = bu.check_loopback_seen(lb)
            loop = [problem] if problem else bu.sync_strobe(lb) + [bu.mux_advance(lb)]
        finally:
            lb.restore()
    else:
        loop = [bu.FactResult(k, "needs the loopback wire", ref, bu.NOT_RUN, "the loopback wire was not confirmed",
                              "wire it and run the check again") for k, ref in loop_keys]
    for r in loop:
        print(r.line(), file=out)
    results += loop
    def count(counter):  # straight from the counter: read() also scans the AI, which may be the fault
        return hal.counter.read_count(counter)

    def delta(a, b):  # signed difference of two raw 32-bit counts
        return ((b - a + 2**31) % 2**32) - 2**31

    for axis, name in enumerate("ABC"):
        counter = cfg.daq.encoder_counters[axis]
        start = count(counter)
        if not operator.confirm(f"encoder_{name}_down", (
                f"MOTION: air off, valves centred. Move piston {name} (counter {counter}) DOWN by hand by "
                f"exactly {move_mm:g} mm (gauge block or dial indicator) and hold it there.")):
            results.append(bu.FactResult(f"encoder_{name}", f"encoder {name}", "REGISTERS.md 5.5, 5.6, 6.4",
                                         bu.NOT_RUN, "the move was not confirmed", "run the check again"))
            print(results[-1].line(), file=out)
            continue
        mid = count(counter)
        print(f"encoder {name}: {delta(start, mid):+d} counts", file=out)
        if not operator.confirm(f"encoder_{name}_up", f"MOTION: move piston {name} back UP by the same {move_mm:g} mm."):
            results.append(bu.FactResult(f"encoder_{name}", f"encoder {name}", "REGISTERS.md 5.5, 5.6, 6.4",
                                         bu.NOT_RUN, "the return move was not confirmed", "run the check again",
                                         {"down_counts": delta(start, mid)}))
            print(results[-1].line(), file=out)
            continue
        end = count(counter)
        results.append(bu.encoder_motion(axis, delta(start, mid), delta(mid, end), move_mm, hal.cal))
        print(results[-1].line(), file=out)
    return results


def write_report(path: str, hal, results: list, out) -> None:
    report = {"created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "backend": hal.name,
              "facts": [r.as_dict() for r in results]}
    try:
        with open(path, "w") as fh:
            json.dump(report, fh, indent=2)
            fh.write("\n")
    except OSError as exc:
        print(f"bring-up report NOT written to {path}: {exc.strerror}", file=out)
        return
    print(f"bring-up report: {path}", file=out)


def run_check(hal, cfg, confirm, pulse_v=5.5, pulse_s=0.1, samples=100, out=sys.stdout, operator=None,
              report_path=None, loopback_ao=3, loopback_ai=15, move_mm=10.0, sysfs_root="/sys",
              emulated=False) -> int:
    """The check on an unopened backend; ``confirm()`` -> bool asks for the pulse test, ``operator`` for the
    fact steps (None: they are skipped). Returns the exit code."""
    if not cfg.valves.min_v <= pulse_v <= cfg.valves.max_v or not 0 < pulse_s <= 1.0:
        from pneu.errors import UserError
        raise UserError(f"--pulse-v must be within {cfg.valves.min_v:g}..{cfg.valves.max_v:g} V and "
                        f"--pulse-s within 0..1 s, got {pulse_v:g} V, {pulse_s:g} s")
    from pneu.errors import UserError
    if not 0 < move_mm <= 50:
        raise UserError(f"--move-mm must be within 0..50 mm, got {move_mm:g}")
    from pneu.drivers.bringup import check_loopback_channels
    try:
        check_loopback_channels(cfg.daq.valve_channels, cfg.daq.pressure_channels, loopback_ao, loopback_ai)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    try:
        hal.open()
        print(f"opened {hal.name}: valves at {cfg.valves.centre_v:g} V, extruder off", file=out)
        hal.configure()
        ok = True
        # the facts first: the scan every read() makes relies on one of them (mux_advance)
        if operator is not None:
            results = check_facts(hal, cfg, operator, out, loopback_ao, loopback_ai, move_mm, sysfs_root, emulated)
            if report_path:
                write_report(report_path, hal, results, out)
            from pneu.drivers.bringup import AS_ASSUMED, NOT_RUN
            ok &= all(r.verdict in (AS_ASSUMED, NOT_RUN) for r in results)
        ok &= check_air_off(hal, cfg, samples, out)
        if not confirm():
            print("pulse test skipped (needs the operator's confirmation)", file=out)
        else:
            hal.activate()
            ok &= pulse_valves(hal, cfg, pulse_v, pulse_s, out)
            hal.deactivate()
        print("hw check: " + ("all channels ok" if ok else "PROBLEMS FOUND (see above)"), file=out)
        return 0 if ok else 1
    except Exception as exc:
        from pneu.hal.base import HalFault
        if not isinstance(exc, HalFault):
            raise
        print(f"hw check: hardware fault: {exc}", file=sys.stderr if out is sys.stdout else out)
        return 1
    finally:
        hal.close()  # valves centred, extruder off, on every path


def _ask_operator() -> bool:
    print("\nOpen the air supply now; the valves are centred. Each valve will be pulsed off centre, one at a "
          "time,\nand the pistons will move a little. Keep clear of the platform.")
    try:
        return input("Type PULSE to pulse the valves, anything else to skip: ").strip() == "PULSE"
    except EOFError:
        return False


def run_check_cmd(args) -> int:
    from pneu.drivers.pcihal import PciHal
    cfg = load_config(args)
    operator = load_answers(args.answers) if args.answers else Operator()
    hal = PciHal(cfg, emulator_file=args.emulator, sysfs_root=args.sysfs)
    if args.yes:
        confirm = lambda: True  # noqa: E731
    elif sys.stdin.isatty():
        confirm = _ask_operator
    else:
        def confirm():
            print("not interactive: pulse test needs --yes", file=sys.stdout)
            return False
    return run_check(hal, cfg, confirm, args.pulse_v, args.pulse_s, args.samples, operator=operator,
                     report_path=args.report, loopback_ao=args.loopback_ao, loopback_ai=args.loopback_ai,
                     move_mm=args.move_mm, sysfs_root=args.sysfs, emulated=args.emulator is not None)
