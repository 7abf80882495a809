"""Renders the diagram graphs of the default scenario into diagrams/ (.dot, and .svg through Graphviz).

    aerobat-render-diagrams [--out diagrams]

Writes `aerobat.dot/.svg` (the top-level diagram, one level deep) and one pair per subsystem (the
loggers aside).
"""

import argparse
import shutil
import subprocess
from pathlib import Path

from pydrake.systems.primitives import VectorLogSink

from aerobat_drake.cli import command
from aerobat_drake.diagram import build_diagram
from aerobat_drake.io import write_with
from aerobat_drake.scenario import Scenario

DEFAULT_OUT = Path(__file__).resolve().parents[1] / "diagrams"


def render(out: Path, scenario: Scenario | None = None) -> list[Path]:
    """Writes the .dot and .svg files; returns their paths. Raises RuntimeError if Graphviz is missing."""
    dot = shutil.which("dot")
    if dot is None:
        raise RuntimeError("Graphviz's `dot` is not installed (Debian: apt-get install graphviz)")
    handles = build_diagram(scenario or Scenario())
    graphs = {handles.diagram.get_name(): handles.diagram.GetGraphvizString(max_depth=1)}
    for system in handles.diagram.GetSystems():
        if not isinstance(system, VectorLogSink):  # the loggers are all alike
            graphs[system.get_name()] = system.GetGraphvizString(max_depth=1)
    written = []
    for name, text in graphs.items():
        dot_path = out / f"{name}.dot"
        written.append(write_with(dot_path, lambda tmp, text=text: Path(tmp).write_text(text)))
        svg_path = out / f"{name}.svg"
        written.append(write_with(svg_path, lambda tmp, src=dot_path: subprocess.run(
            [dot, "-Tsvg", str(src), "-o", tmp], check=True)))
    return written


@command
def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output folder")
    args = parser.parse_args(argv)
    for path in render(args.out):
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
