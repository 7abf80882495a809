"""Periodic orbits as model files: the shipped orbit is the flight the code flies, it is periodic, and a scenario
whose robot has no orbit on file is refused when it loads, naming the field that reads it."""

import dataclasses

import numpy as np
import pytest

from aerobat_drake.config import ConfigError
from aerobat_drake.diagram import build_diagram, fly_periodic_orbit
from aerobat_drake.flight.periodic_orbit import find_orbit, orbit_key, orbit_scenario, periodic_history, register
from aerobat_drake.scenario import SCENARIO_DIRECTORY, load_scenario

CASCADE = SCENARIO_DIRECTORY / "banking_turn_cascade.yaml"


@pytest.fixture(scope="module")
def cascade():
    return load_scenario(CASCADE)


def test_the_shipped_orbit_is_the_one_the_code_flies_and_it_repeats(cascade):
    samples = cascade.controller.orbit_samples
    flown = fly_periodic_orbit(cascade, samples)
    shipped = periodic_history(cascade, samples)
    np.testing.assert_array_equal(flown.history, shipped)  # the same flight, written with float repr: exact
    # One wing beat of the trimmed start returns to it within the orbit search's Newton stopping rule
    # (flight.flap_cycle.periodic_orbit: each residual within 1e-2 of its typical size, 0.01 rad of pitch,
    # 0.1 rad/s of pitch rate, 0.01 m/s of speed and climb); the symmetric gait's lateral state stays at zero
    # to round-off.
    longitudinal = [1, 3, 5, 7]  # pitch, ωy, vx, vz
    residual = np.abs(shipped[-1] - shipped[0])
    assert np.all(residual[longitudinal] <= 1e-2 * np.array([0.01, 0.1, 0.01, 0.01]))
    assert np.all(residual[[0, 2, 4, 6]] <= 1e-9)


def test_the_key_ignores_what_the_flight_without_a_controller_does_not_read(cascade):
    nominal = orbit_scenario(cascade, 200)
    unread = dataclasses.replace(nominal, duration=nominal.duration, fidelity="fast",
                                 visualization=dataclasses.replace(nominal.visualization, force_scale=2.0))
    assert orbit_key(unread) == orbit_key(nominal)
    heavier = dataclasses.replace(nominal, plant=dataclasses.replace(nominal.plant, model=dataclasses.replace(
        nominal.plant.model, body_mass=nominal.plant.model.body_mass + 1e-3)))
    assert orbit_key(heavier) != orbit_key(nominal)


def test_a_robot_without_its_orbit_on_file_is_refused_when_it_loads():
    with pytest.raises(ConfigError, match=r"scenario\.controller needs the periodic orbit.*aerobat-trim --orbits"):
        load_scenario(CASCADE, data="plant: {time_step: 2.0e-4}")
    # A study that changes the robot flies the orbit first and registers it for the process.
    scenario = load_scenario(CASCADE, data="plant: {time_step: 2.0e-4}", check_orbits=False)
    assert find_orbit(scenario, scenario.controller.orbit_samples) is None
    register(fly_periodic_orbit(scenario, scenario.controller.orbit_samples))
    assert build_diagram(load_scenario(CASCADE, data="plant: {time_step: 2.0e-4}")).controller is not None
