"""Flaps the Aerobat with its regulators held and plots the shoulder and elbow angles.

    aerobat-flap [--scenario scenarios/flapping.yaml] [--duration 1.0] [--out results/flapping]

Writes into the output folder: wing_angles.png, logs.npz (time, plant state, regulator state) and
metrics.json (loop-closure gap, joint ranges, wall time).
"""

import argparse
import json
import math
from pathlib import Path

from aerobat_drake.diagram import build_diagram, simulate
from aerobat_drake.io import write_json_atomically, write_npz_atomically
from aerobat_drake.outputs.plotting import plot_wing_angles
from aerobat_drake.scenario import load_scenario
from aerobat_drake_scripts.cli import command

DEFAULT_SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "flapping.yaml"


@command
def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path, default=None,
                        help="scenario YAML (default: the built-in flapping scenario, body welded)")
    parser.add_argument("--duration", type=float, default=None, help="simulated time, s (default: the scenario's)")
    parser.add_argument("--out", type=Path, default=Path("results/flapping"), help="output folder")
    args = parser.parse_args(argv)
    if args.scenario is not None:
        scenario = load_scenario(args.scenario)
    elif DEFAULT_SCENARIO.exists():
        scenario = load_scenario(DEFAULT_SCENARIO)
    else:
        scenario = load_scenario(data="{plant: {mount: welded}, aerodynamics: false, control: false, duration: 1.0}")
    if args.duration is not None:
        scenario.duration = args.duration
    handles = build_diagram(scenario)
    result = simulate(handles)
    context = result.simulator.get_context()
    plant_log = handles.loggers["plant_state"].FindLog(context)
    regulator_log = handles.loggers["regulator_state"].FindLog(context)
    times = plant_log.sample_times()
    angles = handles.aerobat.wing_angle_history(plant_log.data())
    args.out.mkdir(parents=True, exist_ok=True)
    plot_wing_angles(times, angles, regulator_log.data()[:6].T, args.out / "wing_angles.png")
    write_npz_atomically(args.out / "logs.npz", time=times, plant_state=plant_log.data(),
                         regulator_state=regulator_log.data())
    metrics = {
        "duration_s": scenario.duration,
        "loop_closure_max_gap_m": handles.aerobat.max_loop_closure_gap(plant_log.data()),
        "shoulder_range_deg": [math.degrees(angles[:, 0].min()), math.degrees(angles[:, 0].max())],
        "elbow_range_deg": [math.degrees(angles[:, 1].min()), math.degrees(angles[:, 1].max())],
        "wall_s": result.wall_time,
        "realtime_factor": scenario.duration / result.wall_time,
    }
    write_json_atomically(args.out / "metrics.json", metrics)
    print(json.dumps(metrics, indent=2))
    print(f"wrote {args.out}/wing_angles.png, logs.npz, metrics.json")


if __name__ == "__main__":
    main()
