"""One builder that wires a Scenario into a Drake Diagram, and the helpers that initialise and run it.

    generator ──crank desired state──┐
                                     ├─ mux ─ P ─> plant desired state (PD-controlled cranks and regulators)
    commands ──> regulators ──[L, L̇]─┘
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.math import SpatialVelocity
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, MatrixGain, Multiplexer, VectorLogSink

from aerobat_drake.config import validate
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
    loggers: dict[str, VectorLogSink]
    scenario: Scenario


def build_diagram(scenario: Scenario) -> AerobatDiagram:
    """Builds the diagram of `scenario`: plant, generator, regulators (with held commands) and loggers.

    Exported ports: ``regulator_commands`` is not exported when the commands are held; outputs
    ``plant_state`` and ``regulator_state`` are exported for users who drive the diagram themselves.
    """
    validate(scenario, "scenario")
    builder = DiagramBuilder()
    aerobat = add_aerobat(builder, scenario.plant)
    plant = aerobat.plant
    generator = builder.AddSystem(Generator(scenario.generator))
    regulators = builder.AddSystem(RegulatorActuators(scenario.regulators))
    commands = builder.AddNamedSystem("regulator_commands", ConstantVectorSource(np.asarray(scenario.regulator_commands)))
    builder.Connect(commands.get_output_port(), regulators.get_commanded_lengths_input_port())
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
    for name, logger in loggers.items():
        logger.set_name(f"{name}_logger")
    builder.ExportOutput(plant.get_state_output_port(), "plant_state")
    builder.ExportOutput(regulators.get_state_output_port(), "regulator_state")
    diagram = builder.Build()
    diagram.set_name("aerobat")
    return AerobatDiagram(diagram, aerobat, generator, regulators, loggers, scenario)


def set_initial_state(handles: AerobatDiagram, root_context) -> None:
    """Sets the wings assembled at the generator's initial crank angle and rate, the regulators at the
    scenario's initial lengths, and the body at the scenario's initial pose and velocity."""
    scenario = handles.scenario
    initial = scenario.initial
    lengths = np.asarray(initial.regulator_lengths)
    plant_context = handles.aerobat.plant.GetMyMutableContextFromRoot(root_context)
    handles.aerobat.set_posture(plant_context, scenario.generator.initial_crank_angle, lengths,
                                scenario.generator.crank_rate)
    handles.regulators.set_state(handles.regulators.GetMyMutableContextFromRoot(root_context), lengths)
    if scenario.plant.free_floating:
        X_WB = RigidTransform(RollPitchYaw(initial.roll_pitch_yaw), initial.position)
        handles.aerobat.set_body_state(plant_context, X_WB, SpatialVelocity(initial.angular_velocity, initial.velocity))


@dataclasses.dataclass
class RunResult:
    """What a run produced."""

    simulator: Simulator
    wall_time: float
    """Wall seconds spent in the simulation."""


def simulate(handles: AerobatDiagram, duration: float | None = None) -> RunResult:
    """Runs the diagram from its initial state for `duration` (default: the scenario's), s."""
    simulator = Simulator(handles.diagram)
    ApplySimulatorConfig(handles.scenario.simulator, simulator)
    set_initial_state(handles, simulator.get_mutable_context())
    simulator.Initialize()
    start = time.perf_counter()
    simulator.AdvanceTo(handles.scenario.duration if duration is None else duration)
    return RunResult(simulator, time.perf_counter() - start)
