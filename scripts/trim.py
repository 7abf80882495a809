"""Finds the trimmed forward flight that the banking turn starts from, and writes it as versioned data.

    aerobat-trim [--scenario scenarios/banking_turn.yaml] [--out aerobat_drake/models/trim.json]

Runs aerobat_drake.trim.trim for the scenario's aerodynamics, masses and flapping frequency at its pitch
reference (the search is deterministic), prints the point and its residuals, and writes them to JSON; the
scenario's initial condition is taken from that file. If the model cannot fly level there, the file says
so (`trimmed: false`) and holds the point closest to trim.
"""

import argparse
import dataclasses
import json
import math
from pathlib import Path

from aerobat_drake.cli import command
from aerobat_drake.io import write_json_atomically
from aerobat_drake.scenario import load_scenario
from aerobat_drake.trim import TRIM_FILE, trim


@command
def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path, default=None, help="scenario YAML (default: the code's defaults)")
    parser.add_argument("--out", type=Path, default=TRIM_FILE, help="JSON file to write")
    args = parser.parse_args(argv)
    scenario = load_scenario(args.scenario)
    result = trim(scenario.aero, scenario.plant.model, scenario.generator.frequency, scenario.reference.initial_pitch,
                  scenario.trim)
    data = dataclasses.asdict(result)
    data["high_alpha_model"] = scenario.aero.high_alpha_model
    write_json_atomically(args.out, data)
    print(json.dumps(data, indent=2))
    print(f"U = {result.speed:.3f} m/s, pitch = {math.degrees(result.pitch):+.2f} deg (positive nose down), "
          f"lengths = {[round(v * 1e3, 3) for v in result.regulator_lengths]} mm; residuals "
          f"[thrust/W, lift/W - 1, M/(W c)] = {[round(r, 4) for r in result.residuals]}; "
          f"{'trimmed' if result.trimmed else 'NOT trimmed: the model cannot fly level here'}")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
