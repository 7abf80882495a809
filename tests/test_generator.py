"""The generator: the crank's phase integrates the commanded frequency exactly, within the frequency range
and the motor's rate limit; without a command it is the paper's constant frequency, to the bit."""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from aerobat_drake.config import ConfigError
from aerobat_drake.robot.generator import Generator, GeneratorConfig


def run(config: GeneratorConfig, command: float | None, times):
    """[θ1, θ̇1, f] of the generator alone at `times` (s), its command fixed (or unconnected)."""
    generator = Generator(config)
    simulator = Simulator(generator)
    context = simulator.get_mutable_context()
    if command is not None:
        generator.get_frequency_command_input_port().FixValue(context, [command])
    simulator.Initialize()
    rows = []
    for t in times:
        simulator.AdvanceTo(t)
        state = generator.get_crank_desired_state_output_port().Eval(context)
        rows.append([state[0], state[2], generator.get_flap_frequency_output_port().Eval(context)[0]])
    return np.array(rows)


def test_without_a_command_the_phase_is_the_constant_frequency_to_the_bit():
    config = GeneratorConfig()
    times = np.linspace(0.0, 0.73, 41)
    for command in (None, config.frequency):  # unconnected, or commanding what it runs at
        rows = run(config, command, times)
        assert [row[0] for row in rows] == [config.crank_angle(t) for t in times]
        assert np.all(rows[:, 1] == config.crank_rate)


def test_the_phase_integrates_a_rate_limited_frequency_ramp_exactly():
    """A step command from 10 to 12 Hz at 20 Hz/s: f = 10 + 20 t up to 0.1 s, then 12 Hz; the phase is the
    integral, θ0 + 2π(10 t + 10 t²), then + 2π·12 (t − 0.1). The plan is exact arithmetic of a piecewise
    linear rate, so it matches the closed form to round-off (1e-12 rad on phases of ~10 rad)."""
    config = GeneratorConfig(frequency=10.0, max_frequency_rate=20.0)
    times = np.linspace(0.0, 0.3, 61)
    rows = run(config, 12.0, times)
    ramp = np.minimum(times, 0.1)
    frequency = 10.0 + 20.0 * ramp
    phase = config.initial_crank_angle + 2 * math.pi * (10.0 * ramp + 10.0 * ramp**2 + 12.0 * (times - ramp))
    np.testing.assert_allclose(rows[:, 2], frequency, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rows[:, 1], 2 * math.pi * frequency, rtol=0, atol=1e-11)
    np.testing.assert_allclose(rows[:, 0], phase, rtol=0, atol=1e-12 * np.max(np.abs(phase)))


@pytest.mark.parametrize("command, bound", [(40.0, 15.0), (0.5, 6.0)])
def test_the_frequency_stays_in_its_range_and_changes_no_faster_than_the_motor_allows(command, bound):
    config = GeneratorConfig(frequency=10.0, frequency_range=[6.0, 15.0], max_frequency_rate=25.0)
    times = np.arange(0.0, 0.5, 1e-3)
    frequency = run(config, command, times)[:, 2]
    assert np.all((frequency >= 6.0 - 1e-12) & (frequency <= 15.0 + 1e-12))
    assert np.max(np.abs(np.diff(frequency))) <= 25.0 * 1e-3 * (1 + 1e-9)
    assert frequency[-1] == pytest.approx(bound, abs=1e-12)  # it got there (0.2 s at the limit) and stays


def test_a_frequency_outside_its_range_is_refused_naming_the_field():
    with pytest.raises(ConfigError, match=r"generator\.frequency = 20\.0 is invalid: must lie in \[6\.0, 15\.0\]"):
        Generator(GeneratorConfig(frequency=20.0))
    with pytest.raises(ConfigError, match=r"generator\.frequency_range"):
        GeneratorConfig(frequency_range=[12.0, 8.0]).validate("generator")
