"""MkDocs hook: serves the diagrams' committed renderings (diagrams/*.svg, which aerobat-render-diagrams writes
and `--check` checks) at diagrams/ on the site, from where they are, so that the pages show the files the
program wrote and no copy of them can go stale."""

from pathlib import Path

from mkdocs.structure.files import File

DIAGRAMS = Path(__file__).resolve().parent.parent / "diagrams"


def on_files(files, config):
    for svg in sorted(DIAGRAMS.glob("*.svg")):
        files.append(File.generated(config, f"diagrams/{svg.name}", abs_src_path=str(svg)))
    return files
