"""One builder that wires a Scenario into a Drake Diagram, and the helpers that initialise and run it.

    generator ──crank desired state──┐
                                     ├─ mux ─ P ─> plant desired state (PD-controlled cranks and regulators)
    commands ──> regulators ──[L, L̇]─┘
    plant ──state──> aero ──spatial forces──> plant     (wind ──> aero)

With control, the regulators' commands come from the scenario's controller (control/choice.py):

    reference ──[roll, pitch]──────────────────────────────────────┐
    plant ──state──> body_sensor ──body state, crank angle, air velocity──> controller ──Ω──> regulators
    regulators ──[L, L̇]────────────────────────────────────────────┘

With a path (control/guidance/paths.py), the guidance (control/guidance/law.py) takes the reference's place:
body_sensor ──position──> guidance ──[roll, pitch, altitude]──> controller; the diagram's signal "reference" is its
output.

`build_diagram` is a straight line of sections, each owning its part of the scenario: `_add_robot` (plant,
generator, regulators), `_add_aero`, `_add_wind`, `_add_sensing` (the body sensor and what a scenario puts
between it and the controller), `_add_controller` (with its reference), `_add_loggers` and
`_add_visualization`. The sections hand each other the diagram's signals by name (`_Signals`); the
controller's ports are those of the contract in control/ports.py, connected by name.

Flying on sensors (`scenario.sensing`, imu.py and estimator.py), the controller's body state and air velocity
come from the estimator instead, on Drake's Gyroscope and Accelerometer sampled at 1 kHz and an air-data
probe; the body sensor's truth is only logged beside the estimates:

    plant ──> gyroscope, accelerometer ──> imu ──┐
    body_sensor ──air velocity──> airspeed_sensor ┴─> inertial_estimator ──> cycle_state_estimator ──> CycleMPC

A scenario's perturbations are wired in where they act: a gust or turbulence replaces the fixed wind by a
wind source (feeding the aerodynamics and the body sensor, whose air velocity, like an airspeed sensor's,
includes the gust); sensor noise sits between the body sensor's body state and the controller; regulator
faults are the regulators' own; model error changes the plant and the aerodynamics, not the controller.

The diagram's exported ports (what a user of the diagram reads or drives), by name:

    inputs   wind_velocity_W    (3, m/s, in W)  the uniform wind, with aerodynamics and no wind source
                                                 (`set_initial_state` fixes it to the scenario's)
             regulator_commands (6, m)           the held commands, without a controller (likewise)
             flap_frequency_command (1, Hz)      the generator's command, without a controller (fixed to the
                                                 scenario's frequency)
    outputs  plant_state        the plant's [q; v]
             regulator_state    (12) [L (6), m; L̇ (6), m/s] of the regulator servos
             flap_frequency     (1, Hz) the generator's
             crank_torque       (2, N·m) [left, right] the crank motor's torque (the plant's PD effort; an
                                 evaluation costs a step's solve)
             motor_work         (1, J) the crank motor's mechanical work since the start (generator.MotorWork)
             aero_force_B, aero_moment_B (3 each, N and N·m; in B, about the robot's centre of mass), with
                                 aerodynamics
             wind_velocity_W    (3, m/s) the wind source's wind, with a gust or turbulence
             reference          (3) [roll, pitch (rad), altitude (m)] set points, with a controller
             regulator_command  (6, m) the controller's Ω, with a controller
             solve_statistics   the controller's (control/ports.py STATISTICS), with a controller
             position_fix_W     (3, m) the position fix of the body's origin in W, with one (sensing)

Every one of these signals, and Σ_Aero's strip signals (LOGGED_SIGNALS), is logged at the scenario's
`log_period` by a logger named "<signal>_logger".
"""

from __future__ import annotations

import dataclasses
import sys
import time

import numpy as np
from pydrake.common.yaml import yaml_dump_typed
from pydrake.geometry import Meshcat
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.math import SpatialVelocity
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import Diagram, DiagramBuilder, InputPortIndex, OutputPort
from pydrake.systems.primitives import LogVectorOutput, MatrixGain, Multiplexer, VectorLogSink
from threadpoolctl import threadpool_limits

from aerobat_drake.aero.indicial_aero import IndicialAero, add_indicial_aero
from aerobat_drake.aero.wind import WindSource
from aerobat_drake.config import ConfigError, validate
from aerobat_drake.control.choice import make_controller
from aerobat_drake.control.controller_config import Collocation
from aerobat_drake.control.guidance.law import make_guidance
from aerobat_drake.control.ports import LOOP_STATISTICS, RegulatorController, check_controller_ports
from aerobat_drake.control.reference import make_reference_source
from aerobat_drake.flight.periodic_orbit import PeriodicOrbit, history_from_plant_log, orbit_key, orbit_scenario
from aerobat_drake.outputs.replay import ReplayVisualizers, add_visualization
from aerobat_drake.robot.generator import Generator, MotorWork
from aerobat_drake.robot.plant import AerobatPlant, add_aerobat
from aerobat_drake.robot.regulators import RegulatorActuators
from aerobat_drake.scenario import Scenario, load_scenario
from aerobat_drake.sensing.body_sensor import BodySensor, CycleMeanFilter, SensorNoise
from aerobat_drake.sensing.imu import ESTIMATION_SIGNALS, add_sensors_and_estimator

EXPORTED_OUTPUTS = ("plant_state", "regulator_state", "flap_frequency", "crank_torque", "motor_work", "aero_force_B",
                    "aero_moment_B", "wind_velocity_W", "reference", "regulator_command", "solve_statistics",
                    "position_fix_W")
"""The signals the diagram exports as output ports of the same names (module docstring), those it has."""
LOGGED_SIGNALS = EXPORTED_OUTPUTS + ("strip_circulation", "strip_angle_of_attack", "strip_bound_vortex_W",
                                     "strip_force_W") + ESTIMATION_SIGNALS + tuple(LOOP_STATISTICS.values())
"""The signals logged, those the diagram has: the exported ones, Σ_Aero's per-strip circulation, angle of
attack, bound-vortex ends and force (for the wake and the frontal figures), flying on sensors the
estimator's estimates beside the truth (imu.ESTIMATION_SIGNALS), and with a cascade each loop's statistics
(control/ports.py LOOP_STATISTICS)."""


@dataclasses.dataclass
class AerobatDiagram:
    """A built diagram and handles to its systems and logs."""

    diagram: Diagram
    aerobat: AerobatPlant
    generator: Generator
    regulators: RegulatorActuators
    aero: IndicialAero | None
    controller: RegulatorController | None
    loggers: dict[str, VectorLogSink]
    """By signal name (LOGGED_SIGNALS)."""
    visualizers: ReplayVisualizers | None
    scenario: Scenario


class _Signals:
    """The diagram's signals by name while it is built: output ports (`outputs`), and the wind, which is an
    output port of a wind source or the diagram's exported input (`connect_wind`)."""

    def __init__(self, builder: DiagramBuilder):
        self.builder = builder
        self.outputs: dict[str, OutputPort] = {}
        self.wind_input: InputPortIndex | None = None

    def connect_wind(self, port) -> None:
        """Connects the wind (a wind source's output or the exported input) to the input `port`."""
        if "wind_velocity_W" in self.outputs:
            self.builder.Connect(self.outputs["wind_velocity_W"], port)
        elif self.wind_input is not None:
            self.builder.ConnectInput(self.wind_input, port)


def build_diagram(scenario: Scenario, meshcat: Meshcat | None = None) -> AerobatDiagram:
    """Builds the diagram of `scenario` (module docstring): plant, generator, regulators, aerodynamics and
    wind, and either its controller with its reference and sensing or held regulator commands; loggers of
    every signal. With a `meshcat`, the robot and the aerodynamic force arrows are drawn (and recorded for
    a replay).

    Raises:
        ConfigError: the scenario is invalid (naming the field), or asks for control of a welded body.
    """
    validate(scenario, "scenario")
    if scenario.control and scenario.plant.mount == "welded":
        raise ConfigError("scenario.control needs a body that can rotate (scenario.plant.mount is 'welded')")
    builder = DiagramBuilder()
    signals = _Signals(builder)
    controller = make_controller(scenario.controller, scenario) if scenario.control else None
    aerobat, generator, regulators = _add_robot(builder, scenario, signals, controller)
    aero = _add_aero(builder, scenario, aerobat, signals)
    _add_wind(builder, scenario, aero, signals)
    if controller is not None:
        _add_controller(builder, scenario, controller, _add_sensing(builder, scenario, aerobat, controller, signals),
                        generator, regulators, signals)
    else:
        # Held commands enter, like the wind, as exported inputs that `set_initial_state` fixes: a
        # ConstantVectorSource's output goes stale as time advances (the regulators would redo their clamp
        # at every integrator stage).
        builder.ExportInput(regulators.get_commanded_lengths_input_port(), "regulator_commands")
        builder.ExportInput(generator.get_frequency_command_input_port(), "flap_frequency_command")
    loggers = _add_loggers(builder, scenario, signals)
    visualizers = _add_visualization(builder, scenario, aerobat, aero, meshcat)
    for name in EXPORTED_OUTPUTS:
        if name in signals.outputs:
            builder.ExportOutput(signals.outputs[name], name)
    diagram = builder.Build()
    diagram.set_name("aerobat")
    return AerobatDiagram(diagram, aerobat, generator, regulators, aero, controller, loggers, visualizers, scenario)


def _add_robot(builder: DiagramBuilder, scenario: Scenario, signals: _Signals,
               controller: RegulatorController | None) -> tuple[AerobatPlant, Generator, RegulatorActuators]:
    """The plant (with the scenario's model error), the generator and the regulators, wired to the plant's
    desired-state input; signals plant_state and regulator_state."""
    plant_config, _ = scenario.model_error.apply(scenario.plant, scenario.aero)
    aerobat = add_aerobat(builder, plant_config)
    plant = aerobat.plant
    generator = builder.AddSystem(Generator(scenario.generator))
    # The commands are held between the controller's samples (or fixed, without control): the regulators
    # check them for clamping once per sample instead of after every plant step.
    servo_step = scenario.plant.time_step if scenario.regulators.servo_integration == "plant_step" else None
    command_period = controller.sample_period if controller is not None else scenario.generator.period
    regulators = builder.AddSystem(RegulatorActuators(scenario.regulators, command_period=command_period,
                                                      time_step=servo_step, faults=scenario.regulator_faults))
    mux = builder.AddNamedSystem("set_point_mux", Multiplexer([4, 12]))
    builder.Connect(generator.get_crank_desired_state_output_port(), mux.get_input_port(0))
    builder.Connect(regulators.get_state_output_port(), mux.get_input_port(1))
    to_desired_state = builder.AddNamedSystem("to_desired_state", MatrixGain(aerobat.desired_state_from_commands()))
    builder.Connect(mux.get_output_port(), to_desired_state.get_input_port())
    builder.Connect(to_desired_state.get_output_port(), plant.get_desired_state_input_port(aerobat.model_instance))
    crank_torque = builder.AddNamedSystem("crank_torque", MatrixGain(aerobat.crank_torques_from_actuation()))
    builder.Connect(plant.get_net_actuation_output_port(), crank_torque.get_input_port())
    crank_rate = builder.AddNamedSystem("crank_rate", MatrixGain(aerobat.crank_rates_from_state()))
    builder.Connect(plant.get_state_output_port(), crank_rate.get_input_port())
    motor_work = builder.AddSystem(MotorWork(scenario.plant.time_step))
    builder.Connect(crank_torque.get_output_port(), motor_work.GetInputPort("crank_torque"))
    builder.Connect(crank_rate.get_output_port(), motor_work.GetInputPort("crank_rate"))
    signals.outputs.update(plant_state=plant.get_state_output_port(), regulator_state=regulators.get_state_output_port(),
                           flap_frequency=generator.get_flap_frequency_output_port(),
                           crank_torque=crank_torque.get_output_port(), motor_work=motor_work.GetOutputPort("motor_work"))
    return aerobat, generator, regulators


def _add_aero(builder: DiagramBuilder, scenario: Scenario, aerobat: AerobatPlant,
              signals: _Signals) -> IndicialAero | None:
    """Σ_Aero on the plant (with the scenario's model error), if the scenario has aerodynamics; its signals."""
    if not scenario.aerodynamics:
        return None
    _, aero_config = scenario.model_error.apply(scenario.plant, scenario.aero)
    aero = add_indicial_aero(builder, aerobat.plant, aero_config, geometry=aerobat.geometry,
                             planform=scenario.plant.model.planform)
    aero.set_name("aero")
    for name in ("strip_circulation", "strip_angle_of_attack"):
        signals.outputs[name] = aero.get_strip_output_port(name)
    signals.outputs.update(strip_bound_vortex_W=aero.get_bound_vortex_output_port(),
                           strip_force_W=aero.get_strip_force_output_port(),
                           aero_force_B=aero.get_total_force_output_port(),
                           aero_moment_B=aero.get_total_moment_output_port())
    return aero


def _add_wind(builder: DiagramBuilder, scenario: Scenario, aero: IndicialAero | None, signals: _Signals) -> None:
    """The wind of Σ_Aero: a wind source with a gust or turbulence (signal wind_velocity_W), else the
    exported input wind_velocity_W."""
    if aero is None:
        return
    if scenario.disturbances.enabled:
        # Sampled at the plant's step (its output is its discrete state): the aerodynamics' airflow, cached
        # on the wind, then goes stale once per plant step, as it does anyway, not with time alone.
        wind = builder.AddSystem(WindSource(scenario.wind, scenario.disturbances, scenario.plant.time_step,
                                            scenario.duration))
        signals.outputs["wind_velocity_W"] = wind.get_output_port()
        signals.connect_wind(aero.get_wind_velocity_input_port())
    else:
        # The wind enters as an exported input that `set_initial_state` fixes to the scenario's value: a
        # fixed input does not go stale when time advances (a ConstantVectorSource's output does, which
        # would make the aerodynamics recompute their kinematics at every step).
        signals.wind_input = builder.ExportInput(aero.get_wind_velocity_input_port(), "wind_velocity_W")


def _add_sensing(builder: DiagramBuilder, scenario: Scenario, aerobat: AerobatPlant, controller: RegulatorController,
                 signals: _Signals) -> dict[str, OutputPort]:
    """What the controller measures: the body sensor (reading the wind), the scenario's sensor noise on the
    body state (a fresh draw at each of the controller's samples) and, for a collocation controller that
    asks for it, flap-cycle means; or, flying on sensors (`scenario.sensing`), the estimator on the IMU and
    the air-data probe, the body sensor's truth only logged beside it. Returns the measured signals by the
    controller's input names."""
    sensor = builder.AddSystem(BodySensor(aerobat))
    sensor.connect(builder, aerobat)
    signals.connect_wind(sensor.get_wind_velocity_input_port())
    measured = {name: sensor.GetOutputPort(name) for name in ("body_state", "air_velocity_B", "crank_angle", "position_W")}
    if scenario.sensing.enabled:
        wired = add_sensors_and_estimator(builder, scenario, aerobat, sensor, signals.outputs["regulator_state"],
                                          scenario.cycle_filter)
        signals.outputs.update(wired["logged"])
        measured = wired["measured"]
    if scenario.sensor_noise.enabled:
        noise = builder.AddSystem(SensorNoise(scenario.sensor_noise, controller.sample_period))
        builder.Connect(measured["body_state"], noise.get_input_port())
        measured["body_state"] = noise.get_output_port()
    if isinstance(scenario.controller, Collocation) and scenario.controller.cycle_mean_measurement:
        for name, angles in (("body_state", (0, 1, 2)), ("air_velocity_B", ())):
            port = measured[name]
            mean = builder.AddSystem(CycleMeanFilter(port.size(), scenario.generator.period, controller.sample_period,
                                                     angles, f"{name.removesuffix('_B')}_cycle_mean"))
            builder.Connect(port, mean.get_input_port())
            measured[name] = mean.get_output_port()
    return measured


def _add_controller(builder: DiagramBuilder, scenario: Scenario, controller: RegulatorController,
                    measured: dict[str, OutputPort], generator: Generator, regulators: RegulatorActuators,
                    signals: _Signals) -> None:
    """The controller with its reference (the scenario's reference steps, or with a path the guidance along
    it, on the measured position), on the measured signals, commanding the regulators (and the generator's
    frequency, if it commands one) by the contract's port names; signals reference, regulator_command and
    solve_statistics."""
    check_controller_ports(controller)
    builder.AddSystem(controller)
    if scenario.path is None:
        reference = builder.AddSystem(make_reference_source(scenario.reference, scenario.duration,
                                                            scenario.initial.position[2]))
    else:  # the guidance along the path is the reference
        if "position_W" not in measured:
            raise ConfigError("scenario.path needs the body's position: flying on sensors, turn on "
                              "scenario.sensing.position_fix")
        reference = builder.AddSystem(make_guidance(scenario))
        builder.Connect(measured["position_W"], reference.get_position_input_port())
    inputs = {**measured, "regulator_state": regulators.get_state_output_port(), "reference": reference.get_output_port()}
    for name, port in inputs.items():
        if controller.HasInputPort(name):
            builder.Connect(port, controller.GetInputPort(name))
    if controller.HasInputPort("position_W") and "position_W" not in measured:
        raise ConfigError("scenario.controller holds the altitude, which needs the body's position: flying on "
                          "sensors, turn on scenario.sensing.position_fix")
    builder.Connect(controller.GetOutputPort("regulator_command"), regulators.get_commanded_lengths_input_port())
    if controller.HasOutputPort("flap_frequency_command"):
        builder.Connect(controller.GetOutputPort("flap_frequency_command"), generator.get_frequency_command_input_port())
    signals.outputs.update(reference=reference.get_output_port(),
                           regulator_command=controller.GetOutputPort("regulator_command"),
                           solve_statistics=controller.GetOutputPort("solve_statistics"))
    signals.outputs.update({name: controller.GetOutputPort(name) for name in LOOP_STATISTICS.values()
                            if controller.HasOutputPort(name)})


def _add_loggers(builder: DiagramBuilder, scenario: Scenario, signals: _Signals) -> dict[str, VectorLogSink]:
    """A logger of each of LOGGED_SIGNALS the diagram has, at the scenario's log period (the crank torque at
    its motor log period: each of its samples costs the plant a step's solve)."""
    loggers = {}
    for name in LOGGED_SIGNALS:
        if name in signals.outputs:
            period = scenario.motor_log_period if name == "crank_torque" else scenario.log_period
            loggers[name] = LogVectorOutput(signals.outputs[name], builder, period)
            loggers[name].set_name(f"{name}_logger")
    return loggers


def _add_visualization(builder: DiagramBuilder, scenario: Scenario, aerobat: AerobatPlant, aero: IndicialAero | None,
                       meshcat: Meshcat | None) -> ReplayVisualizers | None:
    """The robot and the force arrows in `meshcat` (recorded for a replay), if there is one."""
    if meshcat is None:
        return None
    return add_visualization(builder, aerobat, aero, meshcat, scenario.visualization)


def set_initial_state(handles: AerobatDiagram, root_context) -> None:
    """Sets the wings assembled at the generator's initial crank angle and rate, the regulators at the
    scenario's initial lengths, the body at the scenario's initial pose and velocity, and the wind (unless a
    wind source brings it) and (without a controller) the held regulator commands and frequency."""
    scenario = handles.scenario
    initial = scenario.initial
    lengths = np.asarray(initial.regulator_lengths)
    plant_context = handles.aerobat.plant.GetMyMutableContextFromRoot(root_context)
    handles.aerobat.set_posture(plant_context, scenario.generator.initial_crank_angle, lengths,
                                scenario.generator.crank_rate)
    handles.regulators.set_state(handles.regulators.GetMyMutableContextFromRoot(root_context), lengths)
    if handles.aero is not None:
        if handles.diagram.HasInputPort("wind_velocity_W"):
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
        handles.diagram.GetInputPort("flap_frequency_command").FixValue(root_context, [scenario.generator.frequency])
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


PROGRESS_LINES = 10
"""Lines of progress a flight writes off a terminal: one per tenth of the flight."""


class _Progress:
    """The flight's progress on stderr: simulated time, wall time and the ETA. On a terminal one line redrawn in
    place (carriage returns); off one (a log file, a pipe) one line per tenth of the flight, PROGRESS_LINES
    lines in all, so that a log holds a line to read rather than a frame per check."""

    def __init__(self, duration: float, enabled: bool):
        self._duration, self._enabled, self._start = duration, enabled, time.perf_counter()
        self._stream = sys.stderr
        isatty = getattr(self._stream, "isatty", None)
        self._redraw = bool(isatty and isatty())
        self._lines_written = 0

    def update(self, t: float) -> None:
        if not self._enabled:
            return
        fraction = min(1.0, t / self._duration)
        if not self._redraw:
            # The tenths passed; the tolerance absorbs the round-off of t summed from check intervals (t reaches
            # 0.3 s as 0.30000000000000004 or 0.29999999999999993).
            tenths = int(fraction * PROGRESS_LINES + 1e-9)
            if tenths <= self._lines_written:
                return
            self._lines_written = tenths
        elapsed = time.perf_counter() - self._start
        eta = elapsed * (1 - fraction) / fraction if fraction > 0 else float("nan")
        bar = "#" * int(30 * fraction)
        text = f"[{bar:<30}] t = {t:6.3f} / {self._duration:.3f} s  wall {elapsed:6.1f} s  ETA {eta:6.1f} s"
        self._stream.write(f"\r{text}" if self._redraw else f"{text}\n")
        self._stream.flush()

    def close(self) -> None:
        if self._enabled and self._redraw:
            self._stream.write("\n")


def _advance(diagram: Diagram, simulator: Simulator, t: float | None) -> None:
    """Initializes the simulator (`t` None) or advances it to `t`, then checks that the state is finite.

    Raises:
        SimulationDiverged: naming the system whose state is not finite, or the time of a failure.
    """
    context = simulator.get_context()
    try:
        if t is None:
            simulator.Initialize()
        else:
            simulator.AdvanceTo(t)
    except RuntimeError as e:
        _check_finite(diagram, context, context.get_time())  # names the system, if it can
        raise SimulationDiverged(f"the simulation failed near t = {context.get_time():.4f} s: {e}") from e
    _check_finite(diagram, context, context.get_time())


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
    bar = _Progress(duration, progress)
    start = time.perf_counter()
    t = 0.0
    try:
        with threadpool_limits(limits=1, user_api="blas"):
            _advance(handles.diagram, simulator, None)
            while t < duration:
                t = min(duration, t + check_interval)
                _advance(handles.diagram, simulator, t)
                bar.update(t)
    finally:
        bar.close()
    return RunResult(simulator, time.perf_counter() - start)


def fly_periodic_orbit(scenario: Scenario, samples: int, lengths=None) -> PeriodicOrbit:
    """Flies one wing beat of `scenario`'s periodic flight (flight.periodic_orbit.orbit_scenario: no controller,
    the regulators held at `lengths`, default the flap-cycle model's) and returns it as a PeriodicOrbit stamped
    with its scenario's key: what `aerobat-trim --orbits` writes and a study that changes the robot registers
    (flight.periodic_orbit.register) before it builds that robot's diagram."""
    nominal = orbit_scenario(scenario, samples, lengths)
    handles = build_diagram(load_scenario(data=yaml_dump_typed(nominal)))
    result = simulate(handles)
    log = handles.loggers["plant_state"].FindLog(result.simulator.get_context())
    return PeriodicOrbit(key=orbit_key(nominal), samples=samples, lengths=tuple(nominal.regulator_commands),
                         period=nominal.duration, history=history_from_plant_log(handles.aerobat, log.data(), samples))
