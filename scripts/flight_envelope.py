"""Can the Aerobat fly? One-cycle average aerodynamic force over forward speed and body pitch.

The wings follow the prescribed gait of kinematics.py (10 Hz crank, nominal regulators) while the body
moves at a fixed horizontal velocity U along world x with a fixed pitch (nose-up positive, degrees at
this edge only); there is no body rotation. For each high-α model of aero/indicial_aero.py the periodic response of
the Wagner states over one flap cycle is solved for the sampled gait (the trapezoidal rule on the system's
own A_ξ, B_ξ·y1 at the samples, and the periodic initial state from the monodromy matrix:
aerobat_drake.flight.trim.cycle_average), then the forces are averaged over the cycle:

    thrust  = mean force along the flight path (+x of W; negative: net drag)
    lift    = mean vertical force (+z of W), compared with the weight m·g (m = 23.67 g)
    pitch   = mean moment about the robot's centre of mass about body y, nose-up positive

    aerobat-flight-envelope [--out flight_envelope.json] [--samples 400]

Prints one table per lift law and planform layout and the conditions with thrust >= 0 and lift >= weight
(and those with thrust >= 0 and 0.9 <= lift/weight < 1); writes all the numbers as JSON (atomically).
The body moves steadily here: the free robot's body bobs with every wing beat, which costs it about a
third of this lift (docs/does_it_fly.md).
"""

import argparse
import dataclasses
import math
import time
from pathlib import Path

from aerobat_drake.aero.indicial_aero import AeroConfig
from aerobat_drake.aero.prescribed_motion import PrescribedFlapping
from aerobat_drake.flight.trim import GRAVITY, cycle_average
from aerobat_drake.io import write_json_atomically
from aerobat_drake.robot.model_file import ModelConfig
from aerobat_drake.robot.planform import WingPlanform
from aerobat_drake_scripts.cli import command

SPEEDS = [0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0]
PITCHES_DEG = [-30.0, -20.0, -10.0, 0.0, 10.0, 20.0, 30.0]

MODELS = {
    "normal_velocity": AeroConfig(high_alpha_model="normal_velocity"),
    "linear": AeroConfig(high_alpha_model="linear"),
    "limited_1.8": AeroConfig(high_alpha_model="limited", cl_max=1.8),
    "flat_plate_1.8": AeroConfig(high_alpha_model="flat_plate", cl_max=1.8),
    "flat_plate_pi": AeroConfig(high_alpha_model="flat_plate", cl_max=math.pi),
    "fitted_wagner": AeroConfig(high_alpha_model="fitted", lifting_line=False),
    "fitted_quasi_steady": AeroConfig(high_alpha_model="fitted", lifting_line=False, unsteady=False),
}
"""Lift laws: Wagner + lifting line unless named; every one with the drag fit and ρ = 1.225."""
LAYOUTS = ("reversed", "forward")
"""The wing planform layouts (planform.py), each law flown on each."""


def envelope_row(config: AeroConfig, speed: float, pitch_up_deg: float, motion: PrescribedFlapping) -> dict:
    """One condition of the table (nose-up pitch in degrees at this edge)."""
    average = cycle_average(config, motion, speed, -math.radians(pitch_up_deg))
    weight = ModelConfig().total_mass * GRAVITY
    return {
        "speed": speed, "pitch_up_deg": pitch_up_deg,
        "thrust_N": average.thrust,
        "lift_N": average.lift,
        "lift_over_weight": average.lift / weight,
        "side_force_N": average.side_force,
        "pitch_moment_nose_up_Nm": -average.pitch_moment,
        "peak_force_N": average.peak_force,
        "max_abs_alpha_deg": math.degrees(average.max_abs_alpha),
    }


def _table(rows: list[dict], key: str, scale: float, fmt: str) -> str:
    header = "  U m/s " + "".join(f"{p:>8.0f}" for p in PITCHES_DEG)
    lines = [header]
    for speed in SPEEDS:
        cells = {r["pitch_up_deg"]: r[key] for r in rows if r["speed"] == speed}
        lines.append(f"  {speed:5.1f} " + "".join(format(cells[p] * scale, fmt) for p in PITCHES_DEG))
    return "\n".join(lines)


@command
def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("flight_envelope.json"), help="JSON file to write")
    parser.add_argument("--samples", type=int, default=400, help="gait samples per flap cycle")
    parser.add_argument("--models", nargs="*", default=list(MODELS), choices=list(MODELS))
    parser.add_argument("--layouts", nargs="*", default=list(LAYOUTS), choices=list(LAYOUTS))
    parser.add_argument("--wing-plane-x", type=float, default=-0.042,
                        help="body x of the wing planes, m (sets the pitch moment, not the forces)")
    args = parser.parse_args(argv)
    if args.samples < 1:
        parser.error(f"--samples {args.samples} is invalid: must be >= 1")
    weight = ModelConfig().total_mass * GRAVITY
    results = {"weight_N": weight, "air_density": 1.225, "frequency_Hz": 10.0, "samples": args.samples,
               "wing_plane_x": args.wing_plane_x,
               "speeds": SPEEDS, "pitches_up_deg": PITCHES_DEG, "models": {}}
    for layout, law in ((layout, law) for layout in args.layouts for law in args.models):
        motion = PrescribedFlapping(samples=args.samples, model=ModelConfig(
            wing_plane_x=args.wing_plane_x, planform=WingPlanform(layout=layout)))
        config, name = MODELS[law], f"{law}/{layout}"
        start = time.perf_counter()
        rows = [envelope_row(config, u, p, motion) for u in SPEEDS for p in PITCHES_DEG]
        feasible = [r for r in rows if r["thrust_N"] >= 0.0 and r["lift_over_weight"] >= 1.0]
        nearly = [r for r in rows if r["thrust_N"] >= 0.0 and 0.9 <= r["lift_over_weight"] < 1.0]
        results["models"][name] = {"config": dataclasses.asdict(config), "layout": layout,
                                   "rows": rows, "feasible": feasible, "thrust_with_lift_over_0.9_weight": nearly}
        print(f"\n=== {name}  ({time.perf_counter() - start:.1f} s)")
        print(" thrust along the flight path, mN (negative = net drag); columns: pitch nose-up, deg")
        print(_table(rows, "thrust_N", 1e3, "8.1f"))
        print(" lift / weight")
        print(_table(rows, "lift_over_weight", 1.0, "8.2f"))
        print(" pitch moment about the CoM, mN·m (nose-up positive)")
        print(_table(rows, "pitch_moment_nose_up_Nm", 1e3, "8.2f"))
        best = max(rows, key=lambda r: r["thrust_N"] if r["lift_over_weight"] >= 1.0 else -math.inf)
        if feasible:
            print(f" thrust >= 0 with lift >= weight at {len(feasible)} of {len(rows)} conditions: " + ", ".join(
                f"(U {r['speed']}, pitch {r['pitch_up_deg']:+.0f}°: T {r['thrust_N'] * 1e3:+.1f} mN, "
                f"L/W {r['lift_over_weight']:.2f})" for r in feasible))
        elif best["lift_over_weight"] >= 1.0:
            print(f" no condition has thrust >= 0 with lift >= weight; least drag with lift >= weight: "
                  f"U {best['speed']}, pitch {best['pitch_up_deg']:+.0f}°, T {best['thrust_N'] * 1e3:+.1f} mN")
        else:
            print(" no condition has lift >= weight")
        if nearly:
            print(" thrust >= 0 with 0.9 <= lift/weight < 1 at: " + ", ".join(
                f"(U {r['speed']}, pitch {r['pitch_up_deg']:+.0f}°: T {r['thrust_N'] * 1e3:+.1f} mN, "
                f"L/W {r['lift_over_weight']:.2f})" for r in nearly))
    write_json_atomically(args.out, results)
    print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
