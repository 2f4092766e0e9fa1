"""The package dependency order (README, "Architecture") as a test: every import in pneu/, bench/ and tools/,
at module level or inside a function, goes down the order or stays in its package, and no two packages
import each other.

    rank 0  pneu.errors, pneu.fsutil, pneu.config, pneu.kinematics, pneu.job   (formats and geometry)
    rank 1  pneu.hal                                                           (the backend contract)
    rank 2  pneu.drivers, pneu.sim                                             (backends)
    rank 3  pneu.control, pneu.planning, pneu.gcode                            (control; jobs from inputs)
    rank 4  pneu.rt                                                            (what runs every tick)
    rank 5  pneu.daemon, pneu.identify                                         (the pneud process shell; identification)
    rank 6  pneu.cli, pneu.web                                                 (clients of pneud)
    rank 7  bench, tools

A backend named by a "module:Class" string and loaded with importlib is not an import: the layer that
names it does not depend on it.
"""

from __future__ import annotations

import ast
import shutil
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

RANKS = {
    "pneu": 0, "pneu.errors": 0, "pneu.fsutil": 0, "pneu.config": 0, "pneu.kinematics": 0, "pneu.job": 0, "pneu.identified": 0,
    "pneu.hal": 1,
    "pneu.drivers": 2, "pneu.sim": 2,
    "pneu.control": 3, "pneu.planning": 3, "pneu.gcode": 3,
    "pneu.rt": 4,
    "pneu.daemon": 5, "pneu.identify": 5,
    "pneu.cli": 6, "pneu.web": 6,
    "bench": 7, "tools": 7,
}

def unit(module: str) -> str:
    """The layer unit a module belongs to: the longest RANKS key that is the module or its package."""
    parts = module.split(".")
    for n in range(len(parts), 0, -1):
        name = ".".join(parts[:n])
        if name in RANKS:
            return name
    return ""


def imports(module: str, source: str, is_package: bool = False) -> list[tuple[str, int]]:
    """Every module ``module`` imports (absolute names), with the line, wherever the import statement is."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out += [(alias.name, node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolve against this module's package
                base = module.split(".")
                base = base[:len(base) - node.level + (1 if is_package else 0)]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module
            out.append((name, node.lineno))
    return out


def violations(modules: dict[str, str], packages: frozenset[str] = frozenset()) -> list[str]:
    """Imports against the order in ``modules`` (name -> source), and package pairs importing each other."""
    bad = []
    edges: dict[tuple[str, str], str] = {}
    for module, source in sorted(modules.items()):
        here = unit(module)
        if not here:
            continue
        for name, line in imports(module, source, module in packages):
            there = unit(name)
            if not there or there == here:
                continue
            edges.setdefault((here, there), f"{module}:{line}")
            if RANKS[there] > RANKS[here]:
                bad.append(f"{module}:{line} imports {name}: {there} (rank {RANKS[there]}) is above "
                           f"{here} (rank {RANKS[here]})")
    for (a, b), where in sorted(edges.items()):
        if a < b and (b, a) in edges:
            bad.append(f"{a} and {b} import each other ({where}, {edges[(b, a)]})")
    return bad


def collect(root: Path) -> tuple[dict[str, str], frozenset[str]]:
    modules, packages = {}, set()
    for top in ("pneu", "bench", "tools"):
        for path in sorted((root / top).rglob("*.py")):
            rel = path.relative_to(root).with_suffix("")
            parts = list(rel.parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
                packages.add(".".join(parts))
            modules[".".join(parts)] = path.read_text()
    return modules, frozenset(packages)


def test_every_import_follows_the_package_order():
    modules, packages = collect(ROOT)
    assert len(modules) > 100 and "pneu.rt.loop" in modules and "tools.fault_sweep" in modules
    assert not [m for m in modules if not unit(m)]  # every module has a place in the order
    assert violations(modules, packages) == []


def test_an_upward_import_fails_even_inside_a_function():
    synthetic = {
        "pneu.control.ok": "from pneu.kinematics import DeltaKinematics\nimport numpy\n",
        "pneu.control.bad": "def f():\n    from pneu.rt.shm import Shared\n    return Shared\n",
        "pneu.rt.fine": "from pneu.control import ok\n",
        "pneu.hal.name_only": "import importlib\nmod = importlib.import_module('pneu.sim.backend')\n",
    }
    assert violations(synthetic) == [
        "pneu.control.bad:2 imports pneu.rt.shm: pneu.rt (rank 4) is above pneu.control (rank 3)",
        "pneu.control and pneu.rt import each other (pneu.control.bad:2, pneu.rt.fine:1)"]
    peers = {"pneu.sim.a": "import pneu.drivers.x\n", "pneu.drivers.x": "from pneu.sim import a\n"}
    assert violations(peers) == ["pneu.drivers and pneu.sim import each other (pneu.drivers.x:1, pneu.sim.a:1)"]


def test_a_planted_upward_import_in_a_copy_of_the_tree_fails(tmp_path):
    for top in ("pneu", "bench", "tools"):
        shutil.copytree(ROOT / top, tmp_path / top, ignore=shutil.ignore_patterns("__pycache__"))
    target = tmp_path / "pneu" / "control" / "controller.py"
    source = target.read_text()
    target.write_text(source + "\n\ndef _planted():\n    from pneu.daemon import api\n    return api\n")
    modules, packages = collect(tmp_path)
    found = violations(modules, packages)
    line = len(source.splitlines()) + 4
    assert found[0] == (f"pneu.control.controller:{line} imports pneu.daemon: pneu.daemon (rank 5) is above "
                        f"pneu.control (rank 3)")
    assert len(found) == 2 and found[1].startswith("pneu.control and pneu.daemon import each other")
    assert violations(*collect(ROOT)) == []  # the tree itself was not touched
