"""Renders the diagrams' graphs into diagrams/ (.dot, and .svg through Graphviz), or checks the committed ones.

    aerobat-render-diagrams [--out diagrams] [--check]

Writes `aerobat.dot/.svg` (the default scenario's top-level diagram, one level deep) and one pair per
subsystem (the loggers aside), and those of the roll, pitch and two-axis stands' diagrams
(aerobat_drake.outputs.graphs): the same bytes on every run. With --check nothing is written: the program exits
with status 1, naming each committed diagram that differs from what the code builds (Graphviz is then not
needed).
"""

import argparse
import sys
from pathlib import Path

from aerobat_drake.diagram import build_diagram
from aerobat_drake.outputs.graphs import DIAGRAMS_DIRECTORY, RENDERED_SCENARIOS, check, diagram_graphs, render
from aerobat_drake.scenario import SCENARIO_DIRECTORY, Scenario, load_scenario
from aerobat_drake_scripts.cli import command, exit_with_error


def rendered_graphs() -> dict[str, str]:
    """The graphs of the diagrams the code builds for RENDERED_SCENARIOS (outputs.graphs.diagram_graphs)."""
    return diagram_graphs({suffix: build_diagram(Scenario() if filename is None else
                                                 load_scenario(SCENARIO_DIRECTORY / filename)).diagram
                           for suffix, filename in RENDERED_SCENARIOS.items()})


@command
def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DIAGRAMS_DIRECTORY, help="the diagrams' folder")
    parser.add_argument("--check", action="store_true",
                        help="compare the committed diagrams with the code's; exit 1 if any differs")
    args = parser.parse_args(argv)
    if args.check:
        problems = check(rendered_graphs(), args.out)
        for problem in problems:
            print(f"{problem}: run aerobat-render-diagrams", file=sys.stderr)
        if problems:
            raise SystemExit(1)
        print(f"the diagrams in {args.out} are those the code builds")
        return
    try:
        written = render(rendered_graphs(), args.out)
    except RuntimeError as e:  # Graphviz is missing
        exit_with_error(str(e))
    for path in written:
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
