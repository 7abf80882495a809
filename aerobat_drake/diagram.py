"""One builder that wires a Scenario into a Drake Diagram, and the helpers that initialise and run it.

    generator ──crank desired state──┐
                                     ├─ mux ─ P ─> plant desired state (PD-controlled cranks and regulators)
    commands ──> regulators ──[L, L̇]─┘
    plant ──body poses, spatial velocities──> aero ──spatial forces──> plant     (wind ──> aero)

With control, the regulators' commands come from the collocation controller instead of a constant:

    reference ──[roll, pitch]──────────────┐
    plant ──state──> body_sensor ──body state, crank angle, air velocity──> controller ──Ω──> regulators
    regulators ──[L, L̇]────────────────────┘

A scenario's perturbations are wired in where they act: a gust or turbulence replaces the fixed wind by a
wind source (feeding the aerodynamics and the body sensor, whose air velocity, like an airspeed sensor's,
includes the gust); sensor noise sits between the body sensor's body state and the controller; regulator
faults are the regulators' own; model error changes the plant and the aerodynamics, not the controller.
"""

from __future__ import annotations

import dataclasses
import sys
import time

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.math import SpatialVelocity
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, MatrixGain, Multiplexer, VectorLogSink
from threadpoolctl import threadpool_limits

from aerobat_drake.aero import IndicialAero, add_indicial_aero
from aerobat_drake.config import ConfigError, validate
from aerobat_drake.control import DEFAULT_MODEL_FILE, CollocationController, PredictionModel
from aerobat_drake.control.cycle_mpc import CycleMPC
from aerobat_drake.control.flap_cycle_model import DEFAULT_FLAP_CYCLE_MODEL_FILE, FlapCycleModel
from aerobat_drake.disturbances import WindSource
from aerobat_drake.reference import make_reference_source
from aerobat_drake.sensors import BodySensor, CycleMeanFilter, SensorNoise
from aerobat_drake.visualization import ReplayVisualizers, add_visualization
from aerobat_drake.generator import Generator
from aerobat_drake.plant import AerobatPlant, add_aerobat
from aerobat_drake.regulators import RegulatorActuators
from aerobat_drake.scenario import Scenario


@dataclasses.dataclass
class AerobatDiagram:
    """A built diagram and handles to its systems and logs."""

    diagram: Diagram
    aerobat: AerobatPlant
    generator: Generator
    regulators: RegulatorActuators
    aero: IndicialAero | None
    controller: CollocationController | CycleMPC | None
    loggers: dict[str, VectorLogSink]
    visualizers: ReplayVisualizers | None
    scenario: Scenario
    wind: WindSource | None = None
    """The wind source of a scenario with a gust or turbulence (else the wind is the fixed input)."""


def build_diagram(scenario: Scenario, meshcat: Meshcat | None = None) -> AerobatDiagram:
    """Builds the diagram of `scenario`: plant, generator, regulators, aerodynamics, and either the
    controller with its reference and sensor or held regulator commands; loggers of every signal.

    Exported ports: inputs ``wind_velocity_W`` (with aerodynamics, unless a gust or turbulence brings a wind
    source) and ``regulator_commands`` (without control), which `set_initial_state` fixes to the scenario's
    wind and held commands; outputs ``plant_state``, ``regulator_state`` and, with control,
    ``regulator_command``.
    With a `meshcat`, the robot and the aerodynamic force arrows are drawn (and recorded for a replay).
    """
    validate(scenario, "scenario")
    builder = DiagramBuilder()
    plant_config, aero_config = scenario.model_error.apply(scenario.plant, scenario.aero)
    aerobat = add_aerobat(builder, plant_config)
    plant = aerobat.plant
    generator = builder.AddSystem(Generator(scenario.generator))
    # The commands are held between the controller's updates (or fixed, without control): the regulators
    # check them for clamping once per controller period instead of after every plant step.
    servo_step = scenario.plant.time_step if scenario.regulators.servo_integration == "plant_step" else None
    regulators = builder.AddSystem(RegulatorActuators(scenario.regulators, command_period=scenario.controller.period,
                                                      time_step=servo_step, faults=scenario.regulator_faults))
    mux = builder.AddNamedSystem("set_point_mux", Multiplexer([4, 12]))
    builder.Connect(generator.get_crank_desired_state_output_port(), mux.get_input_port(0))
    builder.Connect(regulators.get_state_output_port(), mux.get_input_port(1))
    to_desired_state = builder.AddNamedSystem("to_desired_state", MatrixGain(aerobat.desired_state_from_commands()))
    builder.Connect(mux.get_output_port(), to_desired_state.get_input_port())
    builder.Connect(to_desired_state.get_output_port(), plant.get_desired_state_input_port(aerobat.model_instance))
    loggers = {
        "plant_state": LogVectorOutput(plant.get_state_output_port(), builder, scenario.log_period),
        "regulator_state": LogVectorOutput(regulators.get_state_output_port(), builder, scenario.log_period),
    }
    aero = wind = None
    if scenario.aerodynamics:
        aero = add_indicial_aero(builder, plant, aero_config, geometry=aerobat.geometry,
                                 planform=scenario.plant.model.planform)
        aero.set_name("aero")
        if scenario.disturbances.enabled:
            # Sampled at the plant's step (its output is its discrete state): the aerodynamics' airflow, cached
            # on the wind, then goes stale once per plant step, as it does anyway, not with time alone.
            wind = builder.AddSystem(WindSource(scenario.wind, scenario.disturbances, scenario.plant.time_step,
                                                scenario.duration))
            builder.Connect(wind.get_output_port(), aero.get_wind_velocity_input_port())
            loggers["wind_velocity_W"] = LogVectorOutput(wind.get_output_port(), builder, scenario.log_period)
        else:
            # The wind enters as an exported input that `simulate` fixes to the scenario's value: a fixed
            # input does not go stale when time advances (a ConstantVectorSource's output does, which would
            # make the aerodynamics recompute their kinematics at every integrator stage).
            wind_input = builder.ExportInput(aero.get_wind_velocity_input_port(), "wind_velocity_W")
        for name in ("strip_circulation", "strip_angle_of_attack"):
            loggers[name] = LogVectorOutput(aero.get_strip_output_port(name), builder, scenario.log_period)
        loggers["strip_bound_vortex_W"] = LogVectorOutput(aero.get_bound_vortex_output_port(), builder, scenario.log_period)
        loggers["strip_force_W"] = LogVectorOutput(aero.get_strip_force_output_port(), builder, scenario.log_period)
        loggers["aero_force_B"] = LogVectorOutput(aero.get_total_force_output_port(), builder, scenario.log_period)
        loggers["aero_moment_B"] = LogVectorOutput(aero.get_total_moment_output_port(), builder, scenario.log_period)
    controller = None
    if scenario.control:
        if scenario.plant.mount == "welded":
            raise ConfigError("scenario.control needs a body that can rotate (scenario.plant.mount is 'welded')")
        if scenario.controller_type == "cycle_mpc":
            flap_cycle_model = FlapCycleModel.load(scenario.flap_cycle_model or DEFAULT_FLAP_CYCLE_MODEL_FILE)
            controller = builder.AddNamedSystem("controller", CycleMPC(flap_cycle_model, scenario.cycle_mpc))
        else:
            model = PredictionModel.load(scenario.prediction_model or DEFAULT_MODEL_FILE, scenario.regulators,
                                         scenario.generator)
            controller = builder.AddNamedSystem("controller", CollocationController(model, scenario.controller))
        sensor = builder.AddSystem(BodySensor(aerobat))
        reference = builder.AddSystem(make_reference_source(scenario.reference, scenario.duration))
        sensor.connect(builder, aerobat)
        if wind is not None:
            builder.Connect(wind.get_output_port(), sensor.get_wind_velocity_input_port())
        elif aero is not None:
            builder.ConnectInput(wind_input, sensor.get_wind_velocity_input_port())
        body_state, air_velocity = sensor.GetOutputPort("body_state"), sensor.GetOutputPort("air_velocity_B")
        if scenario.sensor_noise.enabled:  # a fresh draw for each of the controller's samples
            period = controller.model.period if scenario.controller_type == "cycle_mpc" else scenario.controller.period
            noise = builder.AddSystem(SensorNoise(scenario.sensor_noise, period))
            builder.Connect(body_state, noise.get_input_port())
            body_state = noise.get_output_port()
        if scenario.controller_type == "collocation" and scenario.controller.cycle_mean_measurement:
            means = []
            for name, port, angles in (("body_state", body_state, (0, 1, 2)), ("air_velocity", air_velocity, ())):
                mean = builder.AddSystem(CycleMeanFilter(port.size(), scenario.generator.period,
                                                         scenario.controller.period, angles, f"{name}_cycle_mean"))
                builder.Connect(port, mean.get_input_port())
                means.append(mean.get_output_port())
            body_state, air_velocity = means
        builder.Connect(body_state, controller.body_state_input)
        if scenario.controller_type == "collocation":
            builder.Connect(sensor.GetOutputPort("crank_angle"), controller.crank_angle_input)
        builder.Connect(air_velocity, controller.air_velocity_input)
        builder.Connect(regulators.get_state_output_port(), controller.regulator_state_input)
        builder.Connect(reference.get_output_port(), controller.reference_input)
        builder.Connect(controller.command_output, regulators.get_commanded_lengths_input_port())
        loggers["reference"] = LogVectorOutput(reference.get_output_port(), builder, scenario.log_period)
        loggers["regulator_command"] = LogVectorOutput(controller.command_output, builder, scenario.log_period)
        loggers["solve_statistics"] = LogVectorOutput(controller.statistics_output, builder, scenario.log_period)
        builder.ExportOutput(controller.command_output, "regulator_command")
    else:
        # Held commands enter, like the wind, as an exported input that `set_initial_state` fixes: a
        # ConstantVectorSource's output goes stale as time advances (the regulators would redo their clamp
        # at every integrator stage).
        builder.ExportInput(regulators.get_commanded_lengths_input_port(), "regulator_commands")
    for name, logger in loggers.items():
        logger.set_name(f"{name}_logger")
    visualizers = None
    if meshcat is not None:
        visualizers = add_visualization(builder, aerobat, aero, meshcat, scenario.visualization)
    builder.ExportOutput(plant.get_state_output_port(), "plant_state")
    builder.ExportOutput(regulators.get_state_output_port(), "regulator_state")
    diagram = builder.Build()
    diagram.set_name("aerobat")
    return AerobatDiagram(diagram, aerobat, generator, regulators, aero, controller, loggers, visualizers, scenario,
                          wind)


def set_initial_state(handles: AerobatDiagram, root_context) -> None:
    """Sets the wings assembled at the generator's initial crank angle and rate, the regulators at the
    scenario's initial lengths, the body at the scenario's initial pose and velocity, and the wind (unless a
    wind source brings it) and (without a controller) the held regulator commands."""
    scenario = handles.scenario
    initial = scenario.initial
    lengths = np.asarray(initial.regulator_lengths)
    plant_context = handles.aerobat.plant.GetMyMutableContextFromRoot(root_context)
    handles.aerobat.set_posture(plant_context, scenario.generator.initial_crank_angle, lengths,
                                scenario.generator.crank_rate)
    handles.regulators.set_state(handles.regulators.GetMyMutableContextFromRoot(root_context), lengths)
    if handles.aero is not None:
        if handles.wind is None:
            handles.diagram.GetInputPort("wind_velocity_W").FixValue(root_context,
                                                                     np.asarray(scenario.wind, dtype=float))
        if initial.wagner_states:
            aero_context = handles.aero.GetMyMutableContextFromRoot(root_context)
            if len(initial.wagner_states) != handles.aero.num_lag_states():
                raise ConfigError(f"scenario.initial.wagner_states has {len(initial.wagner_states)} entries; "
                                  f"Σ_Aero has {handles.aero.num_lag_states()} lag states")
            handles.aero.set_lag_state(aero_context, initial.wagner_states)
    if handles.controller is None:
        handles.diagram.GetInputPort("regulator_commands").FixValue(
            root_context, np.asarray(scenario.regulator_commands, dtype=float))
    X_WB = RigidTransform(RollPitchYaw(initial.roll_pitch_yaw), initial.position)
    handles.aerobat.set_body_state(plant_context, X_WB, SpatialVelocity(initial.angular_velocity, initial.velocity))


class SimulationDiverged(RuntimeError):
    """The simulation produced a non-finite state or the plant's solver failed; the message names the time
    and the system."""


@dataclasses.dataclass
class RunResult:
    """What a run produced."""

    simulator: Simulator
    wall_time: float
    """Wall seconds spent in the simulation."""


def _all_finite(context) -> bool:
    """Whether the context's continuous state and every discrete state group are finite."""
    if not np.all(np.isfinite(context.get_continuous_state_vector().CopyToVector())):
        return False
    return all(np.all(np.isfinite(context.get_discrete_state(group).get_value()))
               for group in range(context.num_discrete_state_groups()))


def _check_finite(diagram: Diagram, root_context, time_s: float) -> None:
    if _all_finite(root_context):  # the whole diagram's state at once; system by system only to name one
        return
    for system in diagram.GetSystems():
        if not _all_finite(system.GetMyContextFromRoot(root_context)):
            raise SimulationDiverged(f"the state of system '{system.get_name()}' became non-finite by t = {time_s:.4f} s")


class _Progress:
    """A one-line progress bar on stderr: simulated time, realtime factor and ETA."""

    def __init__(self, duration: float, enabled: bool):
        self._duration, self._enabled, self._start = duration, enabled, time.perf_counter()

    def update(self, t: float) -> None:
        if not self._enabled:
            return
        elapsed = time.perf_counter() - self._start
        fraction = min(1.0, t / self._duration)
        eta = elapsed * (1 - fraction) / fraction if fraction > 0 else float("nan")
        bar = "#" * int(30 * fraction)
        sys.stderr.write(f"\r[{bar:<30}] t = {t:6.3f} / {self._duration:.3f} s  wall {elapsed:6.1f} s  "
                         f"ETA {eta:6.1f} s")
        sys.stderr.flush()

    def close(self) -> None:
        if self._enabled:
            sys.stderr.write("\n")


def simulate(handles: AerobatDiagram, duration: float | None = None, progress: bool = False,
             check_interval: float = 0.01) -> RunResult:
    """Runs the diagram from its initial state for `duration` (default: the scenario's), s.

    Every `check_interval` of simulated time it checks that every system's state is finite (and updates
    the progress bar, if asked for). BLAS is held to one thread meanwhile: the simulation's products are
    small, and idle OpenBLAS threads spinning on a busy 2-core machine made the cycle MPC's solves and the
    per-step arithmetic several times slower.

    Raises:
        SimulationDiverged: naming the time and the system whose state became non-finite, or the time at
            which the plant's discrete solver failed.
    """
    duration = handles.scenario.duration if duration is None else duration
    simulator = Simulator(handles.diagram)
    ApplySimulatorConfig(handles.scenario.simulator, simulator)
    context = simulator.get_mutable_context()
    set_initial_state(handles, context)
    simulator.Initialize()
    bar = _Progress(duration, progress)
    start = time.perf_counter()
    t = 0.0
    try:
        with threadpool_limits(limits=1, user_api="blas"):
            while t < duration:
                t = min(duration, t + check_interval)
                try:
                    simulator.AdvanceTo(t)
                except RuntimeError as e:
                    _check_finite(handles.diagram, context, context.get_time())  # names the system, if it can
                    raise SimulationDiverged(f"the simulation failed near t = {context.get_time():.4f} s: "
                                             f"{e}") from e
                _check_finite(handles.diagram, context, context.get_time())
                bar.update(t)
    finally:
        bar.close()
    return RunResult(simulator, time.perf_counter() - start)
