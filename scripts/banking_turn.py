"""The paper's banking turn: the whole cascade in one diagram, with metrics, figures and a 3-D replay.

    aerobat-banking-turn [--scenario scenarios/banking_turn.yaml] [--duration 5.0] [--out results/banking_turn]

Without --scenario it runs the code's defaults, which are the paper's banking turn (the same values as
scenarios/banking_turn.yaml); any scenario runs (without a controller, without aerodynamics, any mount).
Writes into the output folder:

    metrics.json           the run's metrics (angles in degrees; docs/results.md); those that need the
                           controller (roll error against the reference, `mpc`) are null without one
    logs.npz               every logged signal (time in `time_<name>`, samples in `<name>`, columns = time)
    top_view.png           the horizontal trajectory with the robot drawn at intervals (and the path to
                           follow, with a scenario's path)
    path_tracking.png      with a path: the cross-track error, the altitude against the path's and the
                           roll against the guidance's command, over time
    states.png             position and orientation (against the references, with a controller)
    wing_angles.png        shoulder and elbow angles and the regulator lengths, left against right
    frontal_before_bank.png, frontal_during_bank.png   frontal views with the aerodynamic force arrows
    vorticity_before_bank.png, vorticity_during_bank.png   wake vorticity near the wing tips over a cycle
                           (these four with aerodynamics, for each cycle that the run lasts through)
    replay.html            a self-contained Meshcat replay with the force arrows, its camera on the body
                           (visualization.camera: follow, the default, or frame_path)
"""

import argparse
import json
from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat, MeshcatParams

from aerobat_drake.aero.wake import WakeHistory
from aerobat_drake.diagram import build_diagram, simulate
from aerobat_drake.io import write_json_atomically, write_npz_atomically
from aerobat_drake.outputs.metrics import run_metrics
from aerobat_drake.outputs.plotting import (
    plot_frontal_snapshots,
    plot_path_tracking,
    plot_states,
    plot_top_view,
    plot_vorticity_phase_maps,
    plot_wing_angles,
)
from aerobat_drake.outputs.replay import save_replay
from aerobat_drake.scenario import load_scenario
from aerobat_drake_scripts.cli import command


@command
def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path, default=None, help="scenario YAML (default: the paper's banking turn)")
    parser.add_argument("--duration", type=float, default=None, help="simulated time, s (default: the scenario's)")
    parser.add_argument("--out", type=Path, default=Path("results/banking_turn"), help="output folder")
    parser.add_argument("--no-replay", action="store_true", help="skip the Meshcat replay")
    args = parser.parse_args(argv)
    scenario = load_scenario(args.scenario)
    if args.duration is not None:
        scenario.duration = args.duration
    meshcat = None if args.no_replay else Meshcat(MeshcatParams(host="localhost", port=0))
    handles = build_diagram(scenario, meshcat=meshcat)
    logs, metrics = run_metrics(handles, simulate(handles, progress=True))
    args.out.mkdir(parents=True, exist_ok=True)
    write_json_atomically(args.out / "metrics.json", metrics)
    arrays = {}
    for name, log in logs.items():
        arrays[name], arrays[f"time_{name}"] = log.data(), log.sample_times()
    write_npz_atomically(args.out / "logs.npz", **arrays)

    t = logs["plant_state"].sample_times()
    body = handles.aerobat.body_history(logs["plant_state"].data())
    reference = logs.get("reference")  # only with a controller
    geometry = scenario.path.geometry() if scenario.path is not None else None
    path_W = geometry.sample() if geometry is not None else None
    plot_top_view(t, body.p_WB, body.roll_pitch_yaw, path=args.out / "top_view.png", path_W=path_W)
    if geometry is not None:
        progress, cross_track = geometry.track(body.p_WB)
        plot_path_tracking(t, cross_track, body.p_WB[:, 2], geometry.altitude(progress),
                           body.roll_pitch_yaw[:, 0], reference.sample_times(), reference.data().T,
                           scenario.path.guidance.bank_limit, metrics["path"]["capture_time_s"],
                           path=args.out / "path_tracking.png")
    plot_states(t, body.p_WB, body.roll_pitch_yaw, path=args.out / "states.png",
                references=None if reference is None else (reference.sample_times(), *reference.data()))
    plot_wing_angles(t, handles.aerobat.wing_angle_history(logs["plant_state"].data()),
                     logs["regulator_state"].data()[:6].T, path=args.out / "wing_angles.png")
    if handles.aero is not None:  # the frontal views and vorticity maps draw the aerodynamics' logs
        plot_aero_figures(scenario, handles, logs, t, body, args.out)
    if meshcat is not None:
        save_replay(meshcat, handles.visualizers, args.out / "replay.html", trail_W=body.p_WB, trail_times=t,
                    path_W=path_W)
    print(json.dumps(metrics, indent=2))
    print(f"wrote {args.out}/")


def plot_aero_figures(scenario, handles, logs, t, body, out: Path) -> None:
    """frontal_*.png and vorticity_*.png for one flap cycle before the bank and one during it (each one
    only if the run lasts through that cycle)."""
    period = 1.0 / scenario.generator.frequency
    bank_start = scenario.reference.roll_steps[1][0] if len(scenario.reference.roll_steps) > 1 else 0.0
    phases = {"before_bank": max(0.0, bank_start - 2 * period), "during_bank": bank_start + 10 * period}
    wake = WakeHistory.from_log(logs["strip_circulation"].sample_times(), logs["strip_circulation"].data(),
                                logs["strip_bound_vortex_W"].data(), np.asarray(scenario.wind, dtype=float), 8,
                                body.p_WB.T, bound_vortex_sense=handles.aero.bound_vortex_sense)
    vmax = None
    for name, start in phases.items():
        if start + period > t[-1]:
            continue
        plot_frontal_snapshots(t, logs["strip_bound_vortex_W"].data().T, logs["strip_force_W"].data().T, body.p_WB,
                               body.roll_pitch_yaw, start + period * np.arange(8) / 8,
                               path=out / f"frontal_{name}.png")
        figure = plot_vorticity_phase_maps(wake, start, out / f"vorticity_{name}.png", period=period, vmax=vmax)
        vmax = vmax or figure.axes[0].collections[0].norm.vmax  # the same colour scale for both cycles


if __name__ == "__main__":
    main()
