"""The regulator servos: second-order response, stroke clamping with a count, the rate limit, the plant's
prismatic joints following them, and the servo faults (a bandwidth of its own, a stuck regulator)."""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from aerobat_drake.diagram import build_diagram, simulate
from aerobat_drake.robot.kinematics import NOMINAL_REGULATOR_LENGTHS, REGULATOR_STROKES
from aerobat_drake.robot.plant import PlantConfig
from aerobat_drake.robot.regulators import RegulatorActuators, RegulatorConfig, RegulatorFaultConfig
from aerobat_drake.scenario import InitialCondition, Scenario

NOMINAL = np.tile(NOMINAL_REGULATOR_LENGTHS, 2)


SERVO_ACCURACY = 1e-9
"""m: how closely the servo's simulated lengths follow the closed form. Continuous, the simulator's
fixed-step RK3 at 0.1 ms (third order; measured 1.1e-10 m for these millimetre steps); discrete, the servo's
exact step matrices (round-off: measured 2e-16 m)."""


def critically_damped_step(t, start, target, wn):
    """L(t) of L̈ = ωn²(target − L) − 2ωn L̇ from rest at `start`."""
    return target - (target - start) * (1 + wn * t) * np.exp(-wn * t)


def run_regulators(command, duration=0.1, config=RegulatorConfig(), faults=RegulatorFaultConfig(), time_step=None):
    builder = DiagramBuilder()
    regulators = builder.AddSystem(RegulatorActuators(config, time_step=time_step, faults=faults))
    source = builder.AddSystem(ConstantVectorSource(np.asarray(command, dtype=float)))
    builder.Connect(source.get_output_port(), regulators.get_commanded_lengths_input_port())
    logger = LogVectorOutput(regulators.get_state_output_port(), builder, 1e-3)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.get_mutable_integrator().set_fixed_step_mode(True)
    simulator.get_mutable_integrator().set_maximum_step_size(1e-4)
    context = simulator.get_mutable_context()
    regulators.set_state(regulators.GetMyMutableContextFromRoot(context), NOMINAL)
    simulator.AdvanceTo(duration)
    log = logger.FindLog(context)
    clamps = regulators.get_clamp_count_output_port().Eval(regulators.GetMyContextFromRoot(context))[0]
    return log.sample_times(), log.data().T, clamps


def test_step_follows_the_analytic_second_order_response():
    command = NOMINAL + np.array([2e-3, -1e-3, 0.5e-3, -0.5e-3, 3e-3, 1e-3])
    t, x, clamps = run_regulators(command)
    expected = critically_damped_step(t[:, None], NOMINAL, command, 100.0)
    np.testing.assert_allclose(x[:, :6], expected, atol=SERVO_ACCURACY)
    assert clamps == 0


SERVO_STEPS = {"continuous": None, "plant_step": 1e-4}


@pytest.mark.parametrize("integration", SERVO_STEPS)
def test_a_servo_of_another_bandwidth_follows_its_own_second_order_response(integration):
    natural_frequencies = [100.0, 40.0, 100.0, 100.0, 100.0, 150.0]
    command = NOMINAL + np.array([2e-3, -1e-3, 0.5e-3, -0.5e-3, 3e-3, 1e-3])
    t, x, _ = run_regulators(command, faults=RegulatorFaultConfig(natural_frequencies=natural_frequencies),
                             time_step=SERVO_STEPS[integration])
    expected = critically_damped_step(t[:, None], NOMINAL, command, np.array(natural_frequencies))
    np.testing.assert_allclose(x[:, :6], expected, atol=SERVO_ACCURACY)


@pytest.mark.parametrize("integration", SERVO_STEPS)
@pytest.mark.parametrize("mode", ["hold", "max"])
def test_a_stuck_regulator_holds_or_runs_to_its_stroke_end_whatever_its_command(mode, integration):
    """Right L5b, stepped down by 1 mm at t = 0, sticks at 20 ms: held, it stays at its length then (rate
    zero); run to its maximum, its servo takes it there from its state then; the others follow their steps."""
    wn, stuck_time = 100.0, 0.02
    command = NOMINAL + np.array([2e-3, -1e-3, 0.5e-3, -0.5e-3, 3e-3, -1e-3])
    faults = RegulatorFaultConfig(stuck_regulator="right_l5b", stuck_time=stuck_time, stuck_mode=mode)
    t, x, _ = run_regulators(command, faults=faults, time_step=SERVO_STEPS[integration])
    np.testing.assert_allclose(x[:, :5], critically_damped_step(t[:, None], NOMINAL[:5], command[:5], wn), atol=SERVO_ACCURACY)
    before, after = t <= stuck_time, t > stuck_time + 1e-9
    np.testing.assert_allclose(x[before, 5], critically_damped_step(t[before], NOMINAL[5], command[5], wn), atol=SERVO_ACCURACY)
    length = critically_damped_step(stuck_time, NOMINAL[5], command[5], wn)  # the state at the stuck time
    rate = (command[5] - NOMINAL[5]) * wn**2 * stuck_time * math.exp(-wn * stuck_time)
    if mode == "hold":
        np.testing.assert_allclose(x[after, 5], length, atol=SERVO_ACCURACY)
        np.testing.assert_array_equal(x[after, 11], 0.0)
    else:  # the critically damped response from (length, rate) to the stroke end
        end, tau = REGULATOR_STROKES[2].maximum, t[after] - stuck_time
        expected = end + ((length - end) + (rate + wn * (length - end)) * tau) * np.exp(-wn * tau)
        np.testing.assert_allclose(x[after, 5], expected, atol=SERVO_ACCURACY)


def test_paper_state_matrices_match_the_servo():
    a, b = RegulatorConfig().state_matrices()
    np.testing.assert_allclose(np.linalg.eigvals(a), [-100.0, -100.0], rtol=1e-6)
    np.testing.assert_allclose(-np.linalg.solve(a, b).ravel(), [1.0, 0.0])  # unit DC gain in length


def test_command_beyond_the_stroke_is_clamped_and_counted():
    upper = REGULATOR_STROKES[1].maximum
    command = NOMINAL.copy()
    command[1] = upper + 5e-3   # left L5a, beyond its stroke
    command[3] = 1e-3           # right L3b, below its stroke
    t, x, clamps = run_regulators(command, duration=0.15)
    # Settled on the stroke end by the critically damped response: (ΔL)(1 + ωn t)e^(−ωn t) left at 0.15 s,
    # 3.5e-8 m for L5a's 7.2 mm and 4e-9 m for L3b's 0.8 mm (measured the same).
    assert x[-1, 1] == pytest.approx(upper, abs=1e-7)
    assert x[-1, 3] == pytest.approx(REGULATOR_STROKES[0].minimum, abs=1e-7)
    assert x[:, 1].max() <= upper + 1e-9
    assert clamps == 2


def test_rate_limit_caps_a_full_stroke_step():
    config = RegulatorConfig()
    command = NOMINAL.copy()
    command[0] = REGULATOR_STROKES[0].maximum
    t, x, _ = run_regulators(command, duration=0.2)
    unlimited_peak = (command[0] - NOMINAL[0]) * config.natural_frequency / math.e
    assert unlimited_peak > config.max_rate  # the limit binds for this step
    assert x[:, 6].max() <= config.max_rate * 1.01  # exceeded by at most one integration step
    assert x[-1, 0] == pytest.approx(command[0], abs=1e-6)  # settled (measured 1.6e-9 m left at 0.2 s)


def test_plant_prismatic_joint_follows_the_servo():
    command = NOMINAL.copy()
    command[1] += 2e-3  # left L5a
    command[5] -= 1e-3  # right L5b
    scenario = Scenario(duration=0.08, plant=PlantConfig(mount="welded"), aerodynamics=False, control=False,
                        initial=InitialCondition(regulator_lengths=list(NOMINAL)),
                        regulator_commands=list(command))
    handles = build_diagram(scenario)
    result = simulate(handles)
    log = handles.loggers["plant_state"].FindLog(result.simulator.get_context())
    joints = log.data()[handles.aerobat.position_indices(["left_l5a", "right_l5b"])].T
    t = log.sample_times()
    wn = scenario.regulators.natural_frequency
    expected = critically_damped_step(t[:, None], NOMINAL[[1, 5]], command[[1, 5]], wn)
    # The joint lags the servo by one plant step and yields a few micrometres under the linkage loads.
    np.testing.assert_allclose(joints, expected, atol=0.02 * 2e-3)


def test_plant_joint_stops_at_the_stroke_limit():
    command = NOMINAL.copy()
    command[0] = 0.05  # left L3b, far beyond its stroke
    scenario = Scenario(duration=0.15, plant=PlantConfig(mount="welded"), aerodynamics=False, control=False,
                        initial=InitialCondition(regulator_lengths=list(NOMINAL)),
                        regulator_commands=list(command))
    handles = build_diagram(scenario)
    result = simulate(handles)
    log = handles.loggers["plant_state"].FindLog(result.simulator.get_context())
    l3b = log.data()[handles.aerobat.position_indices(["left_l3b"])[0]]
    assert l3b.max() < REGULATOR_STROKES[0].maximum + 2e-5
    assert l3b[-1] == pytest.approx(REGULATOR_STROKES[0].maximum, abs=2e-5)
    context = handles.regulators.GetMyContextFromRoot(result.simulator.get_context())
    assert handles.regulators.get_clamp_count_output_port().Eval(context)[0] == 1


def test_state_lives_in_the_context():
    regulators = RegulatorActuators()
    context = regulators.CreateDefaultContext()
    regulators.set_state(context, NOMINAL + 1e-3)
    clone = context.Clone()
    regulators.set_state(context, NOMINAL)
    np.testing.assert_allclose(regulators.get_lengths_output_port().Eval(clone), NOMINAL + 1e-3)
    with pytest.raises(ValueError, match="outside the strokes"):
        regulators.set_state(context, NOMINAL + 0.05)


def test_sampled_commands_are_counted_once_per_sample():
    """With a command held between multiples of a known period (the controller's), each new clamped sample
    is counted once, whatever the number of simulator steps it is held for."""
    from pydrake.systems.primitives import TrajectorySource
    from pydrake.trajectories import PiecewisePolynomial

    period = 0.005
    upper = REGULATOR_STROKES[1].maximum
    samples = [NOMINAL.copy() for _ in range(5)]
    samples[1][1] = upper + 1e-3           # one channel beyond its stroke
    samples[2][1] = upper + 2e-3           # a new sample, still beyond
    samples[3][[1, 4]] = [upper + 2e-3, 0.05]  # two channels beyond
    source = TrajectorySource(PiecewisePolynomial.ZeroOrderHold(period * np.arange(6), np.array(samples + [NOMINAL]).T))
    builder = DiagramBuilder()
    regulators = builder.AddSystem(RegulatorActuators(RegulatorConfig(), command_period=period))
    builder.AddSystem(source)
    builder.Connect(source.get_output_port(), regulators.get_commanded_lengths_input_port())
    simulator = Simulator(builder.Build())
    simulator.get_mutable_integrator().set_fixed_step_mode(True)
    simulator.get_mutable_integrator().set_maximum_step_size(1e-4)
    regulators.set_state(regulators.GetMyMutableContextFromRoot(simulator.get_mutable_context()), NOMINAL)
    simulator.AdvanceTo(5.5 * period)
    context = regulators.GetMyContextFromRoot(simulator.get_context())
    assert regulators.get_clamp_count_output_port().Eval(context)[0] == 1 + 1 + 2


def test_round_off_at_a_stroke_end_is_not_counted():
    command = NOMINAL.copy()
    command[0] = REGULATOR_STROKES[0].maximum * (1 + 1e-15)  # an optimiser's command on the bound
    command[2] = REGULATOR_STROKES[2].maximum + 1e-6          # one micrometre beyond: a real clamp
    _, x, clamps = run_regulators(command, duration=0.01)
    assert clamps == 1
