"""Hardware abstraction: the contract (:mod:`pneu.hal.base`), calibration, and backend selection.

Backends are chosen by name (``sim``, ``pci``) or by an import path ``package.module:Class`` so a third
party can plug in its own backend without editing this project. The names resolve to such paths too and are
imported only when chosen: the backends depend on this package, never the other way round (the PCI
backend lives with its drivers in :mod:`pneu.drivers.pcihal`).
"""

from __future__ import annotations

import importlib

from pneu.errors import UserError
from pneu.hal.base import Feedback, Hal, HalFault, HalState, HalStateError
from pneu.hal.calibration import Calibration

BACKENDS = {
    "sim": "pneu.sim.backend:SimHal",
    "pci": "pneu.drivers.pcihal:PciHal",
}


def backend_class(name: str) -> type[Hal]:
    """Resolve a backend name or ``module:Class`` path to a :class:`Hal` subclass."""
    target = BACKENDS.get(name, name)
    if ":" not in target:
        known = ", ".join(sorted(BACKENDS))
        raise UserError(f"unknown HAL backend {name!r}: use one of {known} or module:Class")
    module_name, _, class_name = target.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise UserError(f"HAL backend {name!r}: cannot import {module_name}: {exc}") from None
    cls = getattr(module, class_name, None)
    if cls is None or not (isinstance(cls, type) and issubclass(cls, Hal)):
        raise UserError(f"HAL backend {name!r}: {target} is not a pneu.hal.Hal subclass")
    return cls


def make_backend(name: str, cfg, **options) -> Hal:
    """Instantiate a backend (not yet opened)."""
    return backend_class(name)(cfg, **options)


__all__ = ["Feedback", "Hal", "HalFault", "HalState", "HalStateError", "Calibration", "backend_class",
           "make_backend", "BACKENDS"]
