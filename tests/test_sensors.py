"""The flap-cycle mean filter against a linear trend plus a periodic swing, and its angle unwrapping; the
reference's pitch steps."""

import math

import numpy as np
import pytest

from aerobat_drake.control.reference import ReferenceConfig, make_reference_source
from aerobat_drake.sensing.body_sensor import CycleMeanFilter

T, DT = 0.1, 0.005


def signal(t):
    """A linear trend plus swings at the flap frequency and its third harmonic (2 entries)."""
    return np.array([0.3 + 2.0 * t + 0.5 * math.sin(2 * math.pi * t / T) + 0.1 * math.cos(6 * math.pi * t / T),
                     -1.0 - 0.4 * t + 0.2 * math.cos(2 * math.pi * t / T + 0.3)])


def test_cycle_mean_of_a_trend_plus_a_periodic_swing_is_the_trend():
    system = CycleMeanFilter(2, T, DT)
    context = system.CreateDefaultContext()
    n = system.samples_per_cycle
    assert n == 20
    t = 0.537
    system.set_history(context, np.array([signal(t - (n - k) * DT) for k in range(n)]))
    system.get_input_port().FixValue(context, signal(t))
    np.testing.assert_allclose(system.get_output_port().Eval(context), [0.3 + 2.0 * t, -1.0 - 0.4 * t], atol=1e-12)


def test_the_update_shifts_the_history_and_a_run_tracks_the_trend():
    system = CycleMeanFilter(2, T, DT)
    context = system.CreateDefaultContext()
    n = system.samples_per_cycle
    for k in range(3 * n):  # from no history: the first input held, then a cycle of real samples
        t = k * DT
        context.SetTime(t)
        system.get_input_port().FixValue(context, signal(t))
        if k >= n:
            np.testing.assert_allclose(system.get_output_port().Eval(context), [0.3 + 2.0 * t, -1.0 - 0.4 * t],
                                       atol=1e-12)
        context.SetDiscreteState(system.EvalUniquePeriodicDiscreteUpdate(context).get_vector().CopyToVector())


def test_angles_are_unwrapped_against_the_current_sample():
    """A yaw turning steadily through +π (samples wrapped to (−π, π]): the cycle mean of a linear trend
    is its current value, −π + 0.05 here, not an average across the 2π jump."""
    system = CycleMeanFilter(1, T, DT, angles=(0,))
    context = system.CreateDefaultContext()
    n = system.samples_per_cycle
    rate = 3.0  # rad/s: 0.3 rad per cycle, so the window crosses the wrap

    def wrapped(a):
        return (a + math.pi) % (2 * math.pi) - math.pi

    system.set_history(context, np.array([[wrapped(math.pi + 0.05 - rate * (n - k) * DT)] for k in range(n)]))
    system.get_input_port().FixValue(context, [wrapped(math.pi + 0.05)])
    assert system.get_output_port().Eval(context)[0] == pytest.approx(-math.pi + 0.05, abs=1e-12)


def test_filter_needs_whole_samples_per_cycle():
    with pytest.raises(ValueError, match="whole number"):
        CycleMeanFilter(1, 0.1, 0.003)


def test_reference_steps_both_angles_and_the_altitude():
    config = ReferenceConfig(roll_steps=[[0.0, 0.0], [1.0, 0.2]], pitch_steps=[[0.0, -0.17], [1.5, -0.26]])
    source = make_reference_source(config, 3.0, initial_altitude=2.5)
    context = source.CreateDefaultContext()
    for t, expected in ((0.5, [0.0, -0.17, 2.5]), (1.2, [0.2, -0.17, 2.5]), (2.0, [0.2, -0.26, 2.5])):
        context.SetTime(t)
        np.testing.assert_allclose(source.get_output_port().Eval(context), expected)
        np.testing.assert_allclose(config.at(t, initial_altitude=2.5), expected)
    assert config.initial_pitch == -0.17
    config.altitude_steps = [[0.0, 0.0], [1.8, 1.0]]
    source = make_reference_source(config, 3.0, initial_altitude=2.5)
    context = source.CreateDefaultContext()
    context.SetTime(2.0)
    np.testing.assert_allclose(source.get_output_port().Eval(context), [0.2, -0.26, 1.0])
