"""Can the Aerobat fly? One-cycle average aerodynamic force over forward speed and body pitch.

The wings follow the prescribed gait of kinematics.py (10 Hz crank, nominal regulators) while the body
moves at a fixed horizontal velocity U along world x with a fixed pitch (nose-up positive, degrees at
this edge only); there is no body rotation. For each high-α model of aero.py the periodic response of
the Wagner states over one flap cycle is solved exactly for the sampled gait (ξ_{k+1} = Φ_k ξ_k + γ_k
with the zero-order-hold exponential of the system's own A_ξ, B_ξ·y1 over each sample interval, and the
periodic initial state from the monodromy matrix), then the forces are averaged over the cycle:

    thrust  = mean force along the flight path (+x of W; negative: net drag)
    lift    = mean vertical force (+z of W), compared with the weight m·g (m = 23.67 g)
    pitch   = mean moment about the robot's centre of mass about body y, nose-up positive

    python scripts/flight_envelope.py [--output flight_envelope.json] [--samples 400]

Prints one table per model and the conditions with thrust >= 0 and lift >= weight (and those with
thrust >= 0 and 0.9 <= lift/weight < 1); writes all the numbers as JSON (atomically).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import tempfile
import time

import numpy as np
import scipy.linalg
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.math import SpatialVelocity

from aerobat_drake.aero import (ROBOT_BODY_INDEX, AeroConfig, IndicialAero, PrescribedFlapping,
                                robot_strip_geometry)
from aerobat_drake.model_file import ModelConfig

GRAVITY = 9.81
SPEEDS = [0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0]
PITCHES_DEG = [-30.0, -20.0, -10.0, 0.0, 10.0, 20.0, 30.0]

MODELS = {
    "linear": AeroConfig(high_alpha_model="linear"),
    "limited_1.8": AeroConfig(high_alpha_model="limited", cl_max=1.8),
    "flat_plate_1.8": AeroConfig(high_alpha_model="flat_plate", cl_max=1.8),
    "flat_plate_pi": AeroConfig(high_alpha_model="flat_plate", cl_max=math.pi),
    "fitted_wagner": AeroConfig(high_alpha_model="fitted", lifting_line=False),
    "fitted_quasi_steady": AeroConfig(high_alpha_model="fitted", lifting_line=False, unsteady=False),
}
"""Model variants: Wagner + lifting line unless named; every one with the drag fit and ρ = 1.225."""


def cycle_average(config: AeroConfig, speed: float, pitch_up_deg: float, motion: PrescribedFlapping) -> dict:
    """Cycle-averaged force (W) and moment (B, about the CoM) of the periodic response at the gait samples
    of `motion` (its body pose and velocity are set here), and extremes."""
    X_WB0 = RigidTransform(RotationMatrix.MakeYRotation(-math.radians(pitch_up_deg)), np.zeros(3))
    motion.X_WB0, motion.V_WB = X_WB0, SpatialVelocity(np.zeros(3), [speed, 0.0, 0.0])
    samples = len(motion.sample_times)
    aero = IndicialAero(robot_strip_geometry(config.strips, ROBOT_BODY_INDEX), config, motion.mass_model)
    context = aero.CreateDefaultContext()
    n = 2 * aero.strips.count
    dt = motion.period / samples
    steps, inputs = [], []
    for t in motion.sample_times:
        context.SetTime(t)
        poses, velocities = motion(t)
        aero.get_body_poses_input_port().FixValue(context, poses)
        aero.get_body_spatial_velocities_input_port().FixValue(context, velocities)
        ss = aero.state_space(context)
        augmented = np.zeros((n + 1, n + 1))
        augmented[:n, :n] = ss.A
        augmented[:n, n] = ss.B @ ss.y1
        step = scipy.linalg.expm(augmented * dt)
        steps.append((step[:n, :n], step[:n, n]))
        inputs.append((poses, velocities))
    monodromy, particular = np.eye(n), np.zeros(n)
    for phi, gamma in steps:
        monodromy, particular = phi @ monodromy, phi @ particular + gamma
    xi = np.linalg.solve(np.eye(n) - monodromy, particular)
    R_WB = X_WB0.rotation().matrix()
    forces, moments, alphas = [], [], []
    for t, (poses, velocities), (phi, gamma) in zip(motion.sample_times, inputs, steps):
        context.SetTime(t)
        aero.get_body_poses_input_port().FixValue(context, poses)
        aero.get_body_spatial_velocities_input_port().FixValue(context, velocities)
        context.SetContinuousState(xi)
        forces.append(R_WB @ aero.get_total_force_output_port().Eval(context))
        moments.append(aero.get_total_moment_output_port().Eval(context))
        alphas.append(aero.get_strip_output_port("strip_angle_of_attack").Eval(context))
        xi = phi @ xi + gamma
    forces, moments = np.array(forces), np.array(moments)
    weight = ModelConfig().total_mass * GRAVITY
    return {
        "speed": speed, "pitch_up_deg": pitch_up_deg,
        "thrust_N": float(forces[:, 0].mean()),
        "lift_N": float(forces[:, 2].mean()),
        "lift_over_weight": float(forces[:, 2].mean() / weight),
        "side_force_N": float(forces[:, 1].mean()),
        "pitch_moment_nose_up_Nm": float(-moments[:, 1].mean()),
        "peak_force_N": float(np.linalg.norm(forces, axis=1).max()),
        "max_abs_alpha_deg": float(np.degrees(np.abs(np.array(alphas))).max()),
        "periodicity_residual": float(np.linalg.norm(xi - np.linalg.solve(np.eye(n) - monodromy, particular))),
    }


def _table(rows: list[dict], key: str, scale: float, fmt: str) -> str:
    header = "  U m/s " + "".join(f"{p:>8.0f}" for p in PITCHES_DEG)
    lines = [header]
    for speed in SPEEDS:
        cells = {r["pitch_up_deg"]: r[key] for r in rows if r["speed"] == speed}
        lines.append(f"  {speed:5.1f} " + "".join(format(cells[p] * scale, fmt) for p in PITCHES_DEG))
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--output", default="flight_envelope.json", help="JSON file to write")
    parser.add_argument("--samples", type=int, default=400, help="gait samples per flap cycle")
    parser.add_argument("--models", nargs="*", default=list(MODELS), choices=list(MODELS))
    parser.add_argument("--wing-plane-x", type=float, default=-0.042,
                        help="body x of the wing planes, m (sets the pitch moment, not the forces)")
    args = parser.parse_args()
    weight = ModelConfig().total_mass * GRAVITY
    results = {"weight_N": weight, "air_density": 1.225, "frequency_Hz": 10.0, "samples": args.samples,
               "wing_plane_x": args.wing_plane_x,
               "speeds": SPEEDS, "pitches_up_deg": PITCHES_DEG, "models": {}}
    motion = PrescribedFlapping(samples=args.samples, model=ModelConfig(wing_plane_x=args.wing_plane_x))
    for name in args.models:
        config = MODELS[name]
        start = time.perf_counter()
        rows = [cycle_average(config, u, p, motion) for u in SPEEDS for p in PITCHES_DEG]
        feasible = [r for r in rows if r["thrust_N"] >= 0.0 and r["lift_over_weight"] >= 1.0]
        nearly = [r for r in rows if r["thrust_N"] >= 0.0 and 0.9 <= r["lift_over_weight"] < 1.0]
        results["models"][name] = {"config": dataclasses.asdict(config) | {"strips": "default"},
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
    directory = os.path.dirname(os.path.abspath(args.output))
    with tempfile.NamedTemporaryFile("w", dir=directory, delete=False, suffix=".tmp") as f:
        json.dump(results, f, indent=1)
    os.replace(f.name, args.output)
    print(f"\nwrote {args.output}")


if __name__ == "__main__":
    main()
