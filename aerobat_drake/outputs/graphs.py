"""The diagrams' graphs as committed files: Graphviz text that is the same on every run, rendered and checked.

`diagram_graphs` takes the built diagram of each scenario in RENDERED_SCENARIOS (aerobat-render-diagrams
builds them) and returns its graph (`GetGraphvizString`, one level deep) and those of its subsystems (the
loggers aside, all alike) by file name: the default scenario's as ``aerobat.dot`` and ``<system>.dot``; another scenario's top diagram as
``aerobat_<scenario>.dot`` and those of its subsystems whose graph differs from the default's (its
controller, a stand's plant) as ``<system>_<scenario>.dot``.

Drake numbers the systems of a graph by their ids in the process and lists the connections in an order
that changes from run to run; `stable_graphviz` renumbers the ids by their first appearance and sorts the
connections, so the same diagram gives the same bytes. `render` writes the graphs' .dot files and their .svg
(Graphviz's `dot`); `check` compares the committed .dot files with the graphs.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

from pydrake.systems.framework import Diagram
from pydrake.systems.primitives import VectorLogSink

from aerobat_drake.io import write_with

DIAGRAMS_DIRECTORY = Path(__file__).resolve().parents[2] / "diagrams"
"""The repository's rendered diagrams (from a checkout)."""
RENDERED_SCENARIOS = {"": None, "roll_gimbal": "roll_gimbal.yaml", "pitch_gimbal": "pitch_gimbal.yaml",
                      "two_axis_gimbal": "two_axis_gimbal.yaml"}
"""The scenarios whose diagrams are rendered, by the suffix of their files: the default (the banking turn in
free flight, the cycle MPC; no suffix), the roll stand (the collocation controller), the pitch and the
two-axis stands (the cycle MPC on the stands' models)."""
GRAPHVIZ_HINT = "Graphviz's `dot` is not installed (Debian: apt-get install graphviz)"

_SYSTEM_ID = re.compile(r"\b(clusters|cluster|s|_)(\d+)")


def stable_graphviz(text: str) -> str:
    """`text` (Drake's Graphviz of a diagram) with its system ids renumbered 1, 2, ... by first appearance and
    each run of connections (consecutive "->" lines) sorted: the same for the same diagram in any process.
    (Every system is declared before the connections name it, so the numbering does not depend on their
    order.)"""
    numbers: dict[str, str] = {}

    def renumber(match: re.Match) -> str:
        return match.group(1) + numbers.setdefault(match.group(2), str(len(numbers) + 1))

    lines, edges = [], []
    for line in text.splitlines():
        line = _SYSTEM_ID.sub(renumber, line)
        if " -> " in line:
            edges.append(line)
            continue
        lines += sorted(edges) + [line]
        edges = []
    return "\n".join(lines + sorted(edges)) + "\n"


def diagram_graphs(diagrams: dict[str, Diagram]) -> dict[str, str]:
    """The graphs of `diagrams` (the built diagram of each RENDERED_SCENARIOS entry, by its suffix) by file name
    (module docstring), stable_graphviz text."""
    graphs: dict[str, str] = {}
    default: dict[str, str] = {}
    for suffix, diagram in diagrams.items():
        graphs[f"aerobat_{suffix}.dot" if suffix else "aerobat.dot"] = stable_graphviz(
            diagram.GetGraphvizString(max_depth=1))
        for system in diagram.GetSystems():
            if isinstance(system, VectorLogSink):  # the loggers are all alike
                continue
            name, text = system.get_name(), stable_graphviz(system.GetGraphvizString(max_depth=1))
            if not suffix:
                default[name] = text
                graphs[f"{name}.dot"] = text
            elif default.get(name) != text:
                graphs[f"{name}_{suffix}.dot"] = text
    return graphs


def render(graphs: dict[str, str], out: Path = DIAGRAMS_DIRECTORY) -> list[Path]:
    """Writes every graph of `graphs` (`diagram_graphs`) as .dot and .svg into `out` (atomically), removes the
    .dot and .svg files there that are not among them, and returns the paths written.

    Raises:
        RuntimeError: GRAPHVIZ_HINT, if Graphviz's `dot` is missing (before anything is written).
    """
    dot = shutil.which("dot")
    if dot is None:
        raise RuntimeError(GRAPHVIZ_HINT)
    out = Path(out)
    written = []
    for name, text in graphs.items():
        dot_path = out / name
        written.append(write_with(dot_path, lambda tmp, text=text: Path(tmp).write_text(text)))
        written.append(write_with(dot_path.with_suffix(".svg"), lambda tmp, src=dot_path: subprocess.run(
            [dot, "-Tsvg", str(src), "-o", tmp], check=True)))
    built = {Path(name).stem for name in graphs}
    for stale in [p for p in out.glob("*") if p.suffix in (".dot", ".svg") and p.stem not in built]:
        stale.unlink()
    return written


def check(graphs: dict[str, str], out: Path = DIAGRAMS_DIRECTORY) -> list[str]:
    """The differences between the committed diagrams in `out` and `graphs` (`diagram_graphs` of what the code
    builds), one line each: a .dot file that differs or is missing, one the code no longer builds, a .dot
    without its .svg. Empty if they agree. (Graphviz is not needed: the .svg files are renderings of the .dot
    files.)"""
    out = Path(out)
    problems = []
    for name, text in graphs.items():
        path = out / name
        if not path.exists():
            problems.append(f"{path} is missing")
        elif path.read_text() != text:
            problems.append(f"{path} differs from the diagram the code builds")
        if not path.with_suffix(".svg").exists():
            problems.append(f"{path.with_suffix('.svg')} is missing")
    for path in sorted(out.glob("*.dot")):
        if path.name not in graphs:
            problems.append(f"{path} is not a diagram the code builds")
    return problems
