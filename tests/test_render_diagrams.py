"""The committed diagram renderings are those of the current diagram."""

import re
import xml.etree.ElementTree as ElementTree
from pathlib import Path

from aerobat_drake_scripts.render_diagrams import DEFAULT_OUT, render


def normalised_lines(text: str) -> list[str]:
    """The graph's lines with Drake's process-dependent system ids replaced, in sorted order."""
    return sorted(re.sub(r"(cluster|s|_)\d+", r"\1#", line) for line in text.splitlines())


def test_rendered_diagrams_match_the_committed_ones(tmp_path):
    written = render(tmp_path)
    names = sorted(p.name for p in written)
    assert names == sorted(p.name for p in Path(DEFAULT_OUT).iterdir() if p.suffix in (".dot", ".svg")), \
        "run scripts/render_diagrams.py"
    for path in written:
        if path.suffix == ".dot":
            committed = (DEFAULT_OUT / path.name).read_text()
            assert normalised_lines(path.read_text()) == normalised_lines(committed), \
                f"{path.name} changed: run scripts/render_diagrams.py"
        else:
            assert ElementTree.parse(path).getroot().tag.endswith("svg")
    top = (tmp_path / "aerobat.dot").read_text()
    for system in ("aerobat_plant", "aero", "controller", "regulators", "generator", "reference", "body_sensor"):
        assert f"name={system}" in top
