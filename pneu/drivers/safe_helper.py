"""`pneu-safe`: put the valves at centre and the extruder off, and nothing else (issue 8 item 2).

systemd runs it as pneud's ExecStopPost, so it also runs after pneud was killed with SIGKILL mid-print:
the PCI-1720U keeps driving whatever codes the dead process last strobed, and only a fresh write centres
the valves. It enables the PCI-1720U (sysfs ``enable``), writes the centre code to every valve channel with
the 0-10 V range (:meth:`pneu.drivers.pci1720.Pci1720.centre`: range, codes, strobe, correct in immediate and
synchronized mode) and reads the range register back (:meth:`~pneu.drivers.pci1720.Pci1720.verify`: a card
with decoding off loses the writes and reads all-ones, and is reported, never called centred). Then it
writes DO = 0 on the PCI-1710UL (extruder off; the DO register is write-only, so all outputs go off) and
confirms that card answers too (:meth:`~pneu.drivers.pci1710.Pci1710.check_answers`: its status register
is not all-ones; read-only, so nothing else on the card changes). No homing, no counter set-up. Running it twice is harmless.

    pneu-safe [--config PATH] [--emulator FILE] [--sysfs ROOT]

Exit 0 when both cards reached the safe state; otherwise one line on stderr and exit 1 (2 for a bad
configuration). The valves are attempted even when the PCI-1710UL is missing, and vice versa.
"""

from __future__ import annotations

import argparse
import sys

from pneu.drivers.pci1710 import Pci1710
from pneu.drivers.pci1720 import RANGE_0_10V, Pci1720
from pneu.errors import UserError
from pneu.hal.calibration import Calibration


def make_safe(cfg, emulator=None, sysfs_root="/sys", cards=None) -> list[str]:
    """Centre the valves, extruder off. Returns the problems (empty = safe).

    ``cards``: an open :class:`pneu.drivers.emulators.EmulatedCards` to act on (tests), left open."""
    problems: list[str] = []
    cal = Calibration(cfg)
    channels = tuple(cfg.daq.valve_channels)
    opener = owned = None
    try:
        if emulator is not None or cards is not None:
            if cards is None:
                from pneu.drivers.emulators import EmulatedCards
                cards = owned = EmulatedCards(emulator, create=False, log=False)
            ao_open, ai_open = (lambda: cards.ao), (lambda: cards.ai)
            where = {"pci1720": "emulator", "pci1710": "emulator"}
        else:
            from pneu.drivers.discovery import CardOpener
            opener = CardOpener(cfg.daq, sysfs_root)
            ao_open, ai_open = opener.open_ao, opener.open_ai
            where = opener.found  # filled as each card is opened
        try:
            region = ao_open()
            ao = Pci1720(region, channels, address=where.get("pci1720", "?"))
            ao.verify(ao.centre(cal.centre_code))
            ranges = ao.ranges()
            wrong = [c for c in channels if ranges[c] != RANGE_0_10V]
            if wrong:
                problems.append(f"PCI-1720U channels {wrong} did not take the 0-10 V range")
        except Exception as exc:
            problems.append(f"valves not centred: {exc}")
        try:
            region = ai_open()
            ai = Pci1710(region, address=where.get("pci1710", "?"))
            ai.write_do(0)
            ai.check_answers()
        except Exception as exc:
            problems.append(f"extruder not switched off: {exc}")
    except Exception as exc:  # the emulator file or sysfs could not be opened at all
        problems.append(str(exc))
    finally:
        if opener is not None:
            opener.close()
        if owned is not None:
            owned.close()
    return problems


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="pneu-safe", description="Valves to centre, extruder off; nothing else.")
    parser.add_argument("--config", help="rig configuration (default: $PNEU_CONFIG, /etc/pneu/rig.yaml, config/rig.yaml)")
    parser.add_argument("--emulator", metavar="FILE", help="act on the file-backed card emulators instead of the cards")
    parser.add_argument("--sysfs", default="/sys", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    from pneu import config
    try:
        cfg = config.load(args.config) if args.config else config.default()
    except UserError as exc:
        print(f"pneu-safe: error: {exc}", file=sys.stderr)
        return 2
    problems = make_safe(cfg, emulator=args.emulator, sysfs_root=args.sysfs)
    if problems:
        print("pneu-safe: error: " + "; ".join(problems), file=sys.stderr)
        return 1
    print(f"pneu-safe: valves {list(cfg.daq.valve_channels)} at {cfg.valves.centre_v:g} V (0-10 V range), extruder off")
    return 0


if __name__ == "__main__":
    sys.exit(main())
