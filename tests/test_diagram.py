"""The diagram builder and runner: named systems and ports, and a loud stop when the state diverges."""

import numpy as np
import pytest

import aerobat_drake.diagram as diagram_module
from aerobat_drake.diagram import SimulationDiverged, build_diagram, simulate
from aerobat_drake.robot.plant import PlantConfig
from aerobat_drake.scenario import Scenario


def test_systems_and_ports_are_named():
    handles = build_diagram(Scenario(duration=0.01))
    names = {system.get_name() for system in handles.diagram.GetSystems()}
    assert {"aerobat_plant", "generator", "regulators"} <= names
    outputs = {handles.diagram.get_output_port(i).get_name() for i in range(handles.diagram.num_output_ports())}
    assert {"plant_state", "regulator_state"} <= outputs


def test_a_non_finite_state_stops_the_run_naming_the_system_and_time(monkeypatch):
    original = diagram_module.set_initial_state

    def poisoned(handles, root_context):
        original(handles, root_context)
        regulators_context = handles.regulators.GetMyMutableContextFromRoot(root_context)
        x = handles.regulators.servo_state(regulators_context)
        handles.regulators.set_state(regulators_context, x[:6], np.concatenate([[np.nan], x[7:]]))

    monkeypatch.setattr(diagram_module, "set_initial_state", poisoned)
    handles = build_diagram(Scenario(duration=0.05, plant=PlantConfig(mount="welded"), aerodynamics=False, control=False))
    with pytest.raises(SimulationDiverged, match=r"'regulators'.*t = 0\.0"):
        simulate(handles)
