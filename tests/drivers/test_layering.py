"""The ties between pneu.hal and pneu.drivers go one way: drivers import the HAL, never the reverse."""

import ast
from pathlib import Path

import pneu.hal
from pneu.hal import backend_class

HAL_DIR = Path(pneu.hal.__file__).parent


def imported_modules(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


def test_hal_package_never_imports_the_drivers():
    files = sorted(HAL_DIR.glob("*.py"))
    assert len(files) >= 3
    offenders = {f.name: sorted(m for m in imported_modules(f) if m.startswith("pneu.drivers"))
                 for f in files}
    assert {k: v for k, v in offenders.items() if v} == {}


def test_pci_backend_name_resolves_to_the_drivers_class_by_import_path():
    from pneu.drivers.pcihal import EmulatedPciHal, PciHal
    assert backend_class("pci") is PciHal
    assert backend_class("pneu.drivers.pcihal:EmulatedPciHal") is EmulatedPciHal
    assert pneu.hal.BACKENDS["pci"] == "pneu.drivers.pcihal:PciHal"
