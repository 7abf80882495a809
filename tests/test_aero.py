"""Σ_Aero against closed forms: Wagner (Jones and the exact table), 2-D and lifting-line steady lift, the
state-space form, symmetry and reversal, zero airspeed, and the plant connection."""

import math

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.math import SpatialVelocity
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import SpatialInertia
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import DiagramBuilder, EventStatus

from aerobat_drake.aero.indicial_aero import (
    HIGH_ALPHA_MODELS,
    AeroConfig,
    IndicialAero,
    add_indicial_aero,
    plain_wing_strip_geometry,
    robot_strip_geometry,
)
from aerobat_drake.aero.prescribed_motion import (
    ROBOT_BODY_INDEX,
    PrescribedBodyMotion,
    PrescribedFlapping,
    steady_translation,
)
from aerobat_drake.config import ConfigError, load_typed
from aerobat_drake.studies.benchmark import flapping_aerobat

RHO = 1.225

# VALIDATION.md: the exact Wagner function φ(s).
EXACT_WAGNER = {0.5: 0.55566, 1: 0.60061, 2: 0.66929, 4: 0.75797, 6: 0.81255, 10: 0.87504, 20: 0.93665,
                50: 0.97676}


def jones(s):
    return 1.0 - 0.165 * math.exp(-0.0455 * s) - 0.335 * math.exp(-0.3 * s)


def strip_velocity(speed, alpha):
    """Velocity of a wing (chord +x, normal +z) that meets the air at angle of attack alpha."""
    return speed * np.array([math.cos(alpha), 0.0, -math.sin(alpha)])


def fix_motion(system, context, poses, velocities):
    system.get_body_poses_input_port().FixValue(context, list(poses))
    system.get_body_spatial_velocities_input_port().FixValue(context, list(velocities))


def translating(system, context, v_W, X_WA=RigidTransform()):
    fix_motion(system, context, [X_WA], [SpatialVelocity(np.zeros(3), np.asarray(v_W, dtype=float))])


def lift(system, context):
    return system.get_strip_output_port("strip_lift").Eval(context)


def robot_aero(config=None):
    motion = PrescribedFlapping(samples=360)
    config = config if config is not None else AeroConfig()
    return IndicialAero(robot_strip_geometry(motion.planform, ROBOT_BODY_INDEX), config, motion.mass_model), motion


def equilibrium(system, context):
    """ξ with ξ̇ = 0 at the context's inputs (via the state-space form, checked below)."""
    ss = system.state_space(context)
    return np.linalg.solve(ss.A, -ss.B @ ss.y1)


def test_wagner_step_follows_jones_and_the_exact_table():
    """One 2-D strip, step in α at constant U from ξ = 0: C_L/(2πα) = φ(s), s = 2Ut/c."""
    chord, speed, alpha = 0.1, 10.0, math.radians(2.0)
    system = IndicialAero(plain_wing_strip_geometry([chord], [0.0], [1.0], span=10.0),
                          AeroConfig(lifting_line=False, high_alpha_model="linear"))
    simulator = Simulator(system)
    context = simulator.get_mutable_context()
    translating(system, context, strip_velocity(speed, alpha))
    ResetIntegratorFromFlags(simulator, "runge_kutta5", 1e-3)
    simulator.get_mutable_integrator().set_target_accuracy(1e-12)
    simulator.Initialize()
    quasi_steady = 0.5 * RHO * speed**2 * chord * 2.0 * math.pi * alpha
    assert lift(system, context)[0] / quasi_steady == pytest.approx(0.5, abs=1e-12)  # φ(0+) = 1/2
    for s in sorted(set(EXACT_WAGNER) | {0.25, 3.0, 30.0, 100.0}):
        simulator.AdvanceTo(s * chord / (2.0 * speed))
        phi = lift(system, context)[0] / quasi_steady
        assert phi == pytest.approx(jones(s), abs=1e-6), s
        if s in EXACT_WAGNER:
            assert abs(phi - EXACT_WAGNER[s]) < 0.01, s


@pytest.mark.parametrize("model, closed_form", [
    ("linear", lambda a: 2 * math.pi * a),
    ("flat_plate", lambda a: math.pi * math.sin(2 * a)),
    ("fitted", lambda a: 0.225 + 1.58 * math.sin(math.radians(2.13 * math.degrees(a) - 7.2))),
])
def test_2d_steady_state_is_the_quasi_steady_lift(model, closed_form):
    """Once the lags settle (s = 600), a 2-D strip's C_L is the section curve at α."""
    chord, speed, alpha = 0.2, 20.0, math.radians(12.0)
    system = IndicialAero(plain_wing_strip_geometry([chord], [0.0], [0.5], span=10.0),
                          AeroConfig(lifting_line=False, high_alpha_model=model))
    simulator = Simulator(system)
    translating(system, simulator.get_mutable_context(), strip_velocity(speed, alpha))
    ResetIntegratorFromFlags(simulator, "runge_kutta3", 0.05)
    simulator.get_mutable_integrator().set_target_accuracy(1e-9)
    simulator.AdvanceTo(600 * chord / (2 * speed))
    c_l = lift(system, simulator.get_context())[0] / (0.5 * RHO * speed**2 * chord * 0.5)
    assert c_l == pytest.approx(closed_form(alpha), rel=1e-6)


@pytest.mark.parametrize("alpha_deg", [5.0, 30.0, 60.0, 85.0])
def test_2d_steady_lift_of_the_normal_velocity_law(alpha_deg):
    """The group's law: once the lags settle, a 2-D strip's lift is ½ρU²c·a0·sin α (⟂ v) at any α."""
    chord, speed, width, alpha = 0.2, 5.0, 0.5, math.radians(alpha_deg)
    system = IndicialAero(plain_wing_strip_geometry([chord], [0.0], [width], span=10.0),
                          AeroConfig(lifting_line=False, high_alpha_model="normal_velocity"))
    context = system.CreateDefaultContext()
    translating(system, context, strip_velocity(speed, alpha))
    context.SetContinuousState(equilibrium(system, context))
    expected = 0.5 * RHO * speed**2 * chord * width * 2 * math.pi * math.sin(alpha)
    assert lift(system, context)[0] == pytest.approx(expected, rel=1e-9)


def test_robot_steady_state_with_lifting_line_equals_the_quasi_steady_model():
    """Robot strips in steady translation: the unsteady model's equilibrium (lags settled) gives the
    lifts of the quasi-steady model (φ ≡ 1) with the same lifting line."""
    motion = PrescribedFlapping(samples=360)
    poses, _ = motion(0.03)
    v_W = np.array([3.0, 0.2, -0.8])
    velocities = [SpatialVelocity(np.zeros(3), v_W) for _ in poses]
    outputs = []
    for unsteady in (True, False):
        system, _ = robot_aero(AeroConfig(unsteady=unsteady))
        context = system.CreateDefaultContext()
        fix_motion(system, context, poses, velocities)
        if unsteady:
            context.SetContinuousState(equilibrium(system, context))
            assert np.abs(system.EvalTimeDerivatives(context).CopyToVector()).max() < 1e-12
        outputs.append(lift(system, context))
    assert np.abs(outputs[0]).min() > 1e-4
    np.testing.assert_allclose(outputs[0], outputs[1], rtol=1e-9, atol=1e-12)


def elliptic_wing(aspect_ratio, strips, fourier_terms):
    span, n = 1.0, strips
    root_chord = 4 * span / (math.pi * aspect_ratio)
    y = -0.5 * span + (np.arange(n) + 0.5) * span / n
    chords = root_chord * np.sqrt(1 - (2 * y / span) ** 2)
    config = AeroConfig(high_alpha_model="linear", unsteady=False, fourier_terms=fourier_terms)
    return IndicialAero(plain_wing_strip_geometry(chords, y, np.full(n, span / n), span=span), config), chords


@pytest.mark.parametrize("aspect_ratio", [6, 10])
@pytest.mark.parametrize("fourier_terms", [40, 15])
def test_elliptic_wing_lift_slope(aspect_ratio, fourier_terms):
    """C_Lα = 2π/(1 + 2/AR) for an elliptic planform (collocation with 40 terms, or least squares)."""
    system, chords = elliptic_wing(aspect_ratio, 40, fourier_terms)
    context = system.CreateDefaultContext()
    speed, alpha = 10.0, math.radians(3.0)
    translating(system, context, strip_velocity(speed, alpha))
    area = np.sum(chords * system.strips.width)
    c_l_alpha = np.sum(lift(system, context)) / (0.5 * RHO * speed**2 * area * alpha)
    assert c_l_alpha == pytest.approx(2 * math.pi / (1 + 2 / aspect_ratio), rel=0.01)
    total = system.get_total_force_output_port().Eval(context)
    drag_free = np.sum(lift(system, context)) * np.array([math.sin(alpha), 0.0, math.cos(alpha)])
    np.testing.assert_allclose(total - drag_free, -np.sum(system.get_strip_output_port("strip_drag").Eval(context))
                               * strip_velocity(1.0, alpha), atol=1e-12)


def test_zero_air_relative_velocity_gives_zero_force():
    """Wings at rest in still air, and wings carried by a wind that moves with them: no force, no ξ̇."""
    system, motion = robot_aero()
    context = system.CreateDefaultContext()
    poses, _ = motion(0.02)
    rng = np.random.default_rng(3)
    context.SetContinuousState(rng.normal(size=system.num_continuous_states()))
    for v_W, wind in ((np.zeros(3), None), (np.array([1.5, -0.3, 0.7]), np.array([1.5, -0.3, 0.7]))):
        fix_motion(system, context, poses, [SpatialVelocity(np.zeros(3), v_W)] * len(poses))
        if wind is not None:
            system.get_wind_velocity_input_port().FixValue(context, wind)
        for force in system.get_spatial_forces_output_port().Eval(context):
            assert np.all(force.F_Bq_W.get_coeffs() == 0.0)
        assert np.all(lift(system, context) == 0.0)
        assert np.all(system.get_strip_output_port("strip_drag").Eval(context) == 0.0)
        assert np.all(system.EvalTimeDerivatives(context).CopyToVector() == 0.0)


@pytest.mark.parametrize("model", HIGH_ALPHA_MODELS)
@pytest.mark.parametrize("options", [dict(lifting_line=True), dict(lifting_line=False),
                                     dict(unsteady_lifting_line=True, three_quarter_chord=True)])
def test_state_space_form_equals_derivatives_and_lift(model, options):
    """ξ̇ = A ξ + B y1 and strip lift = C ξ + D y1 at random states, gait phases and body motions (with the
    unsteady lifting line, ξ carries its wake states too)."""
    system, motion = robot_aero(AeroConfig(high_alpha_model=model, **options))
    context = system.CreateDefaultContext()
    rng = np.random.default_rng(7)
    for _ in range(5):
        motion.V_WB = SpatialVelocity(rng.normal(size=3) * 3.0, rng.normal(size=3) * 2.0)
        fix_motion(system, context, *motion(rng.uniform(0.0, 0.1)))
        system.get_wind_velocity_input_port().FixValue(context, rng.normal(size=3))
        xi = rng.normal(size=system.num_continuous_states()) * 0.3
        context.SetContinuousState(xi)
        ss = system.state_space(context)
        xdot = system.EvalTimeDerivatives(context).CopyToVector()
        np.testing.assert_allclose(xdot, ss.A @ xi + ss.B @ ss.y1, rtol=1e-10, atol=1e-10 * np.abs(xdot).max())
        y2 = lift(system, context)
        np.testing.assert_allclose(y2, ss.C @ xi + ss.D @ ss.y1, rtol=1e-10, atol=1e-10 * np.abs(y2).max())


@pytest.mark.parametrize("model", HIGH_ALPHA_MODELS)
def test_reversing_the_direction_of_flight_reverses_the_drag(model):
    """A wing flying at +v and at −v (settled lags): the drag opposes the motion in both. Under the laws of
    α_w the whole force reverses (the membrane is fore-aft symmetric, α → α − π); the normal-velocity law
    is a function of the normal velocity alone, so its lift stays as it is (Γ and v both reverse)."""
    n = 8
    y = -0.3 + (np.arange(n) + 0.5) * 0.6 / n
    geometry = plain_wing_strip_geometry(np.full(n, 0.1), y, np.full(n, 0.6 / n), span=0.6)
    system = IndicialAero(geometry, AeroConfig(high_alpha_model=model))
    context = system.CreateDefaultContext()
    forces = []
    for sign in (1.0, -1.0):
        v_W = sign * strip_velocity(4.0, math.radians(8.0))
        translating(system, context, v_W)
        context.SetContinuousState(equilibrium(system, context))
        drag = system.get_strip_output_port("strip_drag").Eval(context)
        force = system.get_total_force_output_port().Eval(context)
        lift_part = np.sum(system.get_strip_output_port("strip_lift").Eval(context))
        # the drag, the part of the force along the motion, opposes it
        assert force @ v_W / np.linalg.norm(v_W) == pytest.approx(-np.sum(drag), rel=1e-12)
        assert np.sum(drag) > 0 and abs(lift_part) > 0
        forces.append(force)
    if model == "normal_velocity":
        along = v_W / np.linalg.norm(v_W)
        lift_force = forces[0] - (forces[0] @ along) * along
        np.testing.assert_allclose(forces[1], lift_force - (forces[0] @ along) * along, rtol=1e-12)
    else:
        np.testing.assert_allclose(forces[1], -forces[0], rtol=1e-12)


def test_angle_of_attack_beyond_90_degrees_and_backwards_flow():
    """A strip moving trailing edge first at 170°: α reported as 170°, force finite, drag along −v."""
    system = IndicialAero(plain_wing_strip_geometry([0.1], [0.0], [0.2], span=1.0),
                          AeroConfig(lifting_line=False))
    context = system.CreateDefaultContext()
    for alpha_deg in (100.0, 170.0, -135.0, 90.0, -90.0):
        v_W = strip_velocity(3.0, math.radians(alpha_deg))
        translating(system, context, v_W)
        alpha = system.get_strip_output_port("strip_angle_of_attack").Eval(context)[0]
        assert math.degrees(alpha) == pytest.approx(alpha_deg)
        force = system.get_total_force_output_port().Eval(context)
        drag = system.get_strip_output_port("strip_drag").Eval(context)[0]
        assert np.all(np.isfinite(force))
        assert force @ v_W / 3.0 == pytest.approx(-drag)


def test_non_finite_input_raises_naming_the_strip_and_time():
    system, motion = robot_aero()
    context = system.CreateDefaultContext()
    context.SetTime(0.25)
    poses, velocities = motion(0.0)
    velocities[ROBOT_BODY_INDEX["right_radius"]] = SpatialVelocity(np.zeros(3), [math.nan, 0.0, 0.0])
    fix_motion(system, context, poses, velocities)
    with pytest.raises(RuntimeError, match=r"strip right_strip_3 .* at t = 0.25 s"):
        system.get_spatial_forces_output_port().Eval(context)


def test_bound_vortex_segments_carry_the_kutta_joukowski_lift():
    """Each strip's segment has the strip's width, is centred on its quarter chord and, with its sense,
    gives the strip's lift as ρ·Γ·(v_air × ℓ) (Kutta–Joukowski)."""
    system, motion = robot_aero(AeroConfig(lifting_line=False, drag_fit=[0.0, 0.0, 2.04, -9.82]))
    context = system.CreateDefaultContext()
    motion.V_WB = SpatialVelocity(np.zeros(3), [2.0, 0.0, 0.0])
    poses, velocities = motion(0.021)
    fix_motion(system, context, poses, velocities)
    context.SetContinuousState(np.random.default_rng(1).normal(size=system.num_continuous_states()) * 0.1)
    segments = system.get_bound_vortex_output_port().Eval(context).reshape(-1, 2, 3)
    np.testing.assert_allclose(np.linalg.norm(segments[:, 1] - segments[:, 0], axis=1), system.strips.width)
    gamma = system.get_strip_output_port("strip_circulation").Eval(context)
    forces = system.get_spatial_forces_output_port().Eval(context)
    for k, body in enumerate(system.strips.body_indices):
        X_WL, V_WL = poses[body], velocities[body]
        total = np.zeros(3)
        for i in np.flatnonzero(system.strips.slot == k):
            midpoint = 0.5 * (segments[i, 0] + segments[i, 1])
            v_air = -(V_WL.translational() + np.cross(V_WL.rotational(), midpoint - X_WL.translation()))
            e_s = (segments[i, 1] - segments[i, 0]) / system.strips.width[i]
            v_air -= (v_air @ e_s) * e_s  # strip theory: the spanwise flow carries no lift
            ell = system.bound_vortex_sense[i] * (segments[i, 1] - segments[i, 0])
            total += RHO * gamma[i] * np.cross(v_air, ell)
        np.testing.assert_allclose(forces[k].F_Bq_W.translational(), total, rtol=1e-10, atol=1e-14)
        assert forces[k].body_index == body


def test_mirror_symmetric_gait_gives_no_roll_or_yaw_moment():
    """Prescribed symmetric gait in straight flight: roll and yaw moments and side force vanish (to
    round-off) at every sample of a cycle, while the pitch moment does not."""
    system, motion = robot_aero()
    context = system.CreateDefaultContext()
    motion.X_WB0 = RigidTransform(RotationMatrix.MakeYRotation(math.radians(-10.0)), np.zeros(3))
    motion.V_WB = SpatialVelocity(np.zeros(3), [2.0, 0.0, 0.3])
    rng = np.random.default_rng(5)
    xi = rng.normal(size=system.num_continuous_states() // 2)  # the same lag states on both wings
    n = system.strips.count // 2
    context.SetContinuousState(np.concatenate([xi[:n], xi[:n], xi[n:], xi[n:]]))
    pitch = []
    for t in motion.sample_times[::12]:
        fix_motion(system, context, *motion(t))
        force = system.get_total_force_output_port().Eval(context)
        moment = system.get_total_moment_output_port().Eval(context)
        scale = np.abs(force).max() * 0.2
        assert abs(force[1]) <= 1e-12 * scale * 5
        assert abs(moment[0]) <= 1e-12 * scale and abs(moment[2]) <= 1e-12 * scale
        pitch.append(moment[1])
    assert np.abs(pitch).max() > 1e-3


def test_free_plate_in_a_plant_matches_the_prescribed_motion():
    """A free plate body in a MultibodyPlant: the forces applied through the plant's ports equal those
    of the same wing driven by PrescribedBodyMotion, and a simulation of the plate runs."""
    chords, y, widths = [0.1, 0.12, 0.1], [-0.1, 0.0, 0.1], [0.1, 0.1, 0.1]
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.0), builder)
    plate = plant.AddRigidBody("plate", SpatialInertia.SolidBoxWithMass(0.02, 0.1, 0.3, 0.002))
    plant.Finalize()
    geometry = plain_wing_strip_geometry(chords, y, widths, span=0.3, quarter_chord_x=0.02,
                                         body_index=int(plate.index()))
    aero = add_indicial_aero(builder, plant, AeroConfig(), strips=geometry)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    X_WP = RigidTransform(RotationMatrix.MakeYRotation(-0.2), [0.0, 0.0, 1.0])
    V_WP = SpatialVelocity([0.3, -0.5, 0.1], [3.0, 0.0, -0.4])
    plant.SetFreeBodyPose(plant_context, plate, X_WP)
    plant.SetFreeBodySpatialVelocity(plant_context, plate, V_WP)
    from_plant = aero.get_spatial_forces_output_port().Eval(aero.GetMyContextFromRoot(context))[0]

    reference = IndicialAero(plain_wing_strip_geometry(chords, y, widths, span=0.3, quarter_chord_x=0.02),
                             AeroConfig())
    reference_context = reference.CreateDefaultContext()
    fix_motion(reference, reference_context, [X_WP], [V_WP])
    expected = reference.get_spatial_forces_output_port().Eval(reference_context)[0]
    np.testing.assert_allclose(from_plant.F_Bq_W.get_coeffs(), expected.F_Bq_W.get_coeffs(), rtol=1e-12)
    assert from_plant.body_index == plate.index()

    simulator = Simulator(diagram, context)
    simulator.AdvanceTo(0.05)
    v_end = plant.EvalBodySpatialVelocityInWorld(plant_context, plate).translational()
    assert np.all(np.isfinite(v_end)) and v_end[0] < 3.0  # the drag slows the plate


def test_config_validation_names_the_field_and_yaml_loads():
    with pytest.raises(ConfigError, match=r"aero\.wagner_amplitudes"):
        IndicialAero(plain_wing_strip_geometry([0.1], [0.0], [0.1]), AeroConfig(wagner_amplitudes=[0.6, 0.5]))
    with pytest.raises(ConfigError, match=r"aero\.high_alpha_model"):
        AeroConfig(high_alpha_model="stalled").validate("aero")
    with pytest.raises(ConfigError, match=r"aero\.drag_fit"):
        AeroConfig(drag_fit=[1.0, 1.5, 2.04, -9.82]).validate("aero")
    with pytest.raises(ConfigError, match=r"aero\.fourier_terms"):
        IndicialAero(plain_wing_strip_geometry([0.1, 0.1], [-0.1, 0.1], [0.1, 0.1]), AeroConfig(fourier_terms=3))
    config = load_typed(AeroConfig, data="air_density: 1.0\nhigh_alpha_model: fitted\n", path="aero")
    assert config.air_density == 1.0 and config.high_alpha_model == "fitted"
    assert config.drag_fit == AeroConfig().drag_fit
    with pytest.raises(ConfigError, match=r"aero\.unknown_field"):
        load_typed(AeroConfig, data="unknown_field: 1\n", path="aero")


def test_prescribed_motion_source_drives_the_system():
    """PrescribedBodyMotion + steady_translation give the same lift as fixed inputs, at any time."""
    geometry = plain_wing_strip_geometry([0.1], [0.0], [0.2], span=1.0)
    builder = DiagramBuilder()
    source = builder.AddSystem(PrescribedBodyMotion(steady_translation(RigidTransform(), strip_velocity(5.0, 0.1))))
    aero = builder.AddSystem(IndicialAero(geometry, AeroConfig(unsteady=False, lifting_line=False)))
    builder.Connect(source.get_body_poses_output_port(), aero.get_body_poses_input_port())
    builder.Connect(source.get_body_spatial_velocities_output_port(), aero.get_body_spatial_velocities_input_port())
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    context.SetTime(0.7)
    c_l = lift(aero, aero.GetMyContextFromRoot(context))[0] / (0.5 * RHO * 25.0 * 0.1 * 0.2)
    assert c_l == pytest.approx(2 * math.pi * math.sin(0.1))  # the default law, a0 sin α at α = 0.1
    points = aero.get_bound_vortex_output_port().Eval(aero.GetMyContextFromRoot(context)).reshape(2, 3)
    np.testing.assert_allclose(points.mean(axis=0), 0.7 * strip_velocity(5.0, 0.1), atol=1e-15)


def test_plant_wing_bodies_carry_the_strips_where_the_prescribed_gait_puts_them():
    """The full plant at a crank angle and body state: its wing bodies' aerodynamic wrenches equal those of
    the kinematic stand-in (PrescribedFlapping) at the same phase: the plant's frames are the ones the
    strip layout assumes."""
    simulator, aerobat, aero = flapping_aerobat(with_aero=True)
    context = simulator.get_mutable_context()
    plant_context = aerobat.plant.GetMyMutableContextFromRoot(context)
    motion = PrescribedFlapping(samples=360)
    t = motion.sample_times[37]
    X_WB = RigidTransform(RotationMatrix.MakeYRotation(0.2), [0.1, 0.2, 0.3])
    V_WB = SpatialVelocity(np.zeros(3), [2.0, 0.1, -0.3])
    from aerobat_drake.robot.kinematics import NOMINAL_REGULATOR_LENGTHS
    aerobat.set_posture(plant_context, -math.pi / 2 + 2 * math.pi * 10.0 * t, np.tile(NOMINAL_REGULATOR_LENGTHS, 2),
                        2 * math.pi * 10.0)
    aerobat.set_body_state(plant_context, X_WB, V_WB)
    motion.X_WB0 = RigidTransform(X_WB.rotation(), X_WB.translation() - t * V_WB.translational())
    motion.V_WB = V_WB
    reference, _ = robot_aero()
    reference_context = reference.CreateDefaultContext()
    fix_motion(reference, reference_context, *motion(t))
    expected = {int(f.body_index): f.F_Bq_W.get_coeffs()
                for f in reference.get_spatial_forces_output_port().Eval(reference_context)}
    forces = aero.spatial_forces_at(aero.GetMyContextFromRoot(context))
    assert len(forces) == 4
    for force in forces:
        name = aerobat.plant.get_body(force.body_index).name()
        np.testing.assert_allclose(force.F_Bq_W.get_coeffs(), expected[ROBOT_BODY_INDEX[name]], rtol=1e-8,
                                   atol=1e-9)


def test_symmetric_gait_in_the_full_plant_has_no_roll_or_yaw_moment():
    """1 s of flapping (10 cycles) of the full plant, body held in a 2 m/s head wind, symmetric gait:
    the roll and yaw moments about the CoM vanish to round-off at every plant step."""
    simulator, aerobat, aero = flapping_aerobat(with_aero=True, free_floating=False)
    context = simulator.get_mutable_context()
    aero_context = aero.GetMyMutableContextFromRoot(context)
    aero.get_wind_velocity_input_port().FixValue(aero_context, [-2.0, 0.0, 0.0])
    moments, forces = [], []

    def record(root_context):
        moments.append(aero.get_total_moment_output_port().Eval(aero_context))
        forces.append(aero.get_total_force_output_port().Eval(aero_context))
        return EventStatus.Succeeded()

    simulator.set_monitor(record)
    simulator.AdvanceTo(1.0)
    moment, force = np.array(moments).T, np.array(forces).T
    assert moment.shape[1] >= 10000
    scale = np.abs(moment[1]).max()  # the pitch moment sets the scale
    assert scale > 1e-3 and np.abs(force[2]).max() > 0.1
    # Round-off of the two wings' arithmetic (the plant's constraint solve, the strip sums) breaks the mirror
    # symmetry by ~1e-16 per step; accumulated over the 10⁴ steps it reached 8e-13 of the pitch moment
    # (measured on two BLAS kernels). 1e-10 leaves 100× that and is far below any physical asymmetry.
    assert np.abs(moment[0]).max() < 1e-10 * scale
    assert np.abs(moment[2]).max() < 1e-10 * scale
    assert np.abs(force[1]).max() < 1e-10 * np.abs(force).max()


def test_strip_forces_sum_to_the_body_wrenches():
    """The per-strip force output (W) sums to the total of the applied spatial forces, on every body."""
    from pydrake.math import RigidTransform, RollPitchYaw
    from pydrake.multibody.math import SpatialVelocity
    from pydrake.systems.framework import DiagramBuilder

    from aerobat_drake.aero.indicial_aero import AeroConfig, add_indicial_aero
    from aerobat_drake.robot.kinematics import NOMINAL_REGULATOR_LENGTHS
    from aerobat_drake.robot.plant import PlantConfig, add_aerobat

    builder = DiagramBuilder()
    aerobat = add_aerobat(builder, PlantConfig())
    aero = add_indicial_aero(builder, aerobat.plant, AeroConfig(), connect_forces=False)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = aerobat.plant.GetMyMutableContextFromRoot(context)
    aerobat.set_posture(plant_context, 0.3, np.tile(NOMINAL_REGULATOR_LENGTHS, 2), 62.8)
    aerobat.set_body_state(plant_context, RigidTransform(RollPitchYaw(0.1, -0.2, 0.3), [0, 0, 1]),
                           SpatialVelocity([0.5, -0.2, 0.1], [2.0, 0.3, -0.5]))
    aero_context = aero.GetMyContextFromRoot(context)
    strip_force = aero.get_strip_force_output_port().Eval(aero_context).reshape(-1, 3)
    total = sum(np.asarray(f.F_Bq_W.translational()) for f in aero.spatial_forces_at(aero_context))
    assert np.linalg.norm(total) > 1e-3
    np.testing.assert_allclose(strip_force.sum(axis=0), total, rtol=1e-12, atol=1e-15)
    lift, drag = (aero.get_strip_output_port(n).Eval(aero_context) for n in ("strip_lift", "strip_drag"))
    np.testing.assert_allclose(np.linalg.norm(strip_force, axis=1), np.hypot(lift, drag), rtol=1e-9)


def test_stepping_with_the_plant_holds_the_forces_of_the_plant_state_after_each_step():
    """With the plant's time step, the spatial-force output is the state Σ_Aero sets half a step after each
    plant step: the forces at the plant's new state and the lag states stepped by RK4 (so the forces of the
    initial state until the first step, then those of each new state), and the lag states follow
    the same ODE as continuous ones to the integrator's accuracy."""
    from aerobat_drake.studies.benchmark import flapping_aerobat

    simulator, aerobat, aero = flapping_aerobat(with_aero=True)
    assert aero.time_step == aerobat.plant.time_step()
    context = simulator.get_mutable_context()
    aero_context = aero.GetMyContextFromRoot(context)
    simulator.Initialize()
    held = aero.get_spatial_forces_output_port().Eval(aero_context)
    initial = aero.spatial_forces_at(aero_context)
    for a, b in zip(held, initial):
        np.testing.assert_array_equal(a.F_Bq_W.get_coeffs(), b.F_Bq_W.get_coeffs())
    h = aero.time_step
    for k in range(1, 4):
        simulator.AdvanceTo(k * h)  # the plant has stepped k times, Σ_Aero k times (at k h − h/2)
        for a, b in zip(aero.get_spatial_forces_output_port().Eval(aero_context), aero.spatial_forces_at(aero_context)):
            np.testing.assert_allclose(a.F_Bq_W.get_coeffs(), b.F_Bq_W.get_coeffs(), rtol=1e-12, atol=1e-15)
    # One lag step against the exact solution of ξ̇ = Mξ + c over h at the airflow it steps at (the plant's
    # state after its step at 3h).
    from scipy.linalg import expm

    simulator.AdvanceTo(3.25 * h)
    xi = aero.lag_state(aero_context)
    paper = aero.state_space(aero_context)  # ξ̇ = A ξ + B y1
    M, c = paper.A, paper.B @ paper.y1
    step = expm(M * h)
    exact = step @ xi + np.linalg.solve(M, (step - np.eye(len(xi))) @ c)
    simulator.AdvanceTo(3.75 * h)
    np.testing.assert_allclose(aero.lag_state(aero_context), exact, rtol=1e-10, atol=1e-13)


def test_stepping_every_k_plant_steps_holds_the_forces_and_takes_one_exact_lag_step_of_k_steps():
    """With `update_period` = k plant steps (a fidelity setting) Σ_Aero steps half a plant step after every
    k-th plant step: its forces are held through the plant's next k steps, and its lag states take one RK4
    step of length k·h at the airflow of the plant's state then (exact for the airflow held, to RK4's
    truncation of (kh·|M|)^5/120 ≈ 1e-11 here)."""
    from pydrake.systems.analysis import Simulator
    from scipy.linalg import expm

    from aerobat_drake.diagram import build_diagram, set_initial_state
    from aerobat_drake.scenario import Scenario

    k, h = 4, 1e-4
    handles = build_diagram(Scenario(duration=0.01, control=False, aero=AeroConfig(update_period=k * h)))
    aero = handles.aero
    assert aero.time_step == pytest.approx(k * h)
    simulator = Simulator(handles.diagram)
    context = simulator.get_mutable_context()
    set_initial_state(handles, context)
    simulator.Initialize()
    aero_context = aero.GetMyContextFromRoot(context)

    def forces():
        return np.concatenate([f.F_Bq_W.get_coeffs() for f in aero.get_spatial_forces_output_port().Eval(aero_context)])

    simulator.AdvanceTo(0.75 * h)  # after Σ_Aero's first step (at h/2)
    held = forces()
    for m in range(1, k):  # the plant steps at m·h; Σ_Aero does not
        simulator.AdvanceTo((m + 0.75) * h)
        np.testing.assert_array_equal(forces(), held)
    simulator.AdvanceTo((k + 0.25) * h)  # after the plant's k-th step, before Σ_Aero's next step
    np.testing.assert_array_equal(forces(), held)
    xi = aero.lag_state(aero_context)
    paper = aero.state_space(aero_context)  # at the plant's state Σ_Aero's next step sees
    M, c = paper.A, paper.B @ paper.y1
    step = expm(M * k * h)
    exact = step @ xi + np.linalg.solve(M, (step - np.eye(len(xi))) @ c)
    truncation = (k * h * np.max(np.abs(np.linalg.eigvals(M))))**5 / 120
    simulator.AdvanceTo((k + 0.75) * h)
    np.testing.assert_allclose(aero.lag_state(aero_context), exact, rtol=0,
                               atol=10 * truncation * np.max(np.abs(exact)) + 1e-14)
    assert np.max(np.abs(forces() - held)) > 0


def test_an_update_period_that_is_not_a_whole_number_of_plant_steps_is_refused():
    from aerobat_drake.scenario import load_scenario

    with pytest.raises(ConfigError, match=r"scenario\.aero\.update_period = 0\.00025 .* whole number of plant steps"):
        load_scenario(data="aero: {update_period: 2.5e-4}\n")
    with pytest.raises(ConfigError, match=r"scenario\.aero\.update_period needs"):
        load_scenario(data="aero: {update_period: 2.0e-4, lag_integration: continuous}\n")
