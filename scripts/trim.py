"""Finds the flights the banking turn starts from and writes them as versioned data.

    aerobat-trim [--scenario scenarios/banking_turn.yaml] [--out aerobat_drake/models/trim.json]
                 [--model-out aerobat_drake/models/flap_cycle_model.json]
    aerobat-trim --orbits [SCENARIO ...]

Two trims of the scenario's robot (aerodynamics, masses, flapping frequency), both deterministic:

1. the cycle-averaged trim (aerobat_drake.flight.trim.trim): the gait prescribed on a body in steady flight at
   `trim.pitch` (the paper's −10°), level flight with the most stroke left on every regulator;
2. the free robot's level periodic flight (aerobat_drake.flight.flap_cycle.level_flight_trim): the whole cascade
   with its body free, over the flapping frequency (inside `generator.frequency_range`) and the lengths:
   the state that repeats every wing beat, climb 0, the lengths as near mid-stroke as level flight allows,
   searched from the periodic flight at `trim.free_flight_lengths`; and the flap-cycle map linearised
   there, with the frequency an input and the altitude gain (the cycle MPC's model, `--model-out`).

The scenario's default initial condition is the free flight's state at a cycle's start (with its Wagner
lag states), its default frequency that flight's, and its default pitch reference that flight's mean
pitch. For the free robot it also tabulates the periodic flights with the level flight's lengths held
over the frequency (POWER_FREQUENCIES): mean pitch, speed, climb rate and the crank motor's power.

With --orbits it flies only the periodic orbits that the scenarios' diagrams read (the cascade's inner loop
and the cycle-start estimator track the periodic flight's own within-cycle swing;
aerobat_drake.flight.periodic_orbit), each in every fidelity profile, and writes them into
aerobat_drake/models/periodic_orbits.json beside those there: by default those of every shipped scenario
that reads one. Run it after a trim: an orbit is stamped with its robot and start, and a scenario whose
orbit is not on file is refused when it loads.

For a scenario on the pitch or the two-axis stand (`plant: {mount: pitch_gimbal}` or `two_axis_gimbal`,
scenarios/pitch_gimbal.yaml, scenarios/two_axis_gimbal.yaml) the second step is the stand's periodic
flight at `trim.pitch` in the scenario's stream instead
(aerobat_drake.flight.flap_cycle.stand_flight_trim: the three lengths nearest mid-stroke that hold it), written
under "stand_flight", with its own flap-cycle model.
"""

import argparse
import dataclasses
import math
from pathlib import Path

import numpy as np

from aerobat_drake.config import ConfigError
from aerobat_drake.diagram import build_diagram, fly_periodic_orbit
from aerobat_drake.flight.flap_cycle import FlapCycleMap, flights_over_frequency, level_flight_trim, stand_flight_trim
from aerobat_drake.flight.flap_cycle_model import DEFAULT_FLAP_CYCLE_MODEL_FILE, FlapCycleModel
from aerobat_drake.flight.periodic_orbit import ORBITS_FILE, orbit_key, orbit_scenario, write_orbits
from aerobat_drake.flight.trim import trim
from aerobat_drake.flight.trim_file import TRIM_FILE
from aerobat_drake.io import write_json_atomically
from aerobat_drake.scenario import FIDELITY_PROFILES, SCENARIO_DIRECTORY, load_scenario, with_fidelity
from aerobat_drake_scripts.cli import command

POWER_FREQUENCIES = (8.0, 9.0, 10.0, 11.0, 12.0, 13.0, 14.0)
"""The frequencies of the motor's power table (the level flight's lengths held), Hz."""


@command
def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path, default=None, help="scenario YAML (default: the code's defaults)")
    parser.add_argument("--out", type=Path, default=TRIM_FILE, help="trim JSON file to write")
    parser.add_argument("--model-out", type=Path, default=DEFAULT_FLAP_CYCLE_MODEL_FILE,
                        help="flap-cycle model JSON file to write")
    parser.add_argument("--orbits", nargs="*", type=Path, default=None, metavar="SCENARIO",
                        help="only fly the periodic orbits the scenarios read (default: every shipped scenario's) "
                             f"and write them into {ORBITS_FILE}")
    args = parser.parse_args(argv)
    if args.orbits is not None:
        write_periodic_orbits(args.orbits or sorted(SCENARIO_DIRECTORY.glob("*.yaml")))
        return
    scenario = load_scenario(args.scenario)
    result = trim(scenario.aero, scenario.plant.model, scenario.trim.frequency, scenario.trim.pitch,
                  scenario.trim)
    print(f"cycle-averaged trim: U = {result.speed:.3f} m/s, pitch = {math.degrees(result.pitch):+.2f} deg "
          f"(positive nose down), lengths = {[round(v * 1e3, 3) for v in result.regulator_lengths]} mm; residuals "
          f"[thrust/W, lift/W - 1, M/(W c)] = {[round(r, 4) for r in result.residuals]}; "
          f"{'trimmed' if result.trimmed else 'NOT trimmed'}")

    free = dataclasses.replace(scenario, control=False, initial=dataclasses.replace(
        scenario.initial, wagner_states=[]))
    if scenario.plant.mount == "free":  # the level flight's search starts at the trim's frequency
        free = dataclasses.replace(free, generator=dataclasses.replace(scenario.generator,
                                                                       frequency=scenario.trim.frequency))
    lower, upper = scenario.regulators.stroke_limits()
    stand = scenario.plant.mount in ("pitch_gimbal", "two_axis_gimbal")
    if stand:
        flight, jacobians = stand_flight_trim(build_diagram(free), scenario.trim.pitch, result.regulator_lengths,
                                              lower[:3], upper[:3])
    elif scenario.plant.mount == "free":
        flight, jacobians = level_flight_trim(build_diagram(free), scenario.trim.free_flight_lengths, result.speed,
                                              result.pitch, lower[:3], upper[:3], scenario.generator.frequency_range,
                                              throttle_headroom=scenario.trim.throttle_headroom)
    else:
        raise ConfigError(f"scenario.plant.mount = {scenario.plant.mount!r}: aerobat-trim trims a free robot or "
                          "one on the pitch or two-axis stand")
    lengths = flight.regulator_lengths
    frequency = flight.frequency if flight.frequency is not None else scenario.generator.frequency
    A = jacobians.A[:8]
    throttle = {} if stand else {
        "frequency": frequency, "altitude_A": jacobians.A[8], "altitude_B_held": jacobians.B_held[8],
        "altitude_B_step": jacobians.B_step[8], "altitude_change": float(flight.mean_velocity[2] / frequency)}
    model = FlapCycleModel(A=A, B_held=jacobians.B_held[:8], B_step=jacobians.B_step[:8], state=flight.state,
                           lengths=np.tile(lengths, 2), mean_pitch=flight.mean_pitch, mean_velocity=flight.mean_velocity,
                           period=1.0 / frequency, lengths_min=lower, lengths_max=upper,
                           metadata={"generated_by": "aerobat-trim (scripts/trim.py)",
                                     "derivation": "central differences of one flap cycle of the full model "
                                                   "(aerobat_drake.flight.flap_cycle.linearize) at its periodic flight",
                                     "eigenvalue_magnitudes": sorted(np.abs(np.linalg.eigvals(A)).tolist())[::-1]},
                           **throttle)
    model.to_json(args.model_out)
    data = dataclasses.asdict(result)
    data["high_alpha_model"] = scenario.aero.high_alpha_model
    margins = np.minimum(lengths - lower[:3], upper[:3] - lengths) / (upper[:3] - lower[:3])
    data["stand_flight" if stand else "free_flight"] = {
        "state": flight.state.tolist(), "state_names": ["roll", "pitch", "wx_B", "wy_B", "wz_B", "vx", "vy", "vz"],
        "regulator_lengths": flight.regulator_lengths.tolist(), "wagner_states": flight.xi.tolist(),
        "frequency": frequency, "mean_pitch": flight.mean_pitch, "mean_velocity": flight.mean_velocity.tolist(),
        "pitch_range": list(flight.pitch_range), "periodicity_residuals": flight.residuals.tolist(),
        "stroke_margins": margins.tolist(), "level": bool(abs(flight.mean_velocity[2]) <= 0.02),
    }
    if not stand:
        cycle_map = FlapCycleMap(build_diagram(free))
        data["free_flight"]["over_frequency"] = rows = flights_over_frequency(cycle_map, flight, POWER_FREQUENCIES)
        print("the level flight's lengths held, over the frequency:")
        for row in rows:
            print(f"  {row['frequency_hz']:5.1f} Hz: mean pitch {math.degrees(row['mean_pitch']):+6.2f} deg, speed "
                  f"{row['speed_mps']:.3f} m/s, climb {row['climb_rate_mps']:+.3f} m/s, motor {row['motor_power_w']:.2f} W")
    write_json_atomically(args.out, data)
    v = flight.mean_velocity
    print(f"{'stand' if stand else 'free'} flight: {frequency:.3f} Hz, lengths {[round(float(v) * 1e3, 3) for v in lengths]} mm "
          f"(stroke margins {[round(float(m), 3) for m in margins]}), mean pitch {math.degrees(flight.mean_pitch):+.2f} deg, "
          f"speed {math.hypot(v[0], v[1]):.3f} m/s, "
          f"climb {v[2]:+.3f} m/s, pitch swing [{math.degrees(flight.pitch_range[0]):.1f}, "
          f"{math.degrees(flight.pitch_range[1]):.1f}] deg; map eigenvalues |λ| "
          f"{[round(e, 3) for e in model.metadata['eigenvalue_magnitudes']]}")
    print(f"wrote {args.out} and {args.model_out}")


def write_periodic_orbits(files) -> None:
    """Flies the periodic orbits that each scenario file in `files` reads, in every fidelity profile, and writes
    them into ORBITS_FILE."""
    orbits = {}
    for filename in files:
        loaded = load_scenario(filename, check_orbits=False)
        for profile in FIDELITY_PROFILES:
            scenario = with_fidelity(loaded, profile, check_orbits=False)
            for field, samples in scenario.periodic_orbits().items():
                if orbit_key(orbit_scenario(scenario, samples)) not in orbits:
                    orbit = fly_periodic_orbit(scenario, samples)
                    orbits[orbit.key] = orbit
                    print(f"{filename} ({profile}): {field}'s orbit, {samples} samples per {orbit.period:.4g} s cycle")
    print(f"wrote {write_orbits(orbits.values())}: {len(orbits)} orbits")


if __name__ == "__main__":
    main()
