"""The layout docs/architecture.md states, checked against the code: every package imports only
what its row of the "may import" table allows (every import counts, those inside functions too),
the packages form no import cycle, no module is over 500 lines, and the module table lists
exactly the modules there are."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("companion", "simulator", "policies")
DOC = ROOT / "docs" / "architecture.md"
MAX_LINES = 500
#: ``import simulator`` registers UAVNav-v0, whose entry point is the world's env
ROOT_ALIASES = {"simulator": "simulator.world"}


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


MODULES = _modules()


def unit_of(module: str) -> str:
    """The package a module belongs to: ``companion.core``, ``simulator.flight``, ``policies.net``, …"""
    parts = module.split(".")
    if len(parts) == 1:
        return ROOT_ALIASES.get(module, module)
    return ".".join(parts[:2])


def imported_modules(module: str, path: Path) -> set[str]:
    """Every project module ``module`` imports, at any depth of its code."""
    tree = ast.parse(path.read_text(), str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            found.add(target)
            found.update(f"{target}.{a.name}" for a in node.names if f"{target}.{a.name}" in MODULES)
    return {m for m in found if m.split(".")[0] in PACKAGES}


def allowed_imports() -> dict[str, set[str]]:
    """The doc's "may import" table: package -> the packages it may import."""
    text = DOC.read_text()
    table = text[text.index("| package | may import |"):]
    allowed: dict[str, set[str]] = {}
    for line in table.splitlines()[2:]:
        if not line.startswith("|"):
            break
        cells = line.split("|")
        package = cells[1].strip().strip("`")
        allowed[package] = set(re.findall(r"`([\w.]+)`", cells[2]))
    return allowed


def package_graph() -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {}
    for module, path in MODULES.items():
        unit = unit_of(module)
        deps = {unit_of(m) for m in imported_modules(module, path)} - {unit}
        graph.setdefault(unit, set()).update(d for d in deps if d not in PACKAGES)
    return graph


def test_every_package_imports_only_what_the_architecture_allows() -> None:
    allowed = allowed_imports()
    bad = []
    for module, path in MODULES.items():
        unit = unit_of(module)
        if unit in PACKAGES:  # a top-level package's own __init__
            continue
        assert unit in allowed, f"{unit} (of {module}) has no row in docs/architecture.md's 'may import' table"
        for dep in sorted(imported_modules(module, path)):
            d = unit_of(dep)
            if d != unit and d not in PACKAGES and d not in allowed[unit]:
                bad.append(f"{module} imports {dep} ({unit} may not import {d})")
    assert not bad, "\n".join(bad)


def test_simulator_and_policies_take_only_the_core_from_companion() -> None:
    graph = package_graph()
    for unit, deps in graph.items():
        if unit.startswith(("simulator", "policies")):
            assert {d for d in deps if d.startswith("companion")} <= {"companion.core"}, unit


def test_the_packages_form_no_import_cycle() -> None:
    graph = package_graph()
    state: dict[str, int] = {}

    def visit(node: str, trail: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                raise AssertionError("import cycle: " + " -> ".join([*trail[trail.index(nxt):], nxt]))
            if nxt not in state:
                visit(nxt, [*trail, nxt])
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])


def test_no_module_is_over_500_lines() -> None:
    long = {m: n for m, p in MODULES.items() if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert not long, long


def test_the_module_table_lists_exactly_the_modules() -> None:
    text = DOC.read_text()
    section = text[text.index("## Modules"):]
    section = section[: section.index("\n## ", 1)] if "\n## " in section[1:] else section
    listed = set(re.findall(r"^\| `([\w/]+\.py)` \|", section, re.M))
    actual = {str(p.relative_to(ROOT)) for p in MODULES.values() if p.name != "__init__.py"}
    assert not actual - listed, f"modules missing from docs/architecture.md: {sorted(actual - listed)}"
    assert not listed - actual, f"listed in docs/architecture.md but not in the code: {sorted(listed - actual)}"
