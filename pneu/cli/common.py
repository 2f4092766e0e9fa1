"""Helpers shared by pneuctl commands."""

from __future__ import annotations

from pneu import config as _config


def load_config(args):
    """The configuration named by --config, or the default one."""
    return _config.load(getattr(args, "config", None)) if getattr(args, "config", None) else _config.default()
