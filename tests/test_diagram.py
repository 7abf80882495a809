"""The diagram builder and runner: named systems and ports, and a loud stop when the state diverges."""

import io
import re
import sys

import numpy as np
import pytest

import aerobat_drake.diagram as diagram_module
from aerobat_drake.diagram import AerobatDiagram, SimulationDiverged, build_diagram, simulate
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


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def _bench_flight() -> AerobatDiagram:
    """0.1 s of flapping on the bench (welded, no air, no controller): the cheapest flight the runner runs."""
    return build_diagram(Scenario(duration=0.1, plant=PlantConfig(mount="welded"), aerodynamics=False, control=False))


def test_off_a_terminal_the_progress_is_one_line_per_tenth_of_the_flight(monkeypatch):
    log = io.StringIO()  # a log file: not a terminal
    monkeypatch.setattr(sys, "stderr", log)
    simulate(_bench_flight(), progress=True, check_interval=0.001)  # 100 checks
    text = log.getvalue()
    assert "\r" not in text
    lines = text.splitlines()
    assert len(lines) == diagram_module.PROGRESS_LINES == 10
    simulated = [float(re.search(r"t = +([0-9.]+) / 0\.100 s", line).group(1)) for line in lines]
    # Each line is written at the first check past its tenth: the checks are 1 ms apart, a tenth is 10 ms.
    assert simulated == pytest.approx([0.01 * k for k in range(1, 11)], abs=1e-9)


def test_on_a_terminal_the_progress_is_one_line_redrawn_in_place(monkeypatch):
    terminal = _Terminal()
    monkeypatch.setattr(sys, "stderr", terminal)
    simulate(_bench_flight(), progress=True, check_interval=0.01)  # 10 checks
    text = terminal.getvalue()
    # A frame per check: 10, or 11 when the checks' summed time falls short of 0.1 s by round-off.
    assert text.count("\r") in (10, 11)
    assert text.count("\n") == 1 and text.endswith("\n")  # the line ends once, when the flight does
    assert "t =  0.100 / 0.100 s" in text.split("\r")[-1]
