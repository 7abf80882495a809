"""The cycle-scale controller: its program against a hand-solved least-squares problem, its strokes, its
reference, the shipped flap-cycle model against one wing beat of the full model, and the LeafSystem's
failure policy and statistics."""

import json
import math

import numpy as np
import pytest

from aerobat_drake.config import ConfigError, load_typed
from aerobat_drake.control import STATISTICS
from aerobat_drake.control.cycle_mpc import CycleMPC, CycleMPCController, CycleMPCProgram
from aerobat_drake.flight.flap_cycle_model import DEFAULT_FLAP_CYCLE_MODEL_FILE, FlapCycleModel

LOWER = np.array([5.877e-3, 9.792e-3, 8.759e-3] * 2)
UPPER = np.array([20.13e-3, 18.428e-3, 11.655e-3] * 2)


def toy_model(seed=3) -> FlapCycleModel:
    """A random stable-ish map about mid-stroke lengths."""
    rng = np.random.default_rng(seed)
    A = 0.5 * np.eye(8) + 0.05 * rng.normal(size=(8, 8))
    return FlapCycleModel(A=A, B_held=20.0 * rng.normal(size=(8, 6)), B_step=10.0 * rng.normal(size=(8, 6)),
                          state=0.1 * rng.normal(size=8), lengths=0.5 * (LOWER + UPPER), mean_pitch=-0.1,
                          mean_velocity=np.array([2.0, 0.0, -0.2]), period=0.1, lengths_min=LOWER, lengths_max=UPPER)


def osqp_tolerances(program, commands):
    """What OSQP's stopping rule guarantees for a solution (N, 6) of the program, from its settings
    (unscaled termination, no polishing): (primal, distance).

    primal: |U − z|∞ ≤ eps_abs + eps_rel·max(|U|∞, |z|∞), z the solver's copy of U in the strokes: a
    command at a stroke is within this of it. distance: the dual residual r = HU + g + y (y the strokes'
    multipliers) is within eps_abs + eps_rel·max(|HU|∞, |y|∞, |g|∞); with no stroke active y = 0, so
    |U − U*|₂ = |H⁻¹r|₂ ≤ √(6N)·|r|∞ / λ_min(H) (H ≥ 2r I > 0, strictly convex). U = Ω − L*, m."""
    options = program._options.options["OSQP"]
    eps_abs, eps_rel = options["eps_abs"], options["eps_rel"]
    hessian, gradient = program._hessian, program._cost.evaluator().b()
    u = (np.asarray(commands) - program.model.lengths).ravel()
    primal = eps_abs + eps_rel * np.abs(u).max()
    dual = eps_abs + eps_rel * max(np.abs(hessian @ u).max(), np.abs(gradient).max())
    return primal, math.sqrt(u.size) * dual / np.linalg.eigvalsh(hessian)[0]


def test_program_solves_the_least_squares_problem_it_states():
    """With the strokes out of reach, the QP's commands minimise the stated cost: compare with the normal
    equations of the same cost written as one stacked least-squares problem."""
    model = toy_model()
    config = CycleMPC(horizon=4)
    program = CycleMPCProgram(model, config)
    rng = np.random.default_rng(5)
    x = model.state + 1e-4 * rng.normal(size=8)
    lengths = model.lengths + 1e-5 * rng.normal(size=6)
    u, result = program.solve(x, lengths, roll=0.001, pitch=model.mean_pitch + 0.001)
    assert result.is_success()
    F, G, _ = model.augmented
    n = config.horizon
    z0 = np.concatenate([x - model.state, lengths - model.lengths])
    x_ref = program.reference_state(0.001, model.mean_pitch + 0.001) - model.state
    Q = np.diag(config.state_weights)
    P = program._weights[-14:, -14:] - np.pad(Q, ((0, 6), (0, 6)))  # the terminal block minus Q

    def residuals(U):
        U = U.reshape(n, 6)
        z, rows, previous = z0, [], z0[8:]
        for i in range(n):
            rows.append(math.sqrt(config.command_weight) * U[i])
            rows.append(math.sqrt(config.command_change_weight) * (U[i] - previous))
            previous = U[i]
            z = F @ z + G @ U[i]
            rows.append(np.sqrt(config.state_weights) * (z[:8] - x_ref))
        e = z - np.concatenate([x_ref, np.zeros(6)])
        rows.append(np.linalg.cholesky(P + 1e-15 * np.eye(14)).T @ e)
        return np.concatenate(rows)

    # the residuals are affine in U: solve by least squares on their Jacobian
    U0 = np.zeros(6 * n)
    r0 = residuals(U0)
    J = np.stack([residuals(U0 + np.eye(6 * n)[k]) - r0 for k in range(6 * n)], axis=1)
    expected = np.linalg.lstsq(J, -r0, rcond=None)[0].reshape(n, 6) + model.lengths
    assert np.all((expected > LOWER) & (expected < UPPER))
    # Within what OSQP's stopping rule leaves (4e-11 m here; measured 2e-17), plus the reference's
    # round-off (the least-squares Jacobian is exact: the residuals are affine).
    _, distance = osqp_tolerances(program, u)
    np.testing.assert_allclose(u, expected, atol=distance + 1e-12 * np.abs(expected - model.lengths).max())


def test_commands_stay_inside_the_strokes_when_the_reference_asks_too_much():
    model = toy_model()
    program = CycleMPCProgram(model, CycleMPC())
    u, result = program.solve(model.state, model.lengths, roll=math.radians(80.0), pitch=-1.2)
    assert result.is_success()
    assert np.all(u >= LOWER) and np.all(u <= UPPER)  # clipped: OSQP's round-off beyond a stroke removed
    primal, _ = osqp_tolerances(program, u)  # 1e-8 m: an active stroke's command is within it of the stroke
    assert np.any(np.isclose(u, LOWER, atol=primal, rtol=0) | np.isclose(u, UPPER, atol=primal, rtol=0))


def test_reference_is_the_periodic_flight_at_the_references_roll_and_mean_pitch():
    model = toy_model()
    program = CycleMPCProgram(model, CycleMPC())
    x = program.reference_state(0.2, -0.3)
    assert x[0] == 0.2
    assert x[1] == pytest.approx(-0.3 + model.state[1] - model.mean_pitch)  # the cycle's start, not its mean
    np.testing.assert_array_equal(x[2:], model.state[2:])
    u, _ = program.solve(model.state, model.lengths, roll=model.state[0], pitch=model.mean_pitch)
    # At rest there: the optimum is U* = 0 (g = 0), and OSQP's stopping rule leaves |U|₂ ≤ 4e-14 m.
    _, distance = osqp_tolerances(program, u)
    np.testing.assert_allclose(u, np.tile(model.lengths, (program.config.horizon, 1)), atol=distance)


def test_shipped_model_predicts_one_wing_beat_of_the_full_model():
    """From the trimmed flight with the pitch 0.2° higher, the roll rate up by 0.05 rad/s, both L5b
    commanded 0.05 mm longer and the frequency 0.1 Hz higher, the linear map predicts the full model's state
    after one wing beat (one turn of the crank), and its altitude gain: within 15 % of each predicted
    change that is at least 10 % of the largest one (the rest to 5 % of the largest). (A differential
    command would show its second-order pitch response, a symmetric effect the linear map does not carry.)"""
    from aerobat_drake.diagram import build_diagram
    from aerobat_drake.flight.flap_cycle import FlapCycleMap
    from aerobat_drake.flight.trim_file import TRIM_FILE
    from aerobat_drake.scenario import Scenario

    model = FlapCycleModel.load()
    flight = json.loads(TRIM_FILE.read_text())["free_flight"]
    cycle_map = FlapCycleMap(build_diagram(Scenario(control=False)))
    dx = np.zeros(8)
    dx[1], dx[2] = math.radians(0.2), 0.05
    du = np.array([0.0, 0.0, 5e-5, 0.0, 0.0, 5e-5, 0.1])
    assert model.frequency == flight["frequency"]  # the model has the throttle
    base = cycle_map.run(model.state, model.lengths, flight["wagner_states"], frequency=model.frequency)
    moved = cycle_map.run(model.state + dx, model.lengths, flight["wagner_states"], commands=model.lengths + du[:6],
                          frequency=model.frequency, frequency_command=model.frequency + du[6])
    change = np.append(moved.state - base.state, moved.altitude_change - base.altitude_change)
    predicted = np.append(model.A @ dx + model.B_step @ du, model.altitude_A @ dx + model.altitude_B_step @ du)
    for rows in (slice(0, 8), slice(8, 9)):  # the state, the altitude gain (m): each against its own scale
        scale = np.abs(predicted[rows]).max()
        large = np.abs(predicted[rows]) >= 0.1 * scale
        np.testing.assert_allclose(change[rows][large], predicted[rows][large], rtol=0.15)
        assert np.abs(change[rows][~large] - predicted[rows][~large]).max(initial=0.0) < 0.05 * scale


def test_model_file_round_trips_and_a_bad_one_is_named(tmp_path):
    model = FlapCycleModel.load(DEFAULT_FLAP_CYCLE_MODEL_FILE)
    path = tmp_path / "model.json"
    model.to_json(path)
    again = FlapCycleModel.load(path)
    np.testing.assert_array_equal(again.A, model.A)
    np.testing.assert_array_equal(again.lengths, model.lengths)
    data = json.loads(path.read_text())
    data["A"] = data["A"][:3]
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=r"model\.json.*FlapCycleModel\.A must have shape \(8, 8\)"):
        FlapCycleModel.load(path)


def test_controller_system_holds_the_last_command_on_a_failed_solve_and_counts_it():
    model = toy_model()
    controller = CycleMPCController(model, CycleMPC())
    context = controller.CreateDefaultContext()
    controller.body_state_input.FixValue(context, np.concatenate([model.state[:2], [0.0], model.state[2:5]]))
    controller.regulator_state_input.FixValue(context, np.concatenate([model.lengths, np.zeros(6)]))
    controller.reference_input.FixValue(context, [0.1, model.mean_pitch, 0.0])
    controller.air_velocity_input.FixValue(context, model.state[5:8])
    updates = controller.EvalUniquePeriodicDiscreteUpdate(context)
    first = updates.get_vector(0).CopyToVector()
    context.SetDiscreteState(0, first)
    context.SetDiscreteState(1, updates.get_vector(1).CopyToVector())
    assert np.max(np.abs(first - model.lengths)) > 1e-6  # it acts on the roll reference
    controller.body_state_input.FixValue(context, np.full(6, np.nan))
    updates = controller.EvalUniquePeriodicDiscreteUpdate(context)
    np.testing.assert_array_equal(updates.get_vector(0).CopyToVector(), first)
    stats = updates.get_vector(1).CopyToVector()
    assert stats[STATISTICS.index("solves")] == 2 and stats[STATISTICS.index("failures")] == 1
    assert np.all(np.isfinite(stats))


def test_config_names_bad_fields():
    with pytest.raises(ConfigError, match=r"cycle_mpc\.state_weights"):
        CycleMPC(state_weights=[1.0] * 7).validate("cycle_mpc")
    with pytest.raises(ConfigError, match=r"scenario\.controller\.solver"):
        from aerobat_drake.scenario import Scenario

        load_typed(Scenario, data="controller: !CycleMPC {solver: gurobi}\n")


def toy_throttle_model(seed=4) -> FlapCycleModel:
    """A toy map with the frequency as a seventh input (f* = 12 Hz) and the altitude gain."""
    base = toy_model(seed)
    rng = np.random.default_rng(seed + 1)
    return FlapCycleModel(A=base.A, B_held=np.hstack([base.B_held, rng.normal(size=(8, 1))]),
                          B_step=np.hstack([base.B_step, rng.normal(size=(8, 1))]), state=base.state,
                          lengths=base.lengths, mean_pitch=base.mean_pitch, mean_velocity=base.mean_velocity,
                          period=1 / 12, lengths_min=LOWER, lengths_max=UPPER, frequency=12.0,
                          altitude_A=0.01 * rng.normal(size=8), altitude_B_held=np.append(rng.normal(size=6), 0.01),
                          altitude_B_step=np.append(rng.normal(size=6), 0.005), altitude_change=0.002)


def test_the_throttled_program_solves_its_stated_problem_with_the_altitude_and_the_frequency():
    """The QP with the frequency and the altitude against the same cost written as one stacked
    least-squares problem, rolled out by the model's own equations (module flap_cycle_model) step by step:
    x, the altitude above its reference (accumulating the periodic flight's climb Δz* every cycle), the
    actuators; weights on the lengths and the frequency apart. The frequency's per-cycle bound is left
    inactive (small offsets)."""
    from aerobat_drake.robot.generator import GeneratorConfig

    model = toy_throttle_model()
    config = CycleMPC(horizon=3)
    program = CycleMPCProgram(model, config, GeneratorConfig(frequency=12.0))
    rng = np.random.default_rng(6)
    x = model.state + 1e-4 * rng.normal(size=8)
    actuators = np.append(model.lengths + 1e-5 * rng.normal(size=6), 12.05)
    altitude_error = -0.02
    u, result = program.solve(x, actuators, roll=0.001, pitch=model.mean_pitch, altitude_error=altitude_error)
    assert result.is_success()
    n, m = config.horizon, 7
    x_ref = program.reference_state(0.001, model.mean_pitch) - model.state
    r = np.array([config.command_weight] * 6 + [config.frequency_weight])
    s = np.array([config.command_change_weight] * 6 + [config.frequency_change_weight])
    P = program._weights[-16:, -16:].copy()
    P[:8, :8] -= np.diag(config.state_weights)
    P[8, 8] -= config.altitude_weight

    def residuals(U):
        U = U.reshape(n, m)
        dx, dz, p = x - model.state, altitude_error, actuators - model.actuators
        rows = []
        for i in range(n):
            rows += [np.sqrt(r) * U[i], np.sqrt(s) * (U[i] - p)]
            dx, dz = (model.A @ dx + model.B_held @ p + model.B_step @ (U[i] - p),
                      dz + model.altitude_change + model.altitude_A @ dx + model.altitude_B_held @ p
                      + model.altitude_B_step @ (U[i] - p))
            p = U[i]
            rows += [np.sqrt(config.state_weights) * (dx - x_ref), [math.sqrt(config.altitude_weight) * dz]]
        e = np.concatenate([dx - x_ref, [dz], p])
        rows.append(np.linalg.cholesky(P + 1e-12 * np.eye(16)).T @ e)
        return np.concatenate(rows)

    U0 = np.zeros(m * n)
    r0 = residuals(U0)
    J = np.stack([residuals(U0 + np.eye(m * n)[k]) - r0 for k in range(m * n)], axis=1)
    expected = np.linalg.lstsq(J, -r0, rcond=None)[0].reshape(n, m) + model.actuators
    assert np.all(np.abs(np.diff(np.vstack([actuators, expected])[:, 6])) < 0.9 * 20.0 / 12.0)  # bound inactive
    # OSQP stops when its residuals are within eps_abs = eps_rel = 1e-8 of the (equilibrated) problem; that
    # leaves the commands within 3e-7 of each input's largest offset here, so 1e-5 has a margin of 30.
    offsets = expected - model.actuators
    assert np.all(np.abs(u - expected) <= 1e-5 * np.abs(offsets).max(axis=0))


@pytest.mark.parametrize("altitude_error", [-5.0, 5.0])
def test_the_throttle_moves_no_faster_than_the_generator_ramps_and_stays_in_its_range(altitude_error):
    from aerobat_drake.robot.generator import GeneratorConfig

    model = toy_throttle_model()
    generator = GeneratorConfig(frequency=12.0, frequency_range=[10.0, 14.0], max_frequency_rate=6.0)
    program = CycleMPCProgram(model, CycleMPC(altitude_weight=1e4), generator)
    actuators = np.append(model.lengths, 12.0)
    u, result = program.solve(model.state, actuators, 0.0, model.mean_pitch, altitude_error=altitude_error)
    assert result.is_success()
    frequency = np.concatenate([[12.0], u[:, 6]])
    bound = min(CycleMPC().max_frequency_change, 6.0 / 12.0)  # Hz per cycle: the program's, or the generator's
    assert np.all(np.abs(np.diff(frequency)) <= bound + 1e-6)  # OSQP's tolerance 1e-8 on the change
    assert np.all((frequency >= 10.0 - 1e-9) & (frequency <= 14.0 + 1e-9))
    assert np.max(np.abs(np.diff(frequency))) > 0.98 * bound  # it asks for all it can


def test_a_throttled_controller_solves_once_per_turn_of_the_crank():
    """With the frequency an input the update is keyed to the crank: a crank at 12 Hz (a step behind its
    set point, as the plant's follows it) gets one solve per turn, at the check nearest to each of
    t = 0, 1/12, 2/12, ... s (where a periodic update on the checks' grid would be)."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource, TrajectorySource
    from pydrake.trajectories import PiecewisePolynomial

    from aerobat_drake.robot.generator import GeneratorConfig

    model = toy_throttle_model()
    generator = GeneratorConfig(frequency=12.0)
    h = 1e-4
    builder = DiagramBuilder()
    controller = builder.AddSystem(CycleMPCController(model, CycleMPC(), generator, check_period=h))
    angle = PiecewisePolynomial.FirstOrderHold([0.0, 1.0], [[generator.initial_crank_angle - 24 * math.pi * h,
                                                              generator.initial_crank_angle + 24 * math.pi * (1 - h)]])
    crank = builder.AddSystem(TrajectorySource(angle))
    builder.Connect(crank.get_output_port(), controller.crank_angle_input)
    for port, value in ((controller.body_state_input, np.concatenate([model.state[:2], [0.0], model.state[2:5]])),
                        (controller.regulator_state_input, np.concatenate([model.lengths, np.zeros(6)])),
                        (controller.reference_input, [0.0, model.mean_pitch, 0.0]),
                        (controller.air_velocity_input, model.state[5:8]), (controller.position_input, np.zeros(3))):
        builder.Connect(builder.AddSystem(ConstantVectorSource(np.asarray(value, dtype=float))).get_output_port(), port)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = controller.GetMyContextFromRoot(simulator.get_mutable_context())
    solves = []
    for j in range(5000):
        simulator.AdvanceTo((j + 0.5) * h)  # past the check at j·h
        solves.append(controller.statistics_output.Eval(context)[STATISTICS.index("solves")])
    checks = np.flatnonzero(np.diff(np.concatenate([[0.0], solves])) > 0)
    np.testing.assert_array_equal(checks, np.round(np.arange(6) / 12 / h).astype(int))
