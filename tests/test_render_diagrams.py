"""The committed diagram renderings are those of the current code, and rendering them is repeatable."""

import xml.etree.ElementTree as ElementTree

from aerobat_drake.diagram import build_diagram
from aerobat_drake.outputs.graphs import DIAGRAMS_DIRECTORY, check, render, stable_graphviz
from aerobat_drake.scenario import Scenario
from aerobat_drake_scripts.render_diagrams import rendered_graphs


def test_the_committed_diagrams_are_those_the_code_builds():
    assert check(rendered_graphs(), DIAGRAMS_DIRECTORY) == [], "run aerobat-render-diagrams"


def test_a_graph_is_the_same_text_whatever_the_system_ids_and_the_connections_order():
    first = build_diagram(Scenario(duration=0.01)).diagram.GetGraphvizString(max_depth=1)
    second = build_diagram(Scenario(duration=0.01)).diagram.GetGraphvizString(max_depth=1)
    assert first != second  # the ids of the second diagram's systems are others
    lines = second.splitlines()
    edges = [i for i, line in enumerate(lines) if " -> " in line]
    lines[edges[0]], lines[edges[-1]] = lines[edges[-1]], lines[edges[0]]
    assert stable_graphviz(first) == stable_graphviz("\n".join(lines))


def test_render_writes_each_graph_and_its_svg_and_check_sees_a_stale_one(tmp_path):
    graphs = rendered_graphs()
    written = render(graphs, tmp_path)
    assert check(graphs, tmp_path) == []
    top = (tmp_path / "aerobat.dot").read_text()
    for system in ("aerobat_plant", "aero", "controller", "regulators", "generator", "reference", "body_sensor"):
        assert f"name={system}" in top
    for path in written:
        if path.suffix == ".svg":
            assert ElementTree.parse(path).getroot().tag.endswith("svg")
    (tmp_path / "generator.dot").write_text("digraph {}\n")
    (tmp_path / "old_system.dot").write_text("digraph {}\n")
    problems = check(graphs, tmp_path)
    assert any("generator.dot differs" in p for p in problems) and any("old_system.dot is not" in p for p in problems)
