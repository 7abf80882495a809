"""Tests of the collocation controller (aerobat_drake.control: collocation, nlp, sqp, direct_collocation,
controller).

Structural and solver tests use the strip-model TEST FIXTURE of test_prediction.py (trimmed, fast);
the closed-loop roll step uses the identified model shipped in aerobat_drake/models.
"""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, MatrixGain
from test_prediction import strip_prediction_model

from aerobat_drake.config import ConfigError, load_typed
from aerobat_drake.control import (
    LENGTHS_NOMINAL,
    NUM_STATES,
    STATISTICS,
    Collocation,
    CollocationController,
    CollocationProgram,
    CollocationSQP,
    MomentMap,
    PredictionModel,
    PredictionSystem,
    hermite_interpolate,
    hermite_simpson_defects,
    knot_times,
    solve_direct_collocation,
)
from aerobat_drake.control.collocation import _COMMAND_SCALE, _STATE_SCALE, _linearize
from aerobat_drake.control.controller_config import TRACKED
from aerobat_drake.control.state import LENGTHS
from aerobat_drake.robot.regulators import RegulatorConfig

PITCH_REF = math.radians(-10.0)


@pytest.fixture(scope="module")
def model():
    return strip_prediction_model()[0]


def _state(roll=0.0, pitch=PITCH_REF, omega=(0.0, 0.0, 0.0), lengths=LENGTHS_NOMINAL):
    return np.concatenate([lengths, np.zeros(6), [roll, pitch], omega])


def _tight(config: Collocation, ipopt_tol: float = 1e-10) -> Collocation:
    """The config with the solvers' tolerances tightened for comparing optima (and no wall-time budget).

    IPOPT's own defaults would make it solve a slightly different program: "bound_relax_factor" 1e-8
    relaxes every bound by 1e-8 (absolute: the strokes are in metres, so 1e-6 of a stroke), which moved
    its ωx by 1.3e-5 rad/s from SNOPT's optimum, whose bounds are exact. Drake gives IPOPT no Hessian, so
    it uses L-BFGS; with the default 6 pairs it stalled at dual infeasibility ~1e-7 and stopped at its
    "acceptable" level (1e-6) on some BLAS kernels; with 50 it reaches `tol` in ~45 iterations on every
    kernel tried.
    """
    config = dataclasses.replace(config, snopt_options=dict(config.snopt_options),
                                 snopt_int_options=dict(config.snopt_int_options),
                                 ipopt_options=dict(config.ipopt_options),
                                 ipopt_int_options=dict(config.ipopt_int_options))
    config.ipopt_int_options["max_iter"] = 3000
    config.snopt_options["Major optimality tolerance"] = 1e-8
    config.snopt_options["Major feasibility tolerance"] = 1e-9
    config.snopt_int_options["Major iterations limit"] = 1000
    config.ipopt_options["tol"] = ipopt_tol
    config.ipopt_options["bound_relax_factor"] = 0.0
    config.ipopt_int_options["limited_memory_max_history"] = 50
    config.sqp_time_budget = 0.0  # iterate to convergence whatever the machine's speed
    return config


DETERMINISTIC = Collocation(sqp_time_budget=0.0)
"""The default controller with its iteration limits alone (no wall-time budget): machine-independent."""


# ---------------------------------------------------------------- the collocation scheme

def _cubic_case():
    """A model and a trajectory that satisfies it exactly and is cubic in time.

    Isotropic inertia (no gyroscopic term), pitch ≡ 0, ω = (ṙ, 0, 0); the roll moment is g·(L3b − L_nom),
    with L3b linear in time (Ω linear, L̇ constant), so ω̇x is linear and roll(t) is a cubic.
    """
    inertia, g = 1e-4, 2.0
    base = strip_prediction_model()[0]
    splines = base.moment_map.splines
    coefficients = np.zeros((3, 3, base.moment_map.num_features))
    levels = splines.levels[0]
    coefficients[0, 0, 1:1 + levels.size - 1] = g * levels[levels != 0.0]  # the spline of g·d (natural: exact)
    model = dataclasses.replace(base, moment_map=MomentMap(coefficients, splines), inertia=inertia * np.eye(3))
    c0, c1, c2, c3 = 0.05, 0.4, 3.0, -40.0
    a, b = 2 * inertia * c2 / g, 6 * inertia * c3 / g
    wn, zeta = model.natural_frequency, model.damping_ratio

    def trajectory(t):
        t = np.atleast_1d(t)
        y = np.tile(_state(pitch=0.0), (t.size, 1))
        y[:, 0] = LENGTHS_NOMINAL[0] + a + b * t
        y[:, 6] = b
        y[:, 12] = c0 + c1 * t + c2 * t**2 + c3 * t**3
        y[:, 14] = c1 + 2 * c2 * t + 3 * c3 * t**2
        u = np.tile(LENGTHS_NOMINAL, (t.size, 1))
        u[:, 0] = y[:, 0] + 2 * zeta * b / wn
        return y, u

    return model, trajectory


def test_a_cubic_that_satisfies_the_dynamics_has_zero_defects_and_a_perturbed_one_does_not():
    model, trajectory = _cubic_case()
    horizon = 0.04
    y, u = trajectory(knot_times(horizon, 5))
    assert np.abs(y[:, 12] - y[0, 12]).max() > 1e-3  # the roll really moves
    defects = hermite_simpson_defects(model, y, u, horizon, 0.3)
    assert defects.shape == (4, NUM_STATES)
    np.testing.assert_allclose(defects, 0.0, atol=1e-14)
    for row, col, du in ((2, 12, 1e-4), (1, 14, 1e-3)):
        perturbed = y.copy()
        perturbed[row, col] += du
        assert np.abs(hermite_simpson_defects(model, perturbed, u, horizon, 0.3)).max() > 0.1 * du
    u_perturbed = u.copy()
    u_perturbed[3, 0] += 1e-4
    assert np.abs(hermite_simpson_defects(model, y, u_perturbed, horizon, 0.3)).max() > 1e-6
    # The paper's interpolant reproduces the cubic between the knots too.
    times = np.linspace(0.0, horizon, 17)
    y_t, u_t = hermite_interpolate(model, y, u, horizon, 0.3, times)
    exact_y, exact_u = trajectory(times)
    np.testing.assert_allclose(y_t, exact_y, atol=1e-13)
    np.testing.assert_allclose(u_t, exact_u, atol=1e-15)


def test_defect_jacobian_matches_central_differences(model):
    rng = np.random.default_rng(3)
    y = np.tile(_state(0.1, -0.1, (0.5, -0.3, 0.2)), (5, 1)) + 1e-2 * rng.normal(size=(5, NUM_STATES)) * np.r_[
        [1e-3] * 6, [1.0] * 6, [1.0] * 5]
    u = LENGTHS_NOMINAL + 5e-4 * rng.normal(size=(5, 6))
    horizon, phase0, v = 0.035, 0.7, np.array([1.9, 0.05, 0.1])
    _, jac = hermite_simpson_defects(model, y, u, horizon, phase0, v, jacobian=True)
    z = np.concatenate([y.ravel(), u.ravel(), [horizon]])

    def defects(z):
        return hermite_simpson_defects(model, z[:85].reshape(5, 17), z[85:115].reshape(5, 6), z[115], phase0, v).ravel()

    steps = np.r_[np.tile(np.r_[[1e-7] * 6, [1e-5] * 6, [1e-6] * 5], 5), [1e-8] * 30, [1e-7]]
    numeric = np.column_stack([(defects(z + h * e) - defects(z - h * e)) / (2 * h)
                               for h, e in zip(steps, np.eye(z.size))])
    np.testing.assert_allclose(jac, numeric, rtol=1e-5, atol=1e-6 * np.abs(jac).max())


def _random_knots(model, seed=0):
    rng = np.random.default_rng(seed)
    y = np.tile(_state(0.1, -0.1, (0.5, -0.3, 0.2)), (5, 1)) + 1e-2 * rng.normal(size=(5, NUM_STATES)) * np.r_[
        [1e-3] * 6, [1.0] * 6, [1.0] * 5]
    u = LENGTHS_NOMINAL + 5e-4 * rng.normal(size=(5, 6))
    return y, u


def _condensed_directions(program, y, u, horizon, phase0, initial_state):
    """The SQP's directions as full 𝒴 columns (116, 32): δ𝒫 unit columns, then the offset column."""
    lin, evaluations = _linearize(program.model, y, u, horizon, phase0, None, order=2)
    directions, b_inverse = program._directions(lin, initial_state)
    k = directions.shape[2]
    full = np.zeros((5 * 23 + 1, k))
    full[:85] = directions.reshape(85, k)
    full[85:115] = program._du.reshape(30, k)
    full[115] = program._dt
    return lin, evaluations, directions, full


def test_condensed_directions_satisfy_the_linearised_defects(model):
    """δY = D [δ𝒫; 1] with δY_1 = Y_1,measured − Ȳ_1 makes d(𝒴̄) + ∂d/∂𝒴 δ𝒴 vanish for every δ𝒫."""
    program = CollocationSQP(model, Collocation())
    y, u = _random_knots(model)
    initial_state = y[0] + 1e-3 * np.r_[[1e-3] * 6, [1.0] * 11]
    lin, _, _, full = _condensed_directions(program, y, u, 0.035, 0.7, initial_state)
    _, jac = hermite_simpson_defects(model, y, u, 0.035, 0.7, jacobian=True)
    np.testing.assert_allclose(jac @ full[:, :-1], 0.0, atol=1e-9 * np.abs(jac).max())
    np.testing.assert_allclose(jac @ full[:, -1], -lin.defects.ravel(), atol=1e-9 * np.abs(lin.defects).max())
    np.testing.assert_array_equal(full[:17, -1], initial_state - y[0])
    assert np.abs(lin.defects).max() > 1e-3  # the offset column really corrects something


def test_lagrangian_hessian_matches_second_differences_of_the_defects(model):
    """∇²(λᵀd) along the condensed directions (through the knots, the midpoint states Y_c and the crank
    phases of t_f) against central second differences of λᵀd(𝒴) computed from the defects alone."""
    program = CollocationSQP(model, Collocation())
    y, u = _random_knots(model, 1)
    horizon, phase0 = 0.033, 0.7
    lin, evaluations, directions, full = _condensed_directions(program, y, u, horizon, phase0, y[0] + 1e-4)
    multipliers = np.random.default_rng(2).normal(size=(4, NUM_STATES))
    hessian = program._lagrangian_hessian(lin, evaluations, directions, multipliers)
    x = np.concatenate([y.ravel(), u.ravel(), [horizon]])
    scale = np.r_[np.tile(np.r_[[1e-3] * 6, [0.1] * 6, [0.1, 0.1], [1.0] * 3], 5), [1e-3] * 30, [1e-2]]

    def lagrangian(z):
        return float(np.sum(multipliers * hermite_simpson_defects(model, z[:85].reshape(5, 17),
                                                                  z[85:115].reshape(5, 6), z[115], phase0)))

    pairs = [(i, j) for i in range(0, 32, 3) for j in range(i, 32, 4)] + [(30, 30), (30, 31), (31, 31), (5, 30)]
    for i, j in pairs:
        a, b = full[:, i], full[:, j]
        ca, cb = 1e-4 / np.abs(a / scale).max(), 1e-4 / np.abs(b / scale).max()
        numeric = (lagrangian(x + ca * a + cb * b) - lagrangian(x + ca * a - cb * b)
                   - lagrangian(x - ca * a + cb * b) + lagrangian(x - ca * a - cb * b)) / (4 * ca * cb)
        assert hessian[i, j] == pytest.approx(numeric, rel=1e-4, abs=1e-5 * np.abs(hessian).max()), (i, j)


# ---------------------------------------------------------------- the program

def test_the_program_has_five_knots_a_free_horizon_and_the_regulator_strokes(model):
    config = Collocation()
    program = CollocationProgram(model, config)
    assert program.states.shape == (5, NUM_STATES) and program.commands.shape == (5, 6)
    assert program.prog.num_vars() == 5 * (17 + 6) + 1 == program.variables.size
    assert program.horizon_bounds.variables()[0].EqualTo(program.horizon)
    assert program.horizon.get_name().startswith("t_f")
    np.testing.assert_array_equal(program.horizon_bounds.evaluator().lower_bound(), [config.horizon_bounds[0]])
    np.testing.assert_array_equal(program.horizon_bounds.evaluator().upper_bound(), [config.horizon_bounds[1]])
    lower, upper = RegulatorConfig().stroke_limits()
    np.testing.assert_array_equal(program.command_strokes.evaluator().lower_bound(), np.tile(lower, 5))
    np.testing.assert_array_equal(program.command_strokes.evaluator().upper_bound(), np.tile(upper, 5))
    np.testing.assert_array_equal(program.state_strokes.evaluator().upper_bound(), np.tile(upper, 4))
    assert program.defects.evaluator().num_outputs() == 4 * NUM_STATES
    y0 = _state(0.1)
    solution = program.solve(y0, 0.2, [0.1, PITCH_REF])
    assert solution.success
    np.testing.assert_allclose(solution.states[0], y0, atol=1e-12)  # fixed variables: SNOPT holds them exactly
    # SNOPT holds a simple bound exactly when it is active (nonbasic) and to its feasibility tolerance
    # otherwise: 1e-6 of t_f's variable scale (1e-4 s), 1e-10 s.
    assert config.horizon_bounds[0] - 1e-9 <= solution.horizon <= config.horizon_bounds[1] + 1e-9


def _program(model, config, method, solver=None):
    return (CollocationSQP if method == "sqp" else CollocationProgram)(model, config, solver)


QP_FEASIBILITY = 1e-6
"""SNOPT's default Minor feasibility tolerance. The SQP's quadratic programs ("Scale option" 0) hold their
linear constraints (the bounds of the entries of 𝒫 off a bound, the trust region, the linearised strokes)
to within it in the QP's units, 1 mm for Ω and the lengths and 10 ms for t_f: 1e-9 m and 1e-8 s. The new
iterate's knots are the linearised ones, so its lengths hold their strokes to that too."""


def test_the_sqp_solves_for_the_commands_and_a_free_horizon_within_their_bounds(model):
    config = DETERMINISTIC
    program = CollocationSQP(model, config)
    assert program.knots == 5 and program.prog.num_vars() == 5 * 6 + 1 == program.step.size
    assert {b.evaluator().get_description() for b in (program.bounds, program.free_bounds, program.state_strokes)} \
        >= {"regulator_length_strokes (linearised)"}
    y0 = _state(0.1)
    guess = program.constant_guess(y0)
    solution = program.solve(y0, 0.2, [0.1, PITCH_REF], guess=guess, max_iterations=40)
    assert solution.success and solution.converged and solution.defect <= config.sqp_defect_tolerance
    np.testing.assert_array_equal(solution.states[0], y0)
    lower, upper = config.horizon_bounds
    dt, dl = QP_FEASIBILITY * 1e-2, QP_FEASIBILITY * 1e-3  # s, m: what the QPs' bounds hold to
    assert lower - dt <= solution.horizon <= upper + dt and abs(solution.horizon - guess[-1]) > 1e-3
    assert np.all(solution.commands >= model.lengths_min - dl) and np.all(solution.commands <= model.lengths_max + dl)
    assert np.all(solution.states[1:, :6] >= model.lengths_min - dl)
    assert np.all(solution.states[1:, :6] <= model.lengths_max + dl)
    # Its defects really vanish (an independent evaluation of the Hermite–Simpson constraint): within the
    # SQP's defect tolerance (of the typical magnitudes of Y). The returned iterate is one QP step past the
    # last linearisation, whose defects were within it; the step zeroes the linearised defects, so what is
    # left is second order in a step within `sqp_step_tolerance` (measured: 1e-15).
    defects = hermite_simpson_defects(model, solution.states, solution.commands, solution.horizon, 0.2)
    assert np.abs(defects / _STATE_SCALE).max() <= config.sqp_defect_tolerance


def test_sqp_steps_stay_in_the_trust_region_and_the_time_budget_stops_the_iterations(model):
    y0 = _state(0.05, PITCH_REF, (0.3, 0.0, 0.0))
    reference = [math.radians(15.0), PITCH_REF]
    limits = [1e-4, 1e-4]
    program = CollocationSQP(model, dataclasses.replace(DETERMINISTIC, sqp_step_limits=limits))
    guess = program.constant_guess(y0)
    one = program.solve(y0, 0.3, reference, guess=guess, max_iterations=1)
    assert one.success and one.iterations == 1
    # The trust region is active: the steps are at its limits to within the QP's feasibility tolerance
    # (1e-9 m, 1e-8 s; measured: 3e-15 relative, SNOPT holds an active constraint's slack at its bound).
    dl, dt = QP_FEASIBILITY * 1e-3, QP_FEASIBILITY * 1e-2
    assert np.abs(one.commands - guess[85:115].reshape(5, 6)).max() == pytest.approx(limits[0], abs=dl)
    assert abs(one.horizon - guess[-1]) <= limits[1] + dt
    three = program.solve(y0, 0.3, reference, guess=guess, max_iterations=3)
    assert three.iterations == 3
    assert np.abs(three.commands - guess[85:115].reshape(5, 6)).max() == pytest.approx(3 * limits[0], abs=3 * dl)
    # A budget shorter than one iteration: a warm solve stops after its first; a cold start ignores it.
    hurried = CollocationSQP(model, dataclasses.replace(DETERMINISTIC, sqp_time_budget=1e-9))
    assert hurried.solve(y0, 0.3, reference, guess=guess).iterations == 1
    cold = hurried.solve(y0, 0.3, reference)
    assert cold.iterations > 1 and cold.converged


@pytest.mark.parametrize("method", ["nlp", "sqp"])
def test_stroke_constraints_become_active_when_the_reference_asks_for_too_much_roll(model, method):
    """Roll needs the wings to differ: an extreme roll request drives left and right to opposite bounds."""
    program = _program(model, DETERMINISTIC, method)
    lower, upper = model.lengths_min, model.lengths_max

    def opposite_bounds(solution):
        # At a stroke: SNOPT holds an active bound exactly (nonbasic), and the SQP's QPs to their
        # feasibility tolerance (1e-9 m); 1e-8 m is 10× that and far below the commands' differences.
        u = solution.commands[1:]
        at_low = np.isclose(u, lower, atol=1e-8, rtol=0)
        at_high = np.isclose(u, upper, atol=1e-8, rtol=0)
        return int(np.sum(at_low[:, :3] & at_high[:, 3:]) + np.sum(at_high[:, :3] & at_low[:, 3:]))

    def differential(solution):
        return np.abs(solution.commands[1:, :3] - solution.commands[1:, 3:]).max()

    modest = program.solve(_state(), 0.0, [math.radians(0.5), PITCH_REF])
    extreme = program.solve(_state(), 0.0, [math.radians(80.0), PITCH_REF])
    assert modest.success and extreme.success
    assert opposite_bounds(modest) == 0
    assert opposite_bounds(extreme) >= 2
    assert differential(extreme) > 3 * differential(modest)
    if method == "nlp":
        duals = extreme.result.GetDualSolution(program.command_strokes)
        # Active strokes carry multipliers of the size of the cost's gradient (0.2 to 2·10⁴ per m here, where
        # every command is at a stroke); 1e-9 only tells them from zero.
        assert np.count_nonzero(np.abs(duals) > 1e-9) >= 2
    assert extreme.states[-1, 12] < math.radians(80.0)


def _distance_to_the_optimum(model, config, solution, initial_state, phase0, reference):
    """A first-order bound on |𝒴 − 𝒴*| entry by entry, 𝒴* the program's optimum near a solution 𝒴: what the
    solution's residuals (what its solver's optimality and feasibility tolerances left) and the program's
    curvature allow.

    Near 𝒴 the program's feasible knots follow 𝒫 = [Ω, t_f]: δY = D [δ𝒫; 1] (the SQP's condensed
    directions of the linearised defects, checked by test_condensed_directions_satisfy_the_linearised_defects;
    their offset column absorbs what is left of the defects and of Y_1 = measured: the feasibility
    residual). The entries of 𝒫 at a bound (B) stay there, δ_B their distance to it. On the free entries F
    the quadratic model of the Lagrangian (its exact Hessian H, checked by
    test_lagrangian_hessian_matches_second_differences_of_the_defects) is stationary at δ_F = −H_FF⁻¹ r_F,
    r_F the reduced gradient (the optimality residual), so in the scaled σ = δ/s (s: 1 mm, 10 ms)
    |σ_F|₂ ≤ |r̃_F|₂ / λ_min(H̃_FF), and each knot's entry follows by Cauchy–Schwarz through D. First order:
    the remainder is second order in σ (σ ≤ 1e-3 here: about 1e-3 of the bound), not added.

    Returns (the bound (116,), the mask of 𝒫's entries at a bound (31,), λ_min(H̃_FF)).
    """
    program = CollocationSQP(model, config)
    n, k = program.knots, program._np
    weights = np.asarray(config.weights, dtype=float)
    y, u = solution.states, solution.commands
    lin, evaluations = _linearize(model, y, u, solution.horizon, phase0, None, order=2)
    directions, b_inverse = program._directions(lin, initial_state)
    z_ref = np.zeros(len(weights))
    z_ref[:2] = reference
    gradient_y = np.zeros_like(y)
    gradient_y[:, TRACKED] = 2 * weights * (y[:, TRACKED] - z_ref)
    multipliers = program._multipliers(lin, b_inverse, gradient_y)
    root = (np.sqrt(2 * weights)[None, :, None] * directions[:, TRACKED, :]).reshape(-1, k + 1)
    hessian = (program._lagrangian_hessian(lin, evaluations, directions, multipliers) + root.T @ root
               + program._command_hessian)
    gradient = np.einsum("ni,nik->k", gradient_y[:, TRACKED], directions[:, TRACKED, :])
    gradient[:-2] += 2 * config.command_weight * (u - model.lengths_nominal).ravel()
    p, s = np.concatenate([u.ravel(), [solution.horizon]]), program._scale
    at_lower, at_upper = p <= program._lower + 1e-6 * s, p >= program._upper - 1e-6 * s
    bound, free = at_lower | at_upper, ~(at_lower | at_upper)
    # The knots' lengths (Y_2 … Y_n) are off their strokes: only 𝒫's bounds are active.
    assert np.all(y[1:, LENGTHS] > model.lengths_min + 1e-6 * s[0])
    assert np.all(y[1:, LENGTHS] < model.lengths_max - 1e-6 * s[0])
    fixed = np.zeros(k)
    fixed[bound] = np.where(at_lower, program._lower, program._upper)[bound] - p[bound]
    h = hessian[:k, :k]
    residual = (gradient[:k] + hessian[:k, k])[free] + h[np.ix_(free, bound)] @ fixed[bound]
    lam_min = np.linalg.eigvalsh(h[np.ix_(free, free)] * np.outer(s[free], s[free]))[0]
    assert lam_min > 0  # a strict minimum on the free entries
    sigma = np.linalg.norm(residual * s[free]) / lam_min
    e_p = np.where(free, s * sigma, np.abs(fixed))
    e_y = (np.abs(directions[:, :, k] + directions[:, :, :k] @ fixed)
           + np.linalg.norm(directions[:, :, :k][:, :, free] * s[free], axis=2) * sigma)
    return np.concatenate([e_y.ravel(), e_p]), bound, lam_min


RESOLUTION = 1e-2
"""The comparisons of optima below must resolve 1 % of the typical magnitudes of Y, Ω and t_f (1 mm, 0.1 m/s,
0.1 rad, 1 rad/s; 1 mm; 10 ms): their derived tolerances may not be larger (measured: at most 2e-3, for
DirectCollocation's SNOPT solution, the least converged in this program's reduced gradient)."""


def _assert_same_optimum(model, config, a, b, initial_state, phase0, reference):
    """Two solutions are at one optimum of the program: their knots, commands and t_f differ by no more
    than the sum of their bounds (:func:`_distance_to_the_optimum`), with the same bounds active, and
    their costs by no more than those distances allow."""
    bound_a, active_a, lam_a = _distance_to_the_optimum(model, config, a, initial_state, phase0, reference)
    bound_b, active_b, lam_b = _distance_to_the_optimum(model, config, b, initial_state, phase0, reference)
    np.testing.assert_array_equal(active_a, active_b)  # the same strokes (and t_f bound) are active
    scale = np.concatenate([np.tile(_STATE_SCALE, a.states.shape[0]), np.full(a.commands.size, _COMMAND_SCALE),
                            [1e-2]])
    # Plus round-off: the solvers compute the knots from the defects in double precision (sums of 2n − 1
    # model evaluations, 12 harmonics): 1e-12 of the typical magnitudes is ~5000 ε.
    tolerance = bound_a + bound_b + 1e-12 * scale
    difference = np.abs(a.decision_vector - b.decision_vector)
    print(f"{a.solver} vs {b.solver}: λ_min {lam_a:.3e}, {lam_b:.3e}; tolerance/scale up to "
          f"{np.max(tolerance / scale):.1e}; difference/tolerance up to {np.max(difference / np.maximum(tolerance, 1e-300)):.2f}")
    assert np.all(tolerance <= RESOLUTION * scale)  # both solvers did converge: the comparison means something
    worst = int(np.argmax(difference - tolerance))
    assert np.all(difference <= tolerance), (worst, difference[worst], tolerance[worst])
    # J = Σ w (z − z_ref)² + r |Ω − L_nom|² is quadratic: J_b − J_a = ∇J_a·δ + Σ w δ², |δ| ≤ tolerance.
    weights = np.zeros(a.states.shape)
    weights[:, TRACKED] = config.weights
    weights = np.concatenate([weights.ravel(), np.full(a.commands.size, config.command_weight), [0.0]])
    z_ref = np.zeros(a.states.shape)
    z_ref[:, TRACKED[:2]] = reference
    offset = np.concatenate([(a.states - z_ref).ravel(), (a.commands - model.lengths_nominal).ravel(), [0.0]])
    gradient = 2 * weights * offset
    assert abs(b.cost - a.cost) <= np.abs(gradient) @ tolerance + weights @ tolerance**2 + 1e-12 * abs(a.cost)


@pytest.mark.parametrize("method", ["nlp", "sqp"])
def test_snopt_and_ipopt_reach_the_same_optimum(model, method):
    """SNOPT and IPOPT (on the nonlinear program, or on each of the SQP's quadratic programs) land on one
    optimum: they differ by no more than the distance to the optimum that each solution's own residuals
    and the program's curvature allow (_assert_same_optimum; IPOPT with exact bounds, _tight). Measured on
    four BLAS kernels: the difference is what the Newton step from each solution predicts (1e-7 rad/s in ωx
    for the NLP), up to 45 % of the derived tolerance for the free commands and 9 % for ω."""
    config = _tight(Collocation())
    y0 = _state(0.1, PITCH_REF, (0.2, 0.1, 0.0))
    reference = [math.radians(15.0), PITCH_REF]
    snopt = _program(model, config, method, "snopt").solve(y0, 1.0, reference)
    ipopt = _program(model, config, method, "ipopt").solve(y0, 1.0, reference)
    assert snopt.success and ipopt.success
    _assert_same_optimum(model, config, snopt, ipopt, y0, 1.0, reference)


def test_hand_built_program_agrees_with_drakes_direct_collocation(model):
    config = _tight(Collocation())
    y0 = _state(0.05, PITCH_REF, (0.5, 0.0, 0.0))
    reference = [math.radians(15.0), PITCH_REF]
    hand = CollocationProgram(model, config).solve(y0, 0.3, reference)
    dircol = solve_direct_collocation(model, config, y0, 0.3, reference)
    assert hand.success and dircol.success
    _assert_same_optimum(model, config, hand, dircol, y0, 0.3, reference)


@pytest.mark.parametrize("which", ["fixture", "identified"])
def test_the_converged_sqp_iterate_is_the_nonlinear_programs_optimum(model, which):
    """A KKT point: iterated to convergence from the constant guess, the SQP lands on the optimum that
    SNOPT finds on the nonlinear program itself and that Drake's DirectCollocation finds."""
    model = model if which == "fixture" else PredictionModel.load()
    config = _tight(Collocation())
    y0 = _state(0.05, PITCH_REF, (0.3, -0.2, 0.1))
    reference = [math.radians(15.0), PITCH_REF]
    sqp = CollocationSQP(model, config).solve(y0, 0.3, reference, max_iterations=60)
    nlp = CollocationProgram(model, config).solve(y0, 0.3, reference)
    dircol = solve_direct_collocation(model, config, y0, 0.3, reference)
    print(f"{which}: SQP {sqp.iterations} iterations, defect {sqp.defect:.1e}; cost SQP {sqp.cost:.10g}, NLP "
          f"{nlp.cost:.10g}, DirectCollocation {dircol.cost:.10g}")
    assert sqp.converged and nlp.success and dircol.success
    for other in (nlp, dircol):
        _assert_same_optimum(model, config, sqp, other, y0, 0.3, reference)


# ---------------------------------------------------------------- the LeafSystem

def _closed_loop(model, config, reference, duration, x0=None):
    """The controller on the prediction model alone (no plant) at its 200 Hz update."""
    builder = DiagramBuilder()
    plant = builder.AddSystem(PredictionSystem(model))
    controller = builder.AddSystem(CollocationController(model, config))
    body = np.zeros((6, 18))
    body[0, 12] = body[1, 13] = 1.0
    body[3:6, 14:17] = np.eye(3)
    regulators = np.hstack([np.eye(12), np.zeros((12, 6))])
    crank = np.zeros((1, 18))
    crank[0, 17] = 1.0
    for gain, port in ((body, controller.body_state_input), (regulators, controller.regulator_state_input),
                       (crank, controller.crank_angle_input)):
        system = builder.AddSystem(MatrixGain(gain))
        builder.Connect(plant.get_output_port(0), system.get_input_port())
        builder.Connect(system.get_output_port(), port)
    source = builder.AddSystem(ConstantVectorSource(np.append(reference, 0.0)))  # and an altitude, unused
    builder.Connect(source.get_output_port(), controller.reference_input)
    builder.Connect(controller.command_output, plant.get_input_port(0))
    state_log = LogVectorOutput(plant.get_output_port(0), builder, config.period)
    stats_log = LogVectorOutput(controller.statistics_output, builder, config.period)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    if x0 is None:
        x0 = np.concatenate([_state(), [model.crank_angle_initial]])
    plant.GetMyMutableContextFromRoot(context).SetContinuousState(x0)
    simulator.AdvanceTo(duration)
    state = state_log.FindLog(context)
    return state.sample_times(), state.data(), stats_log.FindLog(context).data()


def _assert_roll_step_tracked(model, label):
    """A 15° roll step from level flight at the −10° pitch reference, on the prediction model alone.

    Tracked: roll within 1° of 15° over 0.5–0.6 s. Pitch held: its mean over that flap cycle within 2° of
    −10° (the flapping makes it oscillate at 10 Hz; the paper reports 8–10° amplitude) and within 10° of
    −10° from 0.2 s on. (Measured on the fixture: roll 14.91..15.02°, cycle-mean pitch −9.05°, the same
    to these digits on four BLAS kernels: the run is deterministic, machine round-off moves it by less.)
    """
    config = DETERMINISTIC
    times, data, stats = _closed_loop(model, config, [math.radians(15.0), PITCH_REF], 0.6)
    roll, pitch = np.degrees(data[12]), np.degrees(data[13])
    late = times >= 0.5 - 1e-9  # the last flap cycle (0.1 s)
    mean_pitch = np.mean(pitch[late][:-1])
    print(f"{label}: roll at 0.5..0.6 s {roll[late].min():.2f}..{roll[late].max():.2f} deg; pitch "
          f"{pitch[late].min():.2f}..{pitch[late].max():.2f} deg (cycle mean {mean_pitch:.2f}); "
          f"solve failures {stats[5, -1]:.0f}/{stats[4, -1]:.0f}")
    assert stats[4, -1] == 120  # one solve per 5 ms tick
    assert np.all(np.abs(roll[late] - 15.0) < 1.0)
    assert abs(mean_pitch + 10.0) < 2.0
    assert np.all(np.abs(pitch[times >= 0.2] + 10.0) < 10.0)


def test_closed_loop_roll_step_on_a_pitch_trimmed_model(model):
    """The strip-model fixture, whose moment is taken about its pitch-trim point."""
    _assert_roll_step_tracked(model, "trimmed strip model")


def test_the_sqp_controller_flies_the_roll_step_like_the_nonlinear_program_controller(model):
    """Closed loop on the trimmed fixture: the SQP controller (up to 3 iterations per tick from the shifted
    previous iterate, no wall-time budget so that the test does not depend on the machine) and the
    nonlinear program solved by SNOPT every tick give the same roll and pitch histories to within a
    fraction of a degree (the pitch oscillates by about ±1.5° at the flapping frequency). The difference
    is the real-time iteration's, not round-off: measured 0.350° in roll and 0.258° in pitch, the same to
    these digits on four BLAS kernels, against the 0.5° and 1° asserted."""
    reference = [math.radians(15.0), PITCH_REF]
    _, sqp, _ = _closed_loop(model, DETERMINISTIC, reference, 0.4)
    _, nlp, stats = _closed_loop(model, Collocation(method="nlp"), reference, 0.4)
    assert stats[5, -1] == 0
    roll_difference = np.degrees(np.abs(sqp[12] - nlp[12])).max()
    pitch_difference = np.degrees(np.abs(sqp[13] - nlp[13])).max()
    print(f"SQP vs NLP closed loop: max |Δroll| {roll_difference:.3f} deg, max |Δpitch| {pitch_difference:.3f} deg")
    assert np.degrees(np.ptp(nlp[12])) > 10.0  # it did roll
    assert roll_difference < 0.5 and pitch_difference < 1.0


@pytest.mark.xfail(strict=True, reason=(
    "the identified model is not pitch-trimmed at its identification point (2 m/s, pitch −10°): the nominal "
    "gait's cycle-mean pitch moment is +27 mN·m (nose down) and its 10 Hz pitch moment ±60 mN·m; with the "
    "5-knot, ≤ 50 ms horizon the controller holds neither the pitch mean nor the roll to 1° (measured with "
    "the SQP: roll 10–14.5°, pitch −10.5..+12° with a cycle mean of 0.2° over 0.5–0.6 s; with the NLP: roll "
    "7–14°, pitch −11..+13°, cycle mean 0°)"))
def test_closed_loop_roll_step_on_the_identified_model():
    _assert_roll_step_tracked(PredictionModel.load(), "identified model")


def test_a_forced_solver_failure_holds_the_last_command_and_is_counted(model):
    from aerobat_drake.control.collocation import _solver_options

    controller = CollocationController(model, Collocation())
    context = controller.CreateDefaultContext()
    controller.body_state_input.FixValue(context, [0.05, PITCH_REF, 0.0, 0.3, 0.0, 0.0])
    controller.regulator_state_input.FixValue(context, np.concatenate([LENGTHS_NOMINAL, np.zeros(6)]))
    controller.reference_input.FixValue(context, [math.radians(15.0), PITCH_REF, 0.0])
    update = controller.EvalUniquePeriodicDiscreteUpdate(context)
    context.SetDiscreteState(update)
    command = controller.command_output.Eval(context).copy()
    stats = dict(zip(STATISTICS, controller.statistics_output.Eval(context)))
    assert stats["success"] == 1.0 and stats["solves"] == 1 and stats["failures"] == 0
    assert np.abs(command - LENGTHS_NOMINAL).max() > 1e-5  # it did act

    starved = Collocation(snopt_int_options={"Major iterations limit": 1, "Verify level": -1})
    controller.program.options = _solver_options(starved)
    controller.reference_input.FixValue(context, [math.radians(-30.0), PITCH_REF, 0.0])
    context.SetDiscreteState(controller.EvalUniquePeriodicDiscreteUpdate(context))
    stats = dict(zip(STATISTICS, controller.statistics_output.Eval(context)))
    assert stats["success"] == 0.0 and stats["solves"] == 2 and stats["failures"] == 1
    assert stats["status"] != 1
    np.testing.assert_array_equal(controller.command_output.Eval(context), command)

    controller.body_state_input.FixValue(context, [np.nan, PITCH_REF, 0.0, 0.0, 0.0, 0.0])
    context.SetDiscreteState(controller.EvalUniquePeriodicDiscreteUpdate(context))
    stats = dict(zip(STATISTICS, controller.statistics_output.Eval(context)))
    assert stats["failures"] == 2 and stats["solves"] == 3
    np.testing.assert_array_equal(controller.command_output.Eval(context), command)


def test_everything_that_evolves_is_in_the_context(model):
    controller = CollocationController(model, Collocation())
    context = controller.CreateDefaultContext()
    np.testing.assert_array_equal(controller.command_output.Eval(context), model.lengths_nominal)
    controller.body_state_input.FixValue(context, [0.0, PITCH_REF, 0.0, 0.2, 0.0, 0.0])
    controller.regulator_state_input.FixValue(context, np.concatenate([LENGTHS_NOMINAL, np.zeros(6)]))
    controller.reference_input.FixValue(context, [math.radians(10.0), PITCH_REF, 0.0])
    clone = context.Clone()
    first = controller.EvalUniquePeriodicDiscreteUpdate(context)
    first_values = [first.get_vector(g).value().copy() for g in range(first.num_groups())]
    context.SetDiscreteState(first)
    second = controller.EvalUniquePeriodicDiscreteUpdate(context)  # warm-started from `first`
    assert second.get_vector(2).value()[-1] == 1.0  # a valid warm start was stored (group 2: after the command and statistics)
    from_clone = controller.EvalUniquePeriodicDiscreteUpdate(clone)  # the clone still has the initial state
    np.testing.assert_array_equal(from_clone.get_vector(0).value(), first_values[0])
    np.testing.assert_array_equal(from_clone.get_vector(2).value(), first_values[2])
    assert not controller.HasDirectFeedthrough(controller.command_output.get_index())
    for i in range(controller.num_input_ports()):
        for o in range(controller.num_output_ports()):
            assert not controller.HasDirectFeedthrough(i, o)


def test_config_loads_from_yaml_and_names_bad_fields():
    config = load_typed(Collocation, data="period: 0.004\nsolver: ipopt\nhorizon_bounds: [0.01, 0.03]\n",
                        path="controller")
    assert config.period == 0.004 and config.solver == "ipopt"
    for text, field in (("solver: fmincon\n", "controller.solver"),
                        ("horizon_bounds: [0.05, 0.02]\n", "controller.horizon_bounds"),
                        ("weights: [1, 1, 1]\n", "controller.weights"),
                        ("period: -0.005\n", "controller.period"),
                        ("knots: 2\n", "controller.knots"),
                        ("method: newton\n", "controller.method"),
                        ("sqp_iterations: 0\n", "controller.sqp_iterations"),
                        ("sqp_step_limits: [0.005, -0.001]\n", "controller.sqp_step_limits[1]"),
                        ("sqp_time_budget: -0.004\n", "controller.sqp_time_budget"),
                        ("weight: [1]\n", "controller.weight")):
        with pytest.raises(ConfigError, match=re.escape(field)):
            load_typed(Collocation, data=text, path="controller")
