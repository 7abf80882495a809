"""The throttle in the loop: the cycle MPC on the level trim's map commands the flapping frequency to hold
or change the altitude."""

import numpy as np
import pytest

from aerobat_drake.diagram import build_diagram, simulate
from aerobat_drake.scenario import Scenario


@pytest.fixture(scope="module")
def flights():
    """0.8 s of level flight (no bank, ten wing beats) asked to hold the start's altitude, to be 1 m higher,
    or 1 m lower: the logs of each."""
    runs = {}
    for target in (-1.0, 0.0, 1.0):
        scenario = Scenario(duration=0.8)
        scenario.reference.roll_steps = [[0.0, 0.0]]
        scenario.reference.altitude_steps = [[0.0, target]]
        handles = build_diagram(scenario)
        context = simulate(handles).simulator.get_context()
        runs[target] = (handles, {name: logger.FindLog(context) for name, logger in handles.loggers.items()})
    return runs


def test_asked_to_climb_it_flaps_faster_and_asked_to_sink_slower(flights):
    start = Scenario().generator.frequency
    final = {target: logs["flap_frequency"].data()[0, -1] for target, (_, logs) in flights.items()}
    assert final[1.0] > start > final[-1.0]
    assert final[-1.0] < final[0.0] < final[1.0]


def test_the_altitude_follows_the_way_it_is_asked(flights):
    """The altitude over the last wing beat, a cycle's mean: the body bobs by centimetres within each beat,
    as much as the climb's first 0.8 s move it."""
    altitude = {}
    for target, (handles, logs) in flights.items():
        t = logs["plant_state"].sample_times()
        last_beat = t >= t[-1] - 1.0 / handles.scenario.generator.frequency
        altitude[target] = handles.aerobat.body_history(logs["plant_state"].data()).p_WB[last_beat, 2].mean()
    assert altitude[-1.0] < altitude[0.0] < altitude[1.0]


def test_the_frequency_stays_in_its_range_and_ramps_no_faster_than_the_motor(flights):
    for handles, logs in flights.values():
        generator = handles.scenario.generator
        f = logs["flap_frequency"].data()[0]
        dt = np.diff(logs["flap_frequency"].sample_times())
        assert np.all((f >= generator.frequency_range[0]) & (f <= generator.frequency_range[1]))
        assert np.all(np.abs(np.diff(f)) <= generator.max_frequency_rate * dt * (1 + 1e-9))
