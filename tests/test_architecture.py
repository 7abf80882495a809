"""The package's layout: the import contracts of pyproject.toml (import-linter), no import circle anywhere in
the package (function-level imports counted), and no module directly in aerobat_drake/ but its entry points."""

import subprocess
import sys
from pathlib import Path

import grimp

ROOT = Path(__file__).resolve().parents[1]
ENTRY_POINTS = {"__init__.py", "scenario.py", "config.py", "diagram.py", "io.py"}
"""The modules a reader starts from (the Scenario, its typed config, the one builder) and the atomic writer
that every part uses."""


def test_the_import_contracts_are_kept():
    run = subprocess.run([str(Path(sys.executable).parent / "lint-imports"), "--config", str(ROOT / "pyproject.toml"),
                          "--no-cache"], cwd=ROOT, capture_output=True, text=True)
    assert run.returncode == 0, run.stdout + run.stderr  # import-linter names each broken contract and import


def _circles(graph) -> list[set[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm)."""
    index, low, stack, on_stack, circles = {}, {}, [], set(), []

    def visit(module: str) -> None:
        index[module] = low[module] = len(index)
        stack.append(module)
        on_stack.add(module)
        for imported in graph.find_modules_directly_imported_by(module):
            if imported not in index:
                visit(imported)
                low[module] = min(low[module], low[imported])
            elif imported in on_stack:
                low[module] = min(low[module], index[imported])
        if low[module] == index[module]:
            component = set()
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.add(member)
                if member == module:
                    break
            if len(component) > 1:
                circles.append(component)

    for module in sorted(graph.modules):
        if module not in index:
            visit(module)
    return circles


def test_no_module_imports_another_that_imports_it_back():
    graph = grimp.build_graph("aerobat_drake", include_external_packages=False)
    # A package imports its own submodules when they are re-exported from its __init__; that is no circle.
    for package in [m for m in graph.modules if (ROOT / m.replace(".", "/") / "__init__.py").exists()]:
        for child in graph.find_children(package):
            if graph.direct_import_exists(importer=package, imported=child):
                graph.remove_import(importer=package, imported=child)
    assert _circles(graph) == []


def test_only_the_entry_points_sit_directly_in_the_package():
    modules = {path.name for path in (ROOT / "aerobat_drake").glob("*.py")}
    assert modules == ENTRY_POINTS, f"modules outside a subpackage: {sorted(modules - ENTRY_POINTS)}"
