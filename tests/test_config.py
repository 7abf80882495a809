"""Configuration: the scenario files load, and each kind of bad input fails at load time naming the field."""

from pathlib import Path

import pytest

from aerobat_drake.config import ConfigError
from aerobat_drake.scenario import Scenario, load_scenario

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


@pytest.mark.parametrize("path", sorted(SCENARIOS.glob("*.yaml")), ids=lambda p: p.name)
def test_shipped_scenarios_load(path):
    assert isinstance(load_scenario(path), Scenario)


def test_defaults_are_the_papers_values():
    from aerobat_drake.flight.trim_file import free_flight
    from aerobat_drake.robot.generator import GeneratorConfig

    scenario = load_scenario(data="{}")
    assert GeneratorConfig().frequency == 10.0  # the paper's; the default flight starts at the level trim's
    assert scenario.generator.frequency == free_flight()["frequency"]
    assert scenario.plant.time_step == 1e-4
    assert scenario.regulators.natural_frequency == 100.0
    assert scenario.regulators.damping_ratio == 1.0
    assert scenario.plant.model.total_mass == pytest.approx(23.672e-3)


@pytest.mark.parametrize("yaml_text, field", [
    ("plnt: {}", r"scenario\.plnt is not a known field"),
    ("plant: {time_stepp: 1.0e-4}", r"scenario\.plant\.time_stepp is not a known field"),
    ("plant: {time_step: fast}", r"scenario\.plant\.time_step = 'fast' .* must be a number"),
    ("generator: {frequency: [10]}", r"scenario\.generator\.frequency .* must be a number"),
    ("plant: {mount: 3}", r"scenario\.plant\.mount .* must be a string"),
    ("plant: {mount: hovering}", r"scenario\.plant\.mount = 'hovering' .* one of"),
    ("plant: {model: {body_mass: 0.0}}", r"scenario\.plant\.model\.body_mass = 0\.0 .* > 0"),
    ("plant: {model: {radius_mass: -1.0e-3}}", r"scenario\.plant\.model\.radius_mass .* > 0"),
    ("generator: {frequency: 0.0}", r"scenario\.generator\.frequency = 0\.0 .* > 0"),
    ("generator: {frequency: -10.0}", r"scenario\.generator\.frequency"),
    ("regulators: {l3b_stroke: [0.02, 0.006]}", r"scenario\.regulators\.l3b_stroke .* min < max"),
    ("regulators: {l5a_stroke: [0.005, 0.012]}", r"scenario\.regulators\.l5a_stroke .* inside"),
    ("plant: {time_step: 0.0}", r"scenario\.plant\.time_step = 0\.0 .* > 0"),
    ("plant: {time_step: -1.0e-4}", r"scenario\.plant\.time_step"),
    ("duration: 0", r"scenario\.duration"),
    ("initial: {regulator_lengths: [0.0067, 0.011, 0.010]}", r"scenario\.initial\.regulator_lengths .* 6"),
    ("initial: {regulator_lengths: [0.03, 0.01118, 0.01, 0.00671, 0.01118, 0.01]}",
     r"scenario\.initial\.regulator_lengths\[0\]"),
    ("simulator: {max_step: 1.0e-4}", r"scenario\.simulator\.max_step is not a known field"),
    ("simulator: {integration_scheme: rk4}", r"scenario\.simulator\.integration_scheme = 'rk4'"),
    ("trim: {throttle_headroom: 5.5}", r"scenario\.trim\.throttle_headroom = 5\.5 .* no frequency above"),
])
def test_bad_configuration_names_the_field(yaml_text, field):
    with pytest.raises(ConfigError, match=field):
        load_scenario(data=yaml_text)


def test_loading_is_layered_a_file_over_the_defaults_and_data_over_the_file(tmp_path):
    from aerobat_drake.control import Collocation, CycleMPC

    path = tmp_path / "stand.yaml"
    path.write_text("duration: 2.0\ncontroller: !Collocation {period: 0.01}\n")
    scenario = load_scenario(path, data="controller: {knots: 7}\nplant: {mount: roll_gimbal}\n")
    # An untagged mapping keeps the type it is merged into, and a field no layer sets keeps its default.
    assert isinstance(scenario.controller, Collocation)
    assert (scenario.duration, scenario.controller.period, scenario.controller.knots) == (2.0, 0.01, 7)
    assert scenario.plant.mount == "roll_gimbal" and scenario.plant.time_step == Scenario().plant.time_step
    base = load_scenario(data="controller: {horizon: 4}\n")
    assert isinstance(base.controller, CycleMPC) and base.controller.horizon == 4
    over = load_scenario(data="duration: 1.0\n", defaults=base)  # over given defaults, which are left alone
    assert (over.duration, over.controller.horizon, base.duration) == (1.0, 4, Scenario().duration)
    switched = load_scenario(data="controller: !Collocation {}\n", defaults=base)
    assert switched.controller == Collocation()  # a tag of another type starts from that type's defaults


def test_a_scenario_file_can_start_from_another(tmp_path):
    (tmp_path / "base.yaml").write_text("duration: 2.0\ngenerator: {frequency: 11.0}\n")
    path = tmp_path / "child.yaml"
    path.write_text("base_scenario: base.yaml\nduration: 3.0\n")
    scenario = load_scenario(path)
    assert (scenario.duration, scenario.generator.frequency) == (3.0, 11.0)  # the child's over the base's
    path.write_text("base_scenario: base.yaml\nduration: -1.0\n")
    with pytest.raises(ConfigError, match=r"scenario\.duration = -1\.0 .* in .*child\.yaml"):
        load_scenario(path)
    path.write_text("base_scenario: [base.yaml]\n")
    with pytest.raises(ConfigError, match=r"scenario\.base_scenario .* must be the path of a scenario file"):
        load_scenario(path)


def test_bad_file_names_the_file(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("generator: {frequency: 0.0}\n")
    with pytest.raises(ConfigError, match="bad.yaml"):
        load_scenario(path)


def test_banking_turn_file_is_the_code_default():
    from pydrake.common.yaml import yaml_dump_typed

    assert yaml_dump_typed(load_scenario(SCENARIOS / "banking_turn.yaml")) == yaml_dump_typed(Scenario())


def test_default_initial_condition_and_pitch_are_the_trim_files_free_flight():
    import json

    from aerobat_drake.flight.trim_file import TRIM_FILE

    flight = json.loads(TRIM_FILE.read_text())["free_flight"]
    scenario = Scenario()
    initial = scenario.initial
    assert initial.roll_pitch_yaw == [flight["state"][0], flight["state"][1], 0.0]
    assert initial.velocity == flight["state"][5:8]
    assert initial.regulator_lengths == flight["regulator_lengths"] * 2
    assert initial.wagner_states == flight["wagner_states"]
    assert scenario.reference.pitch_steps == [[0.0, flight["mean_pitch"]]]
