"""`pneuctl config check [--config PATH]`: validate a rig configuration with the strict loader pneud uses.

Meant for the installed configuration (/etc/pneu/rig.yaml after `make install-rig`): it says which file
it checked and why that one (--config, $PNEU_CONFIG, /etc/pneu/rig.yaml or the repository's copy); a
mistake is one line naming the file and the key, exit code 2.
"""

from __future__ import annotations

import os
from pathlib import Path

from pneu.errors import ConfigError


def register(sub) -> None:
    p = sub.add_parser("config", help="check a rig configuration file (e.g. the installed /etc/pneu/rig.yaml)")
    csub = p.add_subparsers(dest="config_command", metavar="ACTION")
    c = csub.add_parser("check", help="validate a rig configuration with pneud's strict loader")
    c.add_argument("--config", dest="check_path", default=None, metavar="PATH",
                   help="file to check (default: as pneud chooses: $PNEU_CONFIG, /etc/pneu/rig.yaml, "
                        "config/rig.yaml)")
    c.set_defaults(func=run_check)
    p.set_defaults(func=_usage(p))


def _usage(parser):
    def run(args) -> int:
        parser.print_help()
        return 2
    return run


def _which(args) -> tuple[Path, str]:
    from pneu import config
    if args.check_path:
        return Path(args.check_path), "given by --config"
    if getattr(args, "config", None):
        return Path(args.config), "given by pneuctl --config"
    path = config.default_path()
    if os.environ.get("PNEU_CONFIG"):
        return path, "from $PNEU_CONFIG"
    if path == Path("/etc/pneu/rig.yaml"):
        return path, "the installed configuration"
    return path, "the repository's configuration; there is no $PNEU_CONFIG and no /etc/pneu/rig.yaml"


def run_check(args) -> int:
    from pneu import config
    path, why = _which(args)
    try:
        config.load(path)
    except UnicodeDecodeError as exc:  # a binary file where YAML was expected
        raise ConfigError(f"{path}: not a text YAML file (byte {exc.start} is not UTF-8)") from None
    keys = sum(len(fields) for fields in config.SCHEMA.values())
    print(f"{path}: valid rig configuration ({why}): {len(config.SCHEMA)} sections, {keys} keys checked")
    return 0
