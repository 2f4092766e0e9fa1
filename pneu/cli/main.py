"""`pneuctl` entry point.

Subcommands live one concern per module, ``pneu/cli/cmd_<name>.py``, each exposing
``register(subparsers)`` which adds its parsers and sets ``func`` (``func(args) -> int``).
They are discovered here, so a new command never edits this file.

A :class:`pneu.errors.UserError` (or a kinematics ``Unreachable``) from any command is printed as one
line on stderr and exits with code 2; nothing moves.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

import pneu.cli as _cli_pkg
from pneu.errors import UserError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="pneuctl", description="Plan, simulate and print on the pneu rig.")
    parser.add_argument("--config", help="rig configuration (default: $PNEU_CONFIG, /etc/pneu/rig.yaml, config/rig.yaml)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(_cli_pkg.__path__), key=lambda m: m.name):
        if info.name.startswith("cmd_"):
            importlib.import_module(f"pneu.cli.{info.name}").register(sub)
    return parser


def _warm_kernels(args) -> None:
    """A command module's ``KERNELS`` (a tuple of pneu.kernelcache groups, or a function of the args) names
    the compiled kernels it runs; a cold group is announced on one line and compiled before the command."""
    kernels = getattr(sys.modules.get(args.func.__module__), "KERNELS", ())
    groups = kernels(args) if callable(kernels) else kernels
    if groups:
        from pneu.cli.cmd_warm import ensure
        from pneu.cli.common import load_config
        ensure(groups, load_config(args))


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        _warm_kernels(args)
        return int(args.func(args) or 0)
    except UserError as exc:
        print(f"pneuctl: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except ValueError as exc:
        # kinematics.Unreachable and friends: a user's point the rig cannot reach
        if type(exc).__name__ == "Unreachable":
            print(f"pneuctl: error: {exc}", file=sys.stderr)
            return 2
        raise
    except KeyboardInterrupt:
        print("pneuctl: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
