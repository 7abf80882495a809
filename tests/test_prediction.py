"""Tests of the prediction model F(Y, Ω, φ) and its identification (aerobat_drake.control: state, moment_map,
prediction, prediction_system, identification).

The machinery is also exercised on a TEST FIXTURE: a quasi-steady flat-plate strip model of the two wings
(kinematics.py for the linkage), never shipped as the model. Each wing carries 2 strips on the humerus and
6 on the radius (the reference's chords and widths); a strip at body point p moving with the linkage sees
the air-relative velocity V = v_B + ω × p + ṗ_rel and gets the flat-plate normal force
F = −ρ c Δs |V_p| (V_p·n) n (C_N = 2 sin α), V_p the part of V normal to the span, n the membrane normal.
"""

from __future__ import annotations

import functools
import json
import math

import numpy as np
import pytest
from pydrake.autodiffutils import ExtractGradient, ExtractValue, InitializeAutoDiff
from pydrake.math import RollPitchYaw
from pydrake.systems.analysis import Simulator

from aerobat_drake.control import (
    DEFAULT_MODEL_FILE,
    FORMAT_VERSION,
    LENGTHS_NOMINAL,
    NUM_INTERACTIONS,
    NUM_MOMENT_INPUTS,
    NUM_STATES,
    LengthSplines,
    MomentMap,
    PredictionModel,
    PredictionSystem,
    PredictionSystem_,
    fit_moment_map,
    fit_moment_map_on_grid,
    fourier_basis,
)
from aerobat_drake.control.identification import IdentificationConfig, interaction_limits, length_levels, sample_points
from aerobat_drake.robot.generator import GeneratorConfig
from aerobat_drake.robot.kinematics import REGULATOR_STROKES, ArmwingGeometry, armwing_rates, solve_armwing
from aerobat_drake.robot.regulators import RegulatorConfig

# ---------------------------------------------------------------- the strip-model fixture

RHO = 1.225
WING_PLANE_X = -0.042
FLAP_FREQUENCY = 10.0
AIR_VELOCITY_B = np.array([2.0, 0.0, 0.0])
HUMERUS_FRACTIONS = np.array([0.3, 0.8])
RADIUS_STATIONS = 1e-3 * np.array([11.0, 33.0, 55.0, 77.0, 99.0, 121.0])
CHORDS = 1e-3 * np.array([166.2, 180.4, 192.6, 165.0, 137.3, 109.7, 69.4, 23.1])
WIDTHS = 1e-3 * np.array([25.0, 25.0] + [22.0] * 6)
QUARTER_CHORD = 1e-3 * np.array([25.2, 28.2, 33.8, 51.6, 69.3, 87.1, 95.3, 99.1])
GEOMETRY = ArmwingGeometry()


def _rot(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s], [s, c]])


def _drot(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[-s, -c], [c, -s]])


def wing_load(pose, crank_rate, length_rates, sign, omega_B, air_velocity_B, x_ref=0.0):
    """(force N, moment N·m about the point (x_ref, 0, 0) of B) of one wing's strips, in B."""
    rates = armwing_rates(pose, crank_rate, length_rates)
    t5, t6, w5, w6 = pose.humerus, pose.radius, rates[2], rates[3]
    p5 = np.asarray(GEOMETRY.p5)
    e = GEOMETRY.elbow_offset
    points, velocities, spans = [], [], []
    for f in HUMERUS_FRACTIONS:
        r = f * e
        points.append(p5 + _rot(t5) @ r)
        velocities.append(w5 * _drot(t5) @ r)
        spans.append(_rot(t5) @ e / np.linalg.norm(e))
    p6 = p5 + _rot(t5) @ e
    v6 = w5 * _drot(t5) @ e
    for r in RADIUS_STATIONS:
        points.append(p6 + _rot(t6) @ [r, 0.0])
        velocities.append(v6 + w6 * _drot(t6) @ [r, 0.0])
        spans.append(_rot(t6) @ [1.0, 0.0])
    moment, total = np.zeros(3), np.zeros(3)
    for (u, v), (du, dv), (su, sv), c, ds, xq in zip(points, velocities, spans, CHORDS, WIDTHS, QUARTER_CHORD):
        p = np.array([WING_PLANE_X - xq - x_ref, sign * u, v])
        d = np.array([0.0, sign * su, sv])
        n = np.array([0.0, -sv, sign * su])
        vel = air_velocity_B + np.cross(omega_B, p) + np.array([0.0, sign * du, dv])
        vp = vel - (vel @ d) * d
        force = -RHO * c * ds * np.linalg.norm(vp) * (vp @ n) * n
        moment += np.cross(p, force)
        total += force
    return total, moment


def strip_load(phase, x, poses=None, x_ref=0.0):
    """(force, moment about (x_ref, 0, 0)) of both wings at crank angle `phase` (rad), moment-map inputs x (18)."""
    lengths = LENGTHS_NOMINAL + x[0:6]
    crank_rate = 2 * math.pi * FLAP_FREQUENCY
    force, moment = np.zeros(3), np.zeros(3)
    for w, sign in ((0, 1.0), (1, -1.0)):
        lw = lengths[3 * w:3 * w + 3]
        pose = solve_armwing(phase, *lw, previous=None if poses is None else poses[w])
        f, m = wing_load(pose, crank_rate, x[6 + 3 * w:9 + 3 * w], sign, x[12:15], AIR_VELOCITY_B + x[15:18], x_ref)
        force += f
        moment += m
    return force, moment


FIXTURE_INERTIA = np.diag([1.0e-4, 5.0e-5, 1.2e-4])
"""Rough inertia of the 24 g article about its CoM (kg·m²): body cylinder plus wing plates near mid-span."""

STEPS = np.array([5e-4] * 6 + [0.02] * 6 + [0.5] * 3 + [0.2] * 3)
"""Central-difference steps of the 18 moment-map inputs (m, m/s, rad/s, m/s)."""
FIXTURE_IDENTIFICATION = IdentificationConfig(steps=STEPS.tolist(), stroke_fractions=[0.05, 0.3, 0.6, 0.95],
                                              joint_reach=0.15)


FIXTURE_PHASES = -math.pi / 2 + 2 * math.pi * np.arange(24) / 24


@functools.cache
def strip_samples():
    """(points (P, 18), moments (P, 24, 3)) at the identification's sample points and 24 crank angles.

    The moment is taken about the point of B's x axis where the nominal gait's cycle-mean pitch moment
    vanishes (a trimmed fixture: it stands in for a CoM at which the robot can hold its pitch).
    """
    nominal_poses = []
    for phase in FIXTURE_PHASES:
        nominal_poses.append([solve_armwing(phase, *LENGTHS_NOMINAL[3 * w:3 * w + 3],
                                            previous=nominal_poses[-1][w] if nominal_poses else None) for w in (0, 1)])
    loads = [strip_load(phase, np.zeros(NUM_MOMENT_INPUTS), poses) for phase, poses in zip(FIXTURE_PHASES, nominal_poses)]
    x_ref = -np.mean([m[1] for _, m in loads]) / np.mean([f[2] for f, _ in loads])
    points = np.array(sample_points(FIXTURE_IDENTIFICATION))
    moments = np.array([[strip_load(phase, x, poses, x_ref)[1] for phase, poses in zip(FIXTURE_PHASES, nominal_poses)]
                        for x in points])
    return points, moments


def strip_prediction_model(harmonics: int = 10, natural_frequency: float = 100.0, damping_ratio: float = 1.0):
    """A PredictionModel identified from the strip model (fixture), and the fit statistics."""
    points, moments = strip_samples()
    splines = LengthSplines(length_levels(FIXTURE_IDENTIFICATION), interaction_limits(FIXTURE_IDENTIFICATION))
    moment_map, stats = fit_moment_map_on_grid(FIXTURE_PHASES, points, moments, harmonics, splines)
    model = PredictionModel(moment_map=moment_map, inertia=FIXTURE_INERTIA, natural_frequency=natural_frequency,
                            damping_ratio=damping_ratio, crank_frequency=FLAP_FREQUENCY,
                            air_velocity_nominal=AIR_VELOCITY_B, metadata={"source": "strip model test fixture",
                                                                           "fit": stats})
    return model, stats


# ---------------------------------------------------------------- helpers

SPLINES = LengthSplines(length_levels(IdentificationConfig()), interaction_limits(IdentificationConfig()))


def _random_map(harmonics: int, seed: int, scale: float = 1e-3) -> MomentMap:
    rng = np.random.default_rng(seed)
    return MomentMap(scale * rng.normal(size=(2 * harmonics + 1, 3, 13 + SPLINES.count + NUM_INTERACTIONS)), SPLINES)


def _random_model(seed: int = 0, inertia=None) -> PredictionModel:
    inertia = np.array([[1.0e-4, 0.0, -4e-6], [0.0, 5e-5, 0.0], [-4e-6, 0.0, 1.2e-4]]) if inertia is None else inertia
    return PredictionModel(moment_map=_random_map(3, seed), inertia=inertia, natural_frequency=90.0,
                           damping_ratio=1.1, crank_frequency=10.0, air_velocity_nominal=[2.0, 0.0, -0.3])


def _random_points(n: int, seed: int):
    rng = np.random.default_rng(seed)
    y = np.zeros((n, NUM_STATES))
    y[:, 0:6] = LENGTHS_NOMINAL + 1e-3 * rng.uniform(-1, 1, (n, 6))
    y[:, 6:12] = 0.05 * rng.normal(size=(n, 6))
    y[:, 12:14] = rng.uniform(-0.6, 0.6, (n, 2))
    y[:, 14:17] = rng.normal(size=(n, 3))
    command = LENGTHS_NOMINAL + 1e-3 * rng.uniform(-1, 1, (n, 6))
    phase = rng.uniform(-np.pi, np.pi, n)
    return y, command, phase


# ---------------------------------------------------------------- the model's structure

def test_regulator_rows_are_the_regulators_servo_from_their_config(tmp_path):
    """(a) L̈ = ωn²(Ω − L) − 2ζωn L̇ with ωn, ζ and the strokes read from the RegulatorConfig."""
    path = tmp_path / "model.json"
    _random_model().to_json(path)
    regulators = RegulatorConfig(natural_frequency=80.0, damping_ratio=1.3,
                                 l3b_stroke=[6.0e-3, 12.0e-3])
    generator = GeneratorConfig(frequency=8.0, initial_crank_angle=0.3)
    model = PredictionModel.load(path, regulators=regulators, generator=generator)
    y, command, phase = _random_points(3, 1)
    _, fy, fu, _ = model.derivatives_and_jacobians(y, command, phase)
    a, b = regulators.state_matrices()
    for j in range(6):
        rows_cols = [j, 6 + j]
        np.testing.assert_allclose(fy[0][np.ix_(rows_cols, rows_cols)], a, rtol=1e-15)
        np.testing.assert_allclose(fu[rows_cols, j], b[:, 0], rtol=1e-15)
    np.testing.assert_allclose(np.delete(fu, [6, 7, 8, 9, 10, 11], axis=0), 0.0)
    lower, upper = regulators.stroke_limits()
    np.testing.assert_array_equal(model.lengths_min, lower)
    np.testing.assert_array_equal(model.lengths_max, upper)
    assert model.crank_frequency == 8.0 and model.crank_angle_initial == 0.3


def test_roll_pitch_rates_are_drakes_roll_pitch_yaw_kinematics():
    model = _random_model()
    y, command, phase = _random_points(20, 2)
    f = model.derivatives(y, command, phase)
    for yi, fi in zip(y, f):
        rpy = RollPitchYaw(yi[12], yi[13], 0.3)
        expected = rpy.CalcRpyDtFromAngularVelocityInChild(yi[14:17])
        np.testing.assert_allclose(fi[12:14], expected[:2], rtol=1e-12, atol=1e-12)


def test_torque_free_body_conserves_angular_momentum_and_energy():
    """(c) With M ≡ 0, I ω̇ + ω × Iω = 0 keeps |Iω| and ½ωᵀIω (Euler's equations)."""
    from scipy.integrate import solve_ivp

    zero = MomentMap(np.zeros((3, 3, 13 + SPLINES.count + NUM_INTERACTIONS)), SPLINES)
    model = dataclass_replace(_random_model(), moment_map=zero)
    y0 = np.concatenate([LENGTHS_NOMINAL, np.zeros(6), [0.1, 0.2], [3.0, -1.0, 2.0]])

    def rhs(t, y):
        return model.derivatives(y[None], LENGTHS_NOMINAL[None], [0.0])[0]

    sol = solve_ivp(rhs, (0.0, 0.2), y0, rtol=1e-11, atol=1e-12)
    w = sol.y[14:17].T
    h = np.linalg.norm(w @ model.inertia, axis=1)
    energy = 0.5 * np.einsum("ni,ij,nj->n", w, model.inertia, w)
    assert np.ptp(w[:, 0]) > 0.1  # it does tumble
    np.testing.assert_allclose(h, h[0], rtol=1e-8)
    np.testing.assert_allclose(energy, energy[0], rtol=1e-8)


def dataclass_replace(model, **changes):
    import dataclasses

    return dataclasses.replace(model, **changes)


def test_analytic_jacobians_match_central_differences():
    model = _random_model(3)
    y, command, phase = _random_points(4, 3)
    v = np.array([1.8, 0.1, -0.2])
    _, fy, fu, fphi = model.derivatives_and_jacobians(y, command, phase, v)
    for k in range(4):
        def f(yy, uu, pp):
            return model.derivatives(yy[None], uu[None], [pp], v)[0]
        num_y = np.column_stack([(f(y[k] + h, command[k], phase[k]) - f(y[k] - h, command[k], phase[k])) / (2 * e)
                                 for e, h in ((e, e * np.eye(NUM_STATES)[j]) for j, e in
                                              enumerate(1e-6 * np.maximum(1e-3, np.abs(y[k]))))])
        np.testing.assert_allclose(fy[k], num_y, rtol=1e-5, atol=1e-6 * np.abs(fy[k]).max())
        num_u = np.column_stack([(f(y[k], command[k] + 1e-9 * np.eye(6)[j], phase[k])
                                  - f(y[k], command[k] - 1e-9 * np.eye(6)[j], phase[k])) / 2e-9 for j in range(6)])
        np.testing.assert_allclose(fu, num_u, rtol=1e-5, atol=1e-3)
        num_phi = (f(y[k], command[k], phase[k] + 1e-7) - f(y[k], command[k], phase[k] - 1e-7)) / 2e-7
        np.testing.assert_allclose(fphi[k], num_phi, rtol=1e-5, atol=1e-6 * np.abs(fphi[k]).max())


def test_weighted_hessians_match_central_differences_of_the_jacobians():
    """∇²(wᵀF) over [Y, φ] (the SQP's second derivatives: splines, interactions, Fourier phase terms,
    the roll/pitch kinematics and the gyroscopic term) against differences of the analytic first
    derivatives, which test_analytic_jacobians_match_central_differences checks against F itself."""
    model = _random_model(6)
    y, command, phase = _random_points(4, 6)
    v = np.array([1.8, 0.1, -0.2])
    weights = np.random.default_rng(7).normal(size=(4, NUM_STATES))
    hessians = model.weighted_hessians(y, command, phase, weights, v)
    assert hessians.shape == (4, NUM_STATES + 1, NUM_STATES + 1)
    for k in range(4):
        def gradient(z):
            _, fy, _, fphi = model.derivatives_and_jacobians(z[None, :NUM_STATES], command[k][None], [z[NUM_STATES]], v)
            return np.concatenate([weights[k] @ fy[0], [weights[k] @ fphi[0]]])

        z = np.concatenate([y[k], [phase[k]]])
        steps = 1e-6 * np.maximum(np.r_[[1e-3] * 6, [1e-2] * 6, [1.0] * 6], np.abs(z))
        numeric = np.column_stack([(gradient(z + h * e) - gradient(z - h * e)) / (2 * h)
                                   for h, e in zip(steps, np.eye(NUM_STATES + 1))])
        np.testing.assert_allclose(hessians[k], numeric, rtol=1e-6, atol=1e-7 * np.abs(numeric).max())
        np.testing.assert_allclose(hessians[k], hessians[k].T, rtol=0, atol=1e-9 * np.abs(numeric).max())
    # The interaction monomials and the gyroscopic term do contribute (not all-zero blocks).
    assert np.abs(hessians[:, 0:3, 0:3] - np.diagonal(hessians[:, 0:3, 0:3], axis1=1, axis2=2)[:, :, None]
                  * np.eye(3)).max() > 0
    assert np.abs(hessians[:, 14:17, 14:17]).max() > 0


def test_generic_autodiff_and_symbolic_paths_agree_with_the_batched_one():
    model = _random_model(4)
    y, command, phase = _random_points(3, 4)
    f, fy, fu, fphi = model.derivatives_and_jacobians(y, command, phase)
    for k in range(3):
        np.testing.assert_allclose(model.derivatives_generic(y[k], command[k], phase[k]), f[k], rtol=1e-12, atol=1e-12)
        z = InitializeAutoDiff(np.concatenate([y[k], command[k], [phase[k]]])).ravel()
        out = model.derivatives_generic(z[:17], z[17:23], z[23])
        np.testing.assert_allclose(ExtractValue(out).ravel(), f[k], rtol=1e-12, atol=1e-12)
        gradient = ExtractGradient(out)
        np.testing.assert_allclose(gradient[:, :17], fy[k], rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(gradient[:, 17:23], fu, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(gradient[:, 23], fphi[k], rtol=1e-10, atol=1e-10)

    system = PredictionSystem(model)
    autodiff = system.ToAutoDiffXd()
    ad_context = autodiff.CreateDefaultContext()
    z = InitializeAutoDiff(np.concatenate([y[0], [phase[0]], command[0]])).ravel()
    ad_context.SetContinuousState(z[:NUM_STATES + 1])
    autodiff.get_input_port(0).FixValue(ad_context, z[NUM_STATES + 1:])
    ad_derivatives = autodiff.EvalTimeDerivatives(ad_context).CopyToVector()
    np.testing.assert_allclose(ExtractValue(ad_derivatives).ravel()[:NUM_STATES], f[0], rtol=1e-12, atol=1e-12)
    gradient = ExtractGradient(ad_derivatives)
    np.testing.assert_allclose(gradient[:NUM_STATES, :NUM_STATES], fy[0], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(gradient[:NUM_STATES, NUM_STATES], fphi[0], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(gradient[:NUM_STATES, NUM_STATES + 1:], fu, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(gradient[NUM_STATES], 0.0)
    context = system.CreateDefaultContext()
    context.SetContinuousState(np.concatenate([y[0], [phase[0]]]))
    system.get_input_port(0).FixValue(context, command[0])
    derivatives = system.EvalTimeDerivatives(context).CopyToVector()
    np.testing.assert_allclose(derivatives[:NUM_STATES], f[0], rtol=1e-12, atol=1e-12)
    assert derivatives[NUM_STATES] == pytest.approx(2 * math.pi * 10.0)
    assert not system.HasDirectFeedthrough(0, 0)


def test_prediction_system_integrates_the_crank_phase_linearly():
    model = _random_model(5)
    system = PredictionSystem_[None](model)
    simulator = Simulator(system)
    context = simulator.get_mutable_context()
    x0 = np.concatenate([LENGTHS_NOMINAL, np.zeros(11), [0.4]])
    context.SetContinuousState(x0)
    system.get_input_port(0).FixValue(context, LENGTHS_NOMINAL)
    simulator.AdvanceTo(0.05)
    assert context.get_continuous_state_vector()[NUM_STATES] == pytest.approx(0.4 + 2 * math.pi * 10 * 0.05, rel=1e-9)
    np.testing.assert_allclose(context.get_continuous_state_vector().CopyToVector()[:6], LENGTHS_NOMINAL, atol=1e-12)


# ---------------------------------------------------------------- fitting and the data file

def test_fourier_fit_recovers_a_known_map_exactly():
    truth = _random_map(3, 7)
    rng = np.random.default_rng(8)
    n = 600
    phase = rng.uniform(0, 2 * np.pi, n)
    x = rng.normal(size=(n, NUM_MOMENT_INPUTS))
    low = np.array([lv[0] for lv in SPLINES.levels])
    high = np.array([lv[-1] for lv in SPLINES.levels])
    x[:, 0:6] = rng.uniform(low, high, (n, 6))
    moment = truth.moment(phase, x)
    fitted, stats = fit_moment_map(phase, x, moment, 3, SPLINES)
    np.testing.assert_allclose(fitted.coefficients, truth.coefficients, atol=1e-10)
    assert stats["rank"] == stats["unknowns"] == 7 * (13 + SPLINES.count + NUM_INTERACTIONS)
    basis = fourier_basis([0.0, np.pi / 2], 2)
    np.testing.assert_allclose(basis, [[1, 1, 0, 1, 0], [1, 0, 1, -1, 0]], atol=1e-15)


def test_identification_expands_about_the_configured_lengths():
    symmetric = IdentificationConfig(regulator_lengths=[7e-3, 12e-3, 10e-3])
    np.testing.assert_array_equal(symmetric.lengths_nominal(), [7e-3, 12e-3, 10e-3] * 2)
    np.testing.assert_array_equal(IdentificationConfig().lengths_nominal(), LENGTHS_NOMINAL)
    for levels, nominal, stroke in zip(length_levels(symmetric), symmetric.lengths_nominal(), REGULATOR_STROKES * 2):
        assert 0.0 in levels
        assert stroke.minimum - 1e-12 <= levels[0] + nominal and levels[-1] + nominal <= stroke.maximum + 1e-12
    for lengths in ([7e-3, 12e-3], [1e-3, 12e-3, 10e-3]):
        with pytest.raises(ValueError, match="regulator_lengths"):
            IdentificationConfig(regulator_lengths=lengths).validate("identification")


def test_grid_fit_equals_the_general_least_squares_fit():
    truth = _random_map(2, 11)
    rng = np.random.default_rng(12)
    phases = np.linspace(0, 2 * np.pi, 9, endpoint=False)
    points = rng.normal(size=(120, NUM_MOMENT_INPUTS))
    points[:, 0:6] = rng.uniform([lv[0] for lv in SPLINES.levels], [lv[-1] for lv in SPLINES.levels], (120, 6))
    moments = np.stack([truth.moment(phases, np.tile(x, (9, 1))) for x in points])
    moments += 1e-6 * rng.normal(size=moments.shape)  # not exactly representable: a real least-squares fit
    grid, grid_stats = fit_moment_map_on_grid(phases, points, moments, 2, SPLINES)
    general, general_stats = fit_moment_map(np.tile(phases, 120), np.repeat(points, 9, axis=0), moments.reshape(-1, 3),
                                            2, SPLINES)
    np.testing.assert_allclose(grid.coefficients, general.coefficients, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(grid_stats["rms_residual_Nm"], general_stats["rms_residual_Nm"], rtol=1e-6)


def test_data_file_round_trip_and_named_errors(tmp_path):
    model = _random_model(9)
    path = tmp_path / "model.json"
    model.to_json(path, metadata={"note": "round trip"})
    loaded = PredictionModel.load(path)
    np.testing.assert_array_equal(loaded.moment_map.coefficients, model.moment_map.coefficients)
    np.testing.assert_array_equal(loaded.inertia, model.inertia)
    np.testing.assert_array_equal(loaded.air_velocity_nominal, model.air_velocity_nominal)
    assert loaded.natural_frequency == RegulatorConfig().natural_frequency
    assert loaded.metadata == {"note": "round trip"}
    with pytest.raises(FileNotFoundError, match="missing.json"):
        PredictionModel.load(tmp_path / "missing.json")
    data = json.loads(path.read_text())
    data["format_version"] = 99
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match="format_version"):
        PredictionModel.load(path)
    data["format_version"] = FORMAT_VERSION
    data["inertia_B_kgm2"] = [[1, 0, 0], [0, -1, 0], [0, 0, 1]]
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match="inertia"):
        PredictionModel.load(path)


def test_fixture_identification_predicts_the_strip_model_over_a_cycle():
    """The machinery on the fixture: a point off the samples (all inputs at once, phases between samples)."""
    model, stats = strip_prediction_model(harmonics=10)
    x = np.array([3e-4, -2e-4, 2e-4, -4e-4, 3e-4, -1e-4, 0.01, -0.01, 0.0, 0.0, 0.01, 0.0,
                  0.2, -0.2, 0.1, 0.1, 0.0, -0.1])
    phases = -math.pi / 2 + 2 * math.pi * (np.arange(24) + 0.5) / 24
    x_ref = _fixture_reference_point()
    full = np.array([strip_load(p, x, None, x_ref)[1] for p in phases])
    predicted = model.moment_map.moment(phases, np.tile(x, (24, 1)))
    rms_error = np.sqrt(np.mean((predicted - full) ** 2, axis=0))
    rms_full = np.sqrt(np.mean(full**2, axis=0))
    # The pitch moment is dominated by the flapping; roll and yaw by the asymmetric inputs.
    assert rms_error[1] < 0.03 * rms_full[1]
    assert np.all(rms_error < 0.12 * rms_full)


@functools.cache
def _fixture_reference_point() -> float:
    phases = -math.pi / 2 + 2 * math.pi * np.arange(24) / 24
    loads = [strip_load(p, np.zeros(NUM_MOMENT_INPUTS)) for p in phases]
    return -np.mean([m[1] for _, m in loads]) / np.mean([f[2] for f, _ in loads])


# ---------------------------------------------------------------- the shipped model against the full model

def test_shipped_model_predicts_the_full_models_moment_over_one_cycle():
    """The identified data file against plant + indicial aerodynamics at a point it was not fitted on."""
    from aerobat_drake.control.identification import FullModelMoments, IdentificationConfig, validation_error

    model = PredictionModel.load(DEFAULT_MODEL_FILE)
    settings = model.metadata["settings"]
    sampler = FullModelMoments(config=IdentificationConfig(
        forward_speed=settings["forward_speed"], pitch=settings["pitch"], samples_per_cycle=40,
        harmonics=settings["harmonics"], regulator_lengths=settings.get("regulator_lengths", [])))
    np.testing.assert_allclose(sampler.air_velocity_nominal, model.air_velocity_nominal, rtol=1e-12)
    x = np.array([-0.8e-3, 0.6e-3, -0.3e-3, 1.2e-3, -0.4e-3, 0.5e-3] + [0.0] * 6 + [-0.2, 0.3, -0.1, -0.1, 0.0, 0.1])
    error = validation_error(model, sampler, x)
    relative = np.array(error["relative_rms_error"])
    print("one-cycle moment prediction, relative rms error (x, y, z):", relative)
    assert relative[1] < 0.05
    assert np.all(relative < 0.2)
    np.testing.assert_allclose(sampler.inertia(), model.inertia, rtol=0.02, atol=1e-3 * np.abs(model.inertia).max())


def test_flight_cycle_moments_vanish_on_the_periodic_flight_and_follow_the_flap_cycle_map():
    """The in-flight identification's samples: zero mean moment on the trimmed periodic flight (its angular
    velocity repeats), and for L5b held 0.1 mm longer on both wings the moment I·Δω/T that the shipped
    flap-cycle map's B_held gives."""
    import json

    from aerobat_drake.control.identification import FlightCycleMoments
    from aerobat_drake.diagram import build_diagram
    from aerobat_drake.flight.flap_cycle import FlapCycleMap, PeriodicFlight
    from aerobat_drake.flight.flap_cycle_model import FlapCycleModel
    from aerobat_drake.flight.trim_file import TRIM_FILE
    from aerobat_drake.scenario import Scenario

    data = json.loads(TRIM_FILE.read_text())["free_flight"]
    flight = PeriodicFlight(state=np.array(data["state"]), regulator_lengths=np.array(data["regulator_lengths"]),
                            xi=np.array(data["wagner_states"]), mean_pitch=data["mean_pitch"],
                            mean_velocity=np.array(data["mean_velocity"]), pitch_range=tuple(data["pitch_range"]),
                            residuals=np.zeros(5), iterations=0)
    sampler = FlightCycleMoments(FlapCycleMap(build_diagram(Scenario(control=False)), samples=20), flight)
    inertia = sampler.inertia()
    at_trim = sampler.cycle_moments(np.zeros(18))[0]
    # M = I·Δω/T with Δω the orbit's periodicity residual: within twice the Newton stopping rule on ωy that found
    # it (1e-3 rad/s; the rule, and as much again for the map's change since, as in
    # test_the_trimmed_start_is_a_periodic_flight_of_the_full_model). Measured: Δωy 3.8e-4 rad/s.
    assert np.all(np.abs(np.linalg.solve(inertia, at_trim) * sampler.period) <= 2e-3)  # Δω = T I⁻¹ M, rad/s
    x = np.zeros(18)
    x[[2, 5]] = 1e-4
    moment = sampler.cycle_moments(x)[0] - at_trim
    model = FlapCycleModel.load()
    expected = inertia @ (model.B_held[2:5, :6] @ x[:6]) / model.period  # (the lengths' columns)
    assert abs(moment[1]) > 1e-4
    # The linear map's B_held is a central difference over ±0.1 mm; this is a one-sided 0.1 mm step, with
    # its second-order part (measured: within 5 % of the pitch moment).
    np.testing.assert_allclose(moment, expected, atol=0.1 * abs(expected[1]))
