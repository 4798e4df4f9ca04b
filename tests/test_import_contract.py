"""The arrows between the packages, read from the source (nothing is imported).

* ``planning`` imports nothing of ours outside itself (no ``drivers``, no ``celld``);
* ``drivers`` never imports ``celld`` (it may use ``planning``);
* ``celld.machine`` imports no I/O: only the pure standard-library modules of
  :data:`MACHINE_ALLOWED`, ``planning`` (pure computation; its own arrow is checked here
  too) and celld modules that obey this same rule.

Every ``import`` and ``from ... import`` counts wherever it stands (module level, inside
a function, under ``TYPE_CHECKING``), relative imports are resolved, and a string that
names one of our modules (a lazy registry entry, ``importlib.import_module("...")``)
counts as an import of it. A failure names the module, the line and the import.
"""

from __future__ import annotations

import ast
import re
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
OURS = ("planning", "drivers", "celld", "tests", "benchmarks")

#: What each package may not import (top-level names).
FORBIDDEN = {
    "planning": {"drivers", "celld", "tests", "benchmarks"},
    "drivers": {"celld", "tests", "benchmarks"},
}

#: Pure standard-library modules the station machine may import: no files, sockets,
#: threads, clocks, subprocesses, event loops or logging.
MACHINE_ALLOWED = frozenset({
    "__future__", "abc", "bisect", "collections", "collections.abc", "copy",
    "dataclasses", "enum", "fractions", "functools", "heapq", "itertools", "math",
    "numbers", "operator", "types", "typing",
})

_MODULE_NAME = re.compile(r"(?:planning|drivers|celld)(?:\.[A-Za-z_][A-Za-z0-9_]*)+")


@dataclass(frozen=True)
class Import:
    """One import found in a module: the imported module's dotted name and its line."""

    target: str
    line: int
    text: str


def module_name(path: Path) -> str:
    """The dotted name of a source file under ``ROOT``."""
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def module_file(name: str) -> Path | None:
    """The source file of one of our modules, or None when there is none."""
    base = ROOT.joinpath(*name.split("."))
    for cand in (base.with_suffix(".py"), base / "__init__.py"):
        if cand.is_file():
            return cand
    return None


def imports_of(source: str, name: str, *, is_package: bool = False) -> list[Import]:
    """Every import of the module ``name`` whose text is ``source``."""
    tree = ast.parse(source)
    package = name if is_package else name.rpartition(".")[0]
    out: list[Import] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                out.append(Import(alias.name, node.lineno, f"import {alias.name}"))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)] if node.level > 1 else base
                mod = ".".join([*base, *([node.module] if node.module else [])])
            else:
                mod = node.module or ""
            shown = "." * node.level + (node.module or "")
            names = ", ".join(a.name for a in node.names)
            text = f"from {shown} import {names}"
            out.append(Import(mod, node.lineno, text))
            for alias in node.names:  # ``from celld import station`` imports celld.station
                sub = f"{mod}.{alias.name}"
                if module_file(sub) is not None:
                    out.append(Import(sub, node.lineno, text))
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            value = node.value
            if _MODULE_NAME.fullmatch(value) and module_file(value) is not None:
                out.append(Import(value, node.lineno, f"{value!r} (a lazy import by name)"))
    return out


def _imports(path: Path) -> list[Import]:
    return imports_of(path.read_text(), module_name(path), is_package=path.name == "__init__.py")


def _top(target: str) -> str:
    return target.split(".")[0]


def arrow_violations(path: Path) -> list[str]:
    """The imports of ``path`` (in planning/ or drivers/) that break its package's arrow."""
    pkg = _top(module_name(path))
    found = [
        f"{module_name(path)}:{imp.line}: {imp.text} ({pkg} must not import {_top(imp.target)})"
        for imp in _imports(path)
        if _top(imp.target) in FORBIDDEN[pkg]
    ]
    return list(dict.fromkeys(found))  # ``from a import b`` of a submodule: said once


def io_violations(path: Path, seen: set[Path] | None = None, via: str = "") -> list[str]:
    """Imports of ``path`` and of the celld modules it imports that are not pure."""
    seen = set() if seen is None else seen
    if path in seen:
        return []
    seen.add(path)
    here = module_name(path)
    out = []
    for imp in _imports(path):
        top = _top(imp.target)
        if imp.target in MACHINE_ALLOWED or top == "planning":
            continue
        if top == "celld" and imp.target != "celld":
            sub = module_file(imp.target)
            if sub is not None:
                out += io_violations(sub, seen, f"{via}{here}:{imp.line}: {imp.text} -> ")
                continue
        out.append(f"{via}{here}:{imp.line}: {imp.text} (not a pure module)")
    return list(dict.fromkeys(out))


def _sources(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


def _machine() -> Path:
    found = module_file("celld.machine")
    assert found is not None, "celld.machine not found"
    return found


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_package_imports_point_one_way(package: str) -> None:
    """planning imports nothing of ours outside itself; drivers never imports celld."""
    sources = _sources(package)
    assert len(sources) > 5, f"{package}: no sources found under {ROOT / package}"
    bad = [v for p in sources for v in arrow_violations(p)]
    assert not bad, "imports against the arrows:\n" + "\n".join(bad)


def test_station_machine_imports_no_io() -> None:
    """celld.machine (and any celld module it imports) uses pure modules only."""
    machine = _machine()
    sources = [machine] if machine.name != "__init__.py" else sorted(machine.parent.rglob("*.py"))
    bad = [v for p in sources for v in io_violations(p)]
    assert not bad, "celld.machine imports I/O:\n" + "\n".join(bad)


def test_the_reader_sees_every_kind_of_import() -> None:
    """Lazy imports in functions, relative imports, from-imports of submodules and
    registry strings are all found, so an arrow cannot hide behind one of them."""
    src = """
from __future__ import annotations
import asyncio
from . import od
from ..curtain import protocol

def later():
    import celld.station
    from drivers import registry

BACKENDS = {"sim": ("drivers.simdev", "SimFenceAxis")}
"""
    got = {i.target for i in imports_of(src, "drivers.cia402.fence")}
    assert got == {"__future__", "asyncio", "drivers.cia402", "drivers.cia402.od",
                   "drivers.curtain", "drivers.curtain.protocol", "celld.station", "drivers",
                   "drivers.registry", "drivers.simdev"}, got
    in_package = imports_of("from . import sim", "drivers", is_package=True)
    assert {i.target for i in in_package} == {"drivers", "drivers.sim"}
