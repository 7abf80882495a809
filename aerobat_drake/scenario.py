"""The Scenario: one YAML document that defines a run, and its loader.

Defaults are the paper's and the reference's values. `load_scenario` reports an unknown key, a wrong type
or an out-of-range value by its full path (e.g. ``scenario.plant.time_step``).

Four sections perturb a flight, all off by default: `disturbances` (a 1-cosine gust and Dryden turbulence
in the wind), `regulator_faults` (a stuck regulator, servos of another bandwidth), `sensor_noise` (on the
attitude and rates the controller sees) and `model_error` (mass, centre of mass, inertia and air density of
the plant against the controller's model).

Fidelity profiles: named sets of the settings that trade a flight's accuracy for its speed.

A scenario (or a campaign file) names its profile, ``fidelity: fast``; the profile's settings are a layer of
the scenario between the code's defaults and the file (scenario.load_scenario), so a file that also sets
one of them keeps its own value. `with_fidelity` applies a profile to a Scenario in Python.

    paper   the paper's 1e-4 s throughout (the code's defaults): the plant's step, Σ_Aero's lag states and
            forces stepped with every plant step, the logs at 1 kHz
    fast    the plant at 1.25e-4 s, Σ_Aero stepped every 1 ms (8 plant steps; its forces held between),
            the logs at 500 Hz: validated against `paper` on the default free flight, the roll stand and a
            gust flight (docs/performance.md; aerobat-benchmark --sections profiles)

The Wagner lags' fastest time constant is about 8 ms (the tip strip, c/(2U·0.3)) and a wing beat 100 ms, so
1 ms of Σ_Aero is resolved; the plant's step sets the linkage's and the body's first-order discretisation
error, which is why it moves less.
"""


import dataclasses
import math
from pathlib import Path

import numpy as np
import yaml
from pydrake.math import RollPitchYaw
from pydrake.systems.analysis import SimulatorConfig

from aerobat_drake.aero.indicial_aero import AeroConfig, plant_steps_per_update
from aerobat_drake.aero.wind import DisturbanceConfig, TurbulenceConfig
from aerobat_drake.config import (
    ConfigError,
    check_choice,
    check_length,
    check_positive,
    check_range,
    load_typed,
    named_file,
    parse_yaml,
    read_yaml_text,
    validate,
)
from aerobat_drake.control.cascade import Cascade
from aerobat_drake.control.choice import ControllerChoice
from aerobat_drake.control.cycle_mpc import CycleMPC
from aerobat_drake.control.guidance.paths import PathChoice
from aerobat_drake.control.reference import ReferenceConfig
from aerobat_drake.flight.periodic_orbit import periodic_history
from aerobat_drake.flight.trim import TrimConfig
from aerobat_drake.flight.trim_file import TRIM_FILE, free_flight
from aerobat_drake.outputs.replay import VisualizationConfig
from aerobat_drake.robot.generator import GeneratorConfig
from aerobat_drake.robot.kinematics import NOMINAL_REGULATOR_LENGTHS
from aerobat_drake.robot.plant import PlantConfig
from aerobat_drake.robot.regulators import RegulatorConfig, RegulatorFaultConfig
from aerobat_drake.sensing.body_sensor import SensorNoiseConfig
from aerobat_drake.sensing.imu import SensingConfig, cycle_filter_samples

SCENARIO_DIRECTORY = Path(__file__).resolve().parents[1] / "scenarios"
"""The shipped scenario files (in a checkout)."""

FIDELITY_PROFILES = {
    "paper": {"plant": {"time_step": 1.0e-4}, "aero": {"update_period": None}, "log_period": 1.0e-3},
    "fast": {"plant": {"time_step": 1.25e-4}, "aero": {"update_period": 1.0e-3}, "log_period": 2.0e-3},
}
"""Each profile's settings as scenario YAML data; "paper"'s are the code's defaults. Every profile sets the
same fields, so a profile over a scenario of another profile replaces all of its settings."""


def profile_layer(name: str) -> str:
    """The profile's settings as a YAML layer, with its name (``fidelity: <name>``).

    Raises:
        ConfigError: naming the profile if it is unknown.
    """
    check_choice("fidelity", name, FIDELITY_PROFILES)
    return yaml.safe_dump({**FIDELITY_PROFILES[name], "fidelity": name})


def with_fidelity(scenario, name: str, check_orbits: bool = True):
    """A copy of the Scenario `scenario` with the profile `name`'s settings over it (and its name); see
    `load_scenario` for `check_orbits`."""
    return load_scenario(data=profile_layer(name), defaults=scenario, check_orbits=check_orbits)


@dataclasses.dataclass
class InitialCondition:
    """The body's state at t = 0 (the wings start assembled at the generator's initial crank angle)."""

    position: list[float] = dataclasses.field(default_factory=lambda: [0.0, 0.0, 0.0])
    """p_WB, m."""
    roll_pitch_yaw: list[float] = dataclasses.field(default_factory=lambda: [0.0, 0.0, 0.0])
    """Body attitude as Drake RollPitchYaw of R_WB, rad (positive pitch = nose down: docs/model.md, Conventions)."""
    velocity: list[float] = dataclasses.field(default_factory=lambda: [0.0, 0.0, 0.0])
    """v_WB of the body origin, expressed in W, m/s."""
    angular_velocity: list[float] = dataclasses.field(default_factory=lambda: [0.0, 0.0, 0.0])
    """ω_WB expressed in W, rad/s."""
    regulator_lengths: list[float] = dataclasses.field(default_factory=lambda: list(np.tile(NOMINAL_REGULATOR_LENGTHS, 2)))
    """[left L3b, L5a, L5b, right L3b, L5a, L5b] at t = 0, m."""
    wagner_states: list[float] = dataclasses.field(default_factory=list)
    """Σ_Aero's lag states ξ at t = 0 (empty: zero, the flow starting from rest); a trimmed start takes the
    periodic response of its flight, so that the flow starts in step with the wings."""

    @classmethod
    def from_trim(cls, path: str | Path = TRIM_FILE) -> "InitialCondition":
        """The free robot's periodic flight that scripts/trim.py wrote, at the start of a wing beat: the body
        at the origin with that flight's attitude, angular velocity and velocity (heading along +x of W),
        the regulators at its lengths, the Wagner lag states at its periodic response."""
        flight = free_flight(path)
        x = np.asarray(flight["state"], dtype=float)
        R_WB = RollPitchYaw(x[0], x[1], 0.0).ToRotationMatrix().matrix()
        return cls(roll_pitch_yaw=[float(x[0]), float(x[1]), 0.0], velocity=[float(v) for v in x[5:8]],
                   angular_velocity=[float(v) for v in R_WB @ x[2:5]],
                   regulator_lengths=list(flight["regulator_lengths"]) * 2, wagner_states=list(flight["wagner_states"]))

    def validate(self, path: str) -> None:
        for name in ("position", "roll_pitch_yaw", "velocity", "angular_velocity"):
            check_length(f"{path}.{name}", getattr(self, name), 3)
        check_length(f"{path}.regulator_lengths", self.regulator_lengths, 6)
        if not all(math.isfinite(v) for v in self.wagner_states):
            raise ConfigError(f"{path}.wagner_states is invalid: every lag state must be a finite number")
        for k, angle in enumerate(self.roll_pitch_yaw):
            check_range(f"{path}.roll_pitch_yaw[{k}]", angle, -math.pi, math.pi)


@dataclasses.dataclass
class ModelErrorConfig:
    """How the flown plant differs from the model the controller was built on; none by default.

    The errors apply to the plant and the aerodynamics that `build_diagram` builds (`apply`); the controller
    keeps its shipped model (the cycle MPC's flap-cycle map, the collocation controller's prediction model),
    which knows nothing of them. The trimmed initial condition is the nominal robot's.
    """

    body_mass_offset: float = 0.0
    """Added to the body's mass, kg (its inertia about its centre of mass is left as it is)."""
    center_of_mass_offset: list[float] = dataclasses.field(default_factory=lambda: [0.0, 0.0, 0.0])
    """Added to the body's centre of mass in B (`ModelConfig.body_center_of_mass`), m."""
    inertia_scale: list[float] = dataclasses.field(default_factory=lambda: [1.0, 1.0, 1.0])
    """Factors of the body's principal moments of inertia about roll, pitch and yaw."""
    air_density_offset: float = 0.0
    """Added to the air density of the aerodynamics, kg/m³."""

    def validate(self, path: str) -> None:
        """(The offsets' results, a positive body mass and air density, are checked by `Scenario.validate`.)"""
        check_length(f"{path}.center_of_mass_offset", self.center_of_mass_offset, 3)
        check_length(f"{path}.inertia_scale", self.inertia_scale, 3)
        for k, factor in enumerate(self.inertia_scale):
            check_positive(f"{path}.inertia_scale[{k}]", factor)

    def apply(self, plant: PlantConfig, aero: AeroConfig) -> tuple[PlantConfig, AeroConfig]:
        """Copies of the plant's and the aerodynamics' configs with these errors in them."""
        model = plant.model
        model = dataclasses.replace(
            model, body_mass=model.body_mass + self.body_mass_offset,
            body_center_of_mass=[float(p + d) for p, d in zip(model.body_center_of_mass, self.center_of_mass_offset)],
            body_inertia=[float(moment * factor) for moment, factor in zip(model.body_inertia, self.inertia_scale)])
        return (dataclasses.replace(plant, model=model),
                dataclasses.replace(aero, air_density=aero.air_density + self.air_density_offset))


def generator_at_trim(path: str | Path = TRIM_FILE) -> GeneratorConfig:
    """The generator at the flapping frequency of the free flight in `path` (the paper's 10 Hz if the file
    gives none)."""
    return GeneratorConfig(frequency=float(free_flight(path).get("frequency", GeneratorConfig.frequency)))


def disturbances_at_trim(path: str | Path = TRIM_FILE) -> DisturbanceConfig:
    """No disturbance, and the turbulence's airspeed that of the free flight in `path`: |its mean velocity|,
    m/s (the airspeed of its flight in still air)."""
    return DisturbanceConfig(turbulence=TurbulenceConfig(
        airspeed=float(np.linalg.norm(free_flight(path)["mean_velocity"]))))


def reference_at_trim(path: str | Path = TRIM_FILE) -> ReferenceConfig:
    """The paper's roll reference with the pitch held at the mean pitch of the free flight in `path`."""
    return ReferenceConfig(pitch_steps=[[0.0, float(free_flight(path)["mean_pitch"])]])


@dataclasses.dataclass
class Scenario:
    """One run of the Aerobat; the defaults are the paper's banking turn (scenarios/banking_turn.yaml)."""

    duration: float = 5.0
    """Simulated time, s."""
    plant: PlantConfig = dataclasses.field(default_factory=PlantConfig)
    generator: GeneratorConfig = dataclasses.field(default_factory=generator_at_trim)
    """Default: at the frequency of the trimmed free flight of aerobat_drake/models/trim.json."""
    regulators: RegulatorConfig = dataclasses.field(default_factory=RegulatorConfig)
    initial: InitialCondition = dataclasses.field(default_factory=InitialCondition.from_trim)
    """Default: the trimmed forward flight of aerobat_drake/models/trim.json (scripts/trim.py)."""
    aerodynamics: bool = True
    """Include Σ_Aero (False: the plant flaps in vacuum, for bench tests of the linkage)."""
    aero: AeroConfig = dataclasses.field(default_factory=AeroConfig)
    trim: TrimConfig = dataclasses.field(default_factory=TrimConfig)
    """The trim search (scripts/trim.py) that produces the default initial condition."""
    wind: list[float] = dataclasses.field(default_factory=lambda: [0.0, 0.0, 0.0])
    """Uniform wind velocity in W, m/s."""
    disturbances: DisturbanceConfig = dataclasses.field(default_factory=disturbances_at_trim)
    """A 1-cosine gust and Dryden turbulence added to `wind` (none by default)."""
    regulator_faults: RegulatorFaultConfig = dataclasses.field(default_factory=RegulatorFaultConfig)
    """A stuck regulator, plant servos of another bandwidth than the controller's model (none by default)."""
    sensor_noise: SensorNoiseConfig = dataclasses.field(default_factory=SensorNoiseConfig)
    """Noise and bias on the attitude and rates the controller sees (none by default)."""
    model_error: ModelErrorConfig = dataclasses.field(default_factory=ModelErrorConfig)
    """The plant's mass, centre of mass, inertia and air density against the controller's model (exact by
    default)."""
    sensing: SensingConfig = dataclasses.field(default_factory=SensingConfig)
    """Fly on sensors (imu.py: an IMU, an air-data probe, a position fix) through the estimator (estimator.py)
    instead of the true state (off by default)."""
    control: bool = True
    """Close the loop with `controller` (False: the regulators hold `regulator_commands`)."""
    controller: ControllerChoice = dataclasses.field(default_factory=CycleMPC)
    """The controller, chosen by type (control/choice.py), each with its model file: ``!CycleMPC``
    (control/cycle_mpc.py: once per flap cycle, on the full model's flap-cycle map; what holds the free
    flight; the default) or ``!Collocation`` (control/controller.py: the paper's within-cycle collocation
    program at 200 Hz)."""
    reference: ReferenceConfig = dataclasses.field(default_factory=reference_at_trim)
    """Default: the paper's roll steps at the free flight's own mean pitch (docs/does_it_fly.md: the
    paper's −10° is beyond the free robot's pitch authority)."""
    path: PathChoice = None
    """A path to follow (control/guidance/paths.py: ``!Circle``, ``!FigureEight`` or ``!Waypoints``), with its guidance
    (control/guidance/law.py), which then sets the controller's reference in place of `reference`'s roll and altitude
    steps (keeping its initial pitch); none by default."""
    visualization: VisualizationConfig = dataclasses.field(default_factory=VisualizationConfig)
    """The Meshcat replay (used when the diagram is built with a Meshcat)."""
    regulator_commands: list[float] = dataclasses.field(default_factory=lambda: list(np.tile(NOMINAL_REGULATOR_LENGTHS, 2)))
    """Held regulator commands when the scenario has no controller, m."""
    log_period: float = 1e-3
    """Sampling period of the logs, s."""
    motor_log_period: float = 5e-3
    """Sampling period of the crank motor's torque log, s (each sample costs the plant one more step's solve,
    so it is sampled less often: 20 samples a wing beat at 10 Hz)."""
    fidelity: str = "paper"
    """The fidelity profile the scenario's settings start from (FIDELITY_PROFILES: "paper", the
    paper's 1e-4 s throughout, or "fast"); its settings are a layer under the scenario file's own."""
    simulator: SimulatorConfig = dataclasses.field(default_factory=lambda: SimulatorConfig(
        integration_scheme="runge_kutta3", max_step_size=1e-4, use_error_control=False))
    """Integrator of the continuous states, if any: by default the regulators and Σ_Aero's lag states step
    with the plant (`regulators.servo_integration`, `aero.lag_integration`: "plant_step") and nothing is
    integrated; with "continuous", they are, and Drake having no classical RK4, the paper's 1e-4 s
    fourth-order Runge–Kutta becomes fixed-step RK3 at the same step. The plant itself is discrete and
    steps at plant.time_step."""

    def validate(self, path: str) -> None:
        check_positive(f"{path}.duration", self.duration)
        check_length(f"{path}.regulator_commands", self.regulator_commands, 6)
        check_length(f"{path}.wind", self.wind, 3)
        check_positive(f"{path}.log_period", self.log_period)
        check_positive(f"{path}.motor_log_period", self.motor_log_period)
        check_choice(f"{path}.fidelity", self.fidelity, FIDELITY_PROFILES)
        check_choice(f"{path}.simulator.integration_scheme", self.simulator.integration_scheme,
                     ("runge_kutta2", "runge_kutta3", "runge_kutta5", "explicit_euler", "semi_explicit_euler",
                      "implicit_euler", "radau3", "bogacki_shampine3", "velocity_implicit_euler"))
        check_positive(f"{path}.simulator.max_step_size", self.simulator.max_step_size)
        if self.aero.update_period is not None and self.aero.lag_integration != "plant_step":
            raise ConfigError(f"{path}.aero.update_period needs {path}.aero.lag_integration 'plant_step'")
        plant_steps_per_update(self.aero, self.plant.time_step, f"{path}.aero")
        top = self.generator.frequency_range[1] - self.trim.throttle_headroom
        if top <= self.trim.frequency:
            raise ConfigError(f"{path}.trim.throttle_headroom = {self.trim.throttle_headroom!r} is invalid: it leaves "
                              f"the level trim no frequency above {path}.trim.frequency = {self.trim.frequency} Hz "
                              f"inside {path}.generator.frequency_range {self.generator.frequency_range}")
        lower, upper = self.regulators.stroke_limits()
        for k, length in enumerate(self.initial.regulator_lengths):
            check_range(f"{path}.initial.regulator_lengths[{k}]", length, lower[k], upper[k])
        plant, aero = self.model_error.apply(self.plant, self.aero)
        try:
            validate(plant, f"{path}.plant")
            validate(aero, f"{path}.aero")
        except ConfigError as e:
            raise ConfigError(f"{path}.model_error makes the plant invalid: {e}") from None
        if self.disturbances.enabled and not self.aerodynamics:
            raise ConfigError(f"{path}.disturbances needs the aerodynamics ({path}.aerodynamics is false)")
        if self.path is not None and not (self.control and self.aerodynamics and self.plant.mount == "free"):
            raise ConfigError(f"{path}.path needs a controller, the aerodynamics and a free body")
        if self.sensor_noise.enabled and not self.control:
            raise ConfigError(f"{path}.sensor_noise needs a controller ({path}.control is false)")
        if self.sensing.enabled:
            if not self.control:
                raise ConfigError(f"{path}.sensing.imu.enabled needs a controller ({path}.control is false)")
            if self.sensor_noise.enabled:
                raise ConfigError(f"{path}.sensor_noise adds noise to the true state, which no controller reads "
                                  f"with {path}.sensing.imu.enabled: set the sensors' noise instead")
            ratio = 1.0 / (self.sensing.imu.rate * self.plant.time_step)
            if abs(ratio - round(ratio)) > 1e-6:
                raise ConfigError(f"{path}.sensing.imu.rate = {self.sensing.imu.rate!r} is invalid: its period must "
                                  f"be a whole number of plant steps ({path}.plant.time_step = {self.plant.time_step})")

    @property
    def cycle_filter(self) -> bool:
        """Whether the controller reads the cycle-start estimator: flying on sensors with the cycle MPC, unless
        `sensing.estimator.cycle_filter` is false."""
        return (self.control and self.sensing.enabled and isinstance(self.controller, CycleMPC)
                and self.sensing.estimator.cycle_filter)

    def periodic_orbits(self) -> dict[str, int]:
        """The periodic orbits this scenario's diagram reads (flight.periodic_orbit), as samples per wing beat by
        the field that asks for each: the cascade's inner loop and the cycle-start estimator."""
        needed = {}
        if self.control and isinstance(self.controller, Cascade):
            needed["controller"] = self.controller.orbit_samples
        if self.cycle_filter:
            needed["sensing.estimator.cycle_filter"] = cycle_filter_samples(self.sensing, self.controller.load_model())
        return needed


def load_scenario(filename: str | Path | None = None, data: str | None = None,
                  defaults: Scenario | None = None, check_orbits: bool = True) -> Scenario:
    """Loads a Scenario in layers (config.load_typed): the YAML file `filename` over `defaults` (default: the
    code's defaults), then the YAML string `data` over that; with neither, the defaults. With `check_orbits`,
    the periodic orbits its diagram will read must be on file (`check_periodic_orbits`).

    A scenario file may start from another: a top-level ``base_scenario: other.yaml`` (relative to the file)
    is loaded first, and the file's fields over it. If a layer names a fidelity profile (``fidelity: fast``;
    the last one that does), the profile's settings are a layer under the file (FIDELITY_PROFILES).

    Raises:
        ConfigError: naming the field (and the file) of an unknown key, a wrong type or a bad value.
    """
    text = read_yaml_text(filename) if filename is not None else None
    raw = parse_yaml(text, f" in {filename}") if text is not None else None
    if isinstance(raw, dict) and "base_scenario" in raw:
        base = raw.pop("base_scenario")
        if not isinstance(base, str):
            raise ConfigError(f"scenario.base_scenario = {base!r} is invalid: must be the path of a scenario file "
                              f"in {filename}")
        base_file = named_file("scenario.base_scenario", base, Path(filename).parent / base, f" in {filename}")
        defaults = load_scenario(base_file, defaults=defaults)
        text = yaml.safe_dump(raw)
    profile = None
    for layer in (raw, parse_yaml(data) if data is not None else None):
        if isinstance(layer, dict) and "fidelity" in layer:
            profile = layer["fidelity"]
    if isinstance(profile, str) and profile in FIDELITY_PROFILES:  # (an unknown one fails the validation)
        defaults = load_typed(Scenario, data=profile_layer(profile), defaults=defaults)
    try:
        scenario = load_typed(Scenario, data=text, defaults=defaults) if text is not None else defaults
    except ConfigError as e:
        raise ConfigError(f"{e} in {filename}") from None
    scenario = load_typed(Scenario, data=data, defaults=scenario)
    if check_orbits:
        check_periodic_orbits(scenario, f" in {filename}" if filename is not None else "")
    return scenario


def check_periodic_orbits(scenario: Scenario, where: str = "") -> None:
    """Raises a ConfigError naming the field if a periodic orbit that `scenario`'s diagram reads
    (`Scenario.periodic_orbits`) is not on file (flight.periodic_orbit: flown from another robot or start)."""
    for field, samples in scenario.periodic_orbits().items():
        try:
            periodic_history(scenario, samples, field=f"scenario.{field}")
        except ConfigError as e:
            raise ConfigError(f"{e}{where}") from None
