"""Identifies the collocation controller's prediction model from the full model and writes its data file.

The moment map's coefficients, the robot's inertia and the trim point come from the plant (kinematics,
masses) and the indicial aerodynamics (aerobat_drake.control.identification.identify); the run is deterministic.
Usage: python scripts/identify_prediction_model.py [--out PATH] [--trim TRIM_JSON | --speed M_PER_S
       --pitch-deg DEG | --free-flight] [--samples N] [--harmonics K]
With --trim (the file scripts/trim.py writes) the map is expanded about that flight: its speed, pitch
and regulator lengths; otherwise about level flight at --speed and --pitch-deg with the linkage's nominal
lengths. With --free-flight the cascade's inner model (default --out: models/free_flight_prediction_model.json)
is identified about the default scenario's free flight (the `free_flight` of models/trim.json: its lengths,
cycle-mean velocity and pitch, its flapping frequency), made a deviation model about that flight's own
within-cycle history (identification.orbit_deviation_model), and checked against the free robot over one
cycle (identification.flight_validation_error).
"""

import argparse
import json
import math
from pathlib import Path

from aerobat_drake.config import ConfigError
from aerobat_drake.control import DEFAULT_MODEL_FILE
from aerobat_drake.control.cascade import DEFAULT_CASCADE_MODEL_FILE
from aerobat_drake.control.identification import (
    FullModelMoments,
    IdentificationConfig,
    flight_validation_error,
    identify,
    orbit_deviation_model,
)
from aerobat_drake_scripts.cli import command


def read_trim(path: Path) -> dict:
    """The trim file that scripts/trim.py writes, checked for what identification takes from it: `speed`
    (m/s) and `pitch` (rad), numbers, and `regulator_lengths`, three numbers (m).

    Raises:
        ConfigError: naming the file and the entry that is missing or mistyped, or where the JSON does not
            parse.
    """
    try:
        trim = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ConfigError(f"the JSON in {path} does not parse: {e}") from None
    if not isinstance(trim, dict):
        raise ConfigError(f"trim = {trim!r} is invalid: must be a JSON object with speed, pitch and "
                          f"regulator_lengths in {path}")

    def is_number(value) -> bool:
        return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)

    for key, allowed, ok in (("speed", "a number", is_number), ("pitch", "a number", is_number),
                             ("regulator_lengths", "a list of 3 numbers",
                              lambda v: isinstance(v, list) and len(v) == 3 and all(map(is_number, v)))):
        if key not in trim:
            raise ConfigError(f"trim.{key} is missing in {path}")
        if not ok(trim[key]):
            raise ConfigError(f"trim.{key} = {trim[key]!r} is invalid: must be {allowed} in {path}")
    return trim


@command
def main(argv=None) -> None:
    defaults = IdentificationConfig()
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None,
                        help=f"model JSON file to write (default {DEFAULT_MODEL_FILE.name}; with --free-flight "
                             f"{DEFAULT_CASCADE_MODEL_FILE.name}, in aerobat_drake/models)")
    parser.add_argument("--trim", type=Path, default=None, help="trim JSON (speed, pitch, regulator_lengths)")
    parser.add_argument("--speed", type=float, default=defaults.forward_speed, help="forward speed, m/s")
    parser.add_argument("--pitch-deg", type=float, default=math.degrees(defaults.pitch), help="body pitch, deg")
    parser.add_argument("--samples", type=int, default=defaults.samples_per_cycle, help="samples per crank cycle")
    parser.add_argument("--harmonics", type=int, default=defaults.harmonics, help="Fourier harmonics K")
    parser.add_argument("--free-flight", action="store_true",
                        help="about the default scenario's free flight, anchored to its within-cycle history")
    args = parser.parse_args(argv)
    if args.free_flight and args.trim is not None:
        raise ConfigError("--free-flight and --trim are exclusive: the free flight is the default scenario's")
    config = IdentificationConfig(forward_speed=args.speed, pitch=math.radians(args.pitch_deg),
                                  samples_per_cycle=args.samples, harmonics=args.harmonics)
    out = args.out or (DEFAULT_CASCADE_MODEL_FILE if args.free_flight else DEFAULT_MODEL_FILE)
    if args.free_flight:
        identify_free_flight(config, out)
        return
    if args.trim is not None:
        trim = read_trim(args.trim)
        config.forward_speed, config.pitch = float(trim["speed"]), float(trim["pitch"])
        config.regulator_lengths = [float(v) for v in trim["regulator_lengths"]]
        print(f"expanding about the trim in {args.trim} ({'trimmed' if trim.get('trimmed') else 'NOT trimmed'})")
    try:
        config.validate("identification")
    except ValueError as e:  # the checks of samples_per_cycle and harmonics raise a plain ValueError
        raise ConfigError(str(e)) from None
    model, metadata = identify(FullModelMoments(config=config))
    model.to_json(out)
    report(model, metadata, out)


def report(model, metadata: dict, out: Path) -> None:
    """Prints what was written: the fit, the one-cycle validation, the inertia."""
    fit, validation = metadata["fit"], metadata["validation"]
    print(f"wrote {out}")
    print(f"fit rms residual / rms moment (x, y, z): "
          f"{[round(r / m, 4) if m > 0 else 0.0 for r, m in zip(fit['rms_residual_Nm'], fit['rms_moment_Nm'])]}")
    print(f"one-cycle validation rms error (N·m): {[f'{e:.3e}' for e in validation['rms_error_Nm']]}, "
          f"relative {[round(r, 4) for r in validation['relative_rms_error']]}")
    print(f"inertia about the CoM in B (kg·m²) diagonal: {[f'{model.inertia[i, i]:.3e}' for i in range(3)]}")

    if "flight_validation" in metadata:
        flight = metadata["flight_validation"]
        print(f"one cycle of the free flight, predicted deviation's rms error / rms deviation "
              f"({', '.join(flight['quantities'])}): {[round(r, 4) for r in flight['relative_rms_error']]}")


def identify_free_flight(config: IdentificationConfig, out: Path) -> None:
    """Identifies the cascade's inner model about the default scenario's free flight (module docstring)."""
    from aerobat_drake.diagram import fly_periodic_orbit
    from aerobat_drake.flight.trim_file import free_flight
    from aerobat_drake.scenario import Scenario

    def fly_cycle(scenario, samples, lengths):
        return fly_periodic_orbit(scenario, samples, lengths).history

    scenario = Scenario()
    flight = free_flight()
    config.forward_speed, config.climb_rate = float(flight["mean_velocity"][0]), float(flight["mean_velocity"][2])
    config.pitch = float(flight["mean_pitch"])
    config.regulator_lengths = [float(v) for v in flight["regulator_lengths"]]
    config.validate("identification")
    print(f"expanding about the free flight at {scenario.generator.frequency:.4g} Hz: "
          f"{config.forward_speed:.4g} m/s, pitch {math.degrees(config.pitch):.3g}°")
    sampler = FullModelMoments(scenario.regulators, scenario.generator, scenario.plant, scenario.aero, config)
    steady, metadata = identify(sampler)
    model, anchoring = orbit_deviation_model(steady, fly_cycle(scenario, 2 * config.samples_per_cycle,
                                                               steady.lengths_nominal))
    metadata.update(derivation=f"{sampler.derivation}; the zero-order moment anchored to the free flight's own "
                               f"within-cycle history (identification.orbit_deviation_model)",
                    generated_by="scripts/identify_prediction_model.py --free-flight",
                    anchoring=anchoring, flight_validation=flight_validation_error(model, scenario, fly_cycle))
    model.to_json(out, metadata)
    report(model, metadata, out)


if __name__ == "__main__":
    main()
