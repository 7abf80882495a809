"""Rewrites aerobat_drake/models/aerobat.sdf and its membrane meshes from the reference geometry."""

from aerobat_drake.robot.model_file import write_model_files
from aerobat_drake_scripts.cli import command


@command
def main() -> None:
    for path in write_model_files():
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
