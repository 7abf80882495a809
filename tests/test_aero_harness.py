"""The plain-wing harness (Σ_Aero alone in prescribed motion) and the unsteady lifting line and induced drag
it validates, against closed forms: the motion's velocities against its poses' time derivatives, the mirrored
pair against the same strips on one body, symmetry, the periodic start, the elliptic wing's lift slope and
induced drag (Prandtl), the unsteady lifting line's first-order step response, and Garrick's thrust of a
plunging plate."""

import math

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialVelocity
from pydrake.systems.analysis import Simulator

from aerobat_drake.aero.indicial_aero import AeroConfig, IndicialAero, plain_wing_strip_geometry
from aerobat_drake.aero.plain_wing import (
    PlainWing,
    PlainWingMotion,
    fly_plain_wing,
    plain_wing_motion,
    plain_wing_strips,
)
from aerobat_drake.config import ConfigError

RHO = 1.225
NO_DRAG = [0.0, 0.0, 2.04, -9.82]


def test_motion_velocities_are_the_time_derivatives_of_the_poses():
    """Flap, plunge and pitch together: central differences of the half-wings' poses give their spatial
    velocities (ω from Ṙ Rᵀ)."""
    wing = PlainWing(root_offset=0.01)
    motion = PlainWingMotion(flap_amplitude=0.4, plunge_amplitude=0.02, plunge_phase=0.3, pitch_amplitude=0.2,
                             pitch_phase=-1.0, pitch_axis=0.4)
    at, t, dt = plain_wing_motion(wing, motion), 0.0137, 1e-6
    (poses_minus, _), (poses, velocities), (poses_plus, _) = at(t - dt), at(t), at(t + dt)
    for k in (1, 2):
        v = (poses_plus[k].translation() - poses_minus[k].translation()) / (2 * dt)
        R_dot = (poses_plus[k].rotation().matrix() - poses_minus[k].rotation().matrix()) / (2 * dt)
        skew = R_dot @ poses[k].rotation().matrix().T
        omega = np.array([skew[2, 1], skew[0, 2], skew[1, 0]])
        np.testing.assert_allclose(velocities[k].translational(), v, atol=1e-6)
        np.testing.assert_allclose(velocities[k].rotational(), omega, atol=1e-6)


def test_mirrored_pair_in_steady_flight_is_the_same_wing_on_one_body():
    """No motion but the flight: the two halves' lift and drag are those of the same strips on one body
    (plain_wing_strip_geometry), and the wing makes no side force."""
    wing = PlainWing()
    motion = PlainWingMotion(speed=3.0, incidence=math.radians(6.0))
    history = fly_plain_wing(wing, motion, AeroConfig(), cycles=1, steps_per_cycle=100)
    strips = plain_wing_strips(wing)
    y = strips.p_LQ[:, 1]
    one_body = IndicialAero(plain_wing_strip_geometry(strips.chord, y, strips.width, span=wing.span,
                                                      quarter_chord_x=-0.25 * wing.chord), AeroConfig())
    context = one_body.CreateDefaultContext()
    poses, velocities = plain_wing_motion(wing, motion)(0.0)
    one_body.get_body_poses_input_port().FixValue(context, [poses[1]])
    one_body.get_body_spatial_velocities_input_port().FixValue(context, [velocities[1]])
    ss = one_body.state_space(context)
    context.SetContinuousState(np.linalg.solve(ss.A, -ss.B @ ss.y1))  # the settled lags
    expected = one_body.get_total_force_output_port().Eval(context)  # (in the body's frame)
    expected_W = poses[1].rotation().matrix() @ expected
    np.testing.assert_allclose(history.force_W[-1], expected_W, rtol=1e-9, atol=1e-12)
    assert abs(history.force_W[-1, 1]) < 1e-15


def test_symmetric_flapping_makes_no_side_force_and_the_periodic_start_is_periodic():
    """Both halves flapping ±30° at 10 Hz: no side force at any step, and the first cycle (from the
    periodic lag response) repeats in the second to 1e-4 of the lift's swing (after the first step, whose
    added-mass acceleration differences the motion at h/2 against the memory set at t = 0)."""
    for config in (AeroConfig(), AeroConfig(added_mass=True, unsteady_lifting_line=True, induced_drag=True)):
        history = fly_plain_wing(PlainWing(), PlainWingMotion(flap_amplitude=math.radians(30.0)), config,
                                 steps_per_cycle=400)
        lift = history.force_W[:, 2]
        assert np.abs(history.force_W[:, 1]).max() < 1e-12 * np.abs(lift).max()
        np.testing.assert_allclose(lift[401:], lift[1:400], atol=1e-4 * np.ptp(lift))


def elliptic_wing(aspect_ratio, config, strips=40):
    span = 1.0
    root_chord = 4 * span / (math.pi * aspect_ratio)
    y = -0.5 * span + (np.arange(strips) + 0.5) * span / strips
    chords = root_chord * np.sqrt(1 - (2 * y / span) ** 2)
    return IndicialAero(plain_wing_strip_geometry(chords, y, np.full(strips, span / strips), span=span), config), chords


def translating_at(system, context, speed, alpha):
    system.get_body_poses_input_port().FixValue(context, [RigidTransform()])
    system.get_body_spatial_velocities_input_port().FixValue(
        context, [SpatialVelocity(np.zeros(3), speed * np.array([math.cos(alpha), 0.0, -math.sin(alpha)]))])


@pytest.mark.parametrize("aspect_ratio", [4, 8])
def test_elliptic_wing_induced_drag_is_prandtls(aspect_ratio):
    """Settled (with the unsteady lifting line too): C_Lα = 2π/(1 + 2/AR) and, with the induced drag, the
    force along the flight is −C_L²/(πAR)·qS (Prandtl's elliptic wing; no profile drag). 15 Fourier terms over
    the 40 strips (least squares): with as many terms as strips the collocation is ill-conditioned at the
    tips, where the paper's lifting line then puts a downwash 8 times the elliptic one on the last strip
    (its total lift stays within 1 %, tests/test_aero.py, but not its induced drag)."""
    speed, alpha = 10.0, math.radians(3.0)
    for unsteady_lifting_line in (False, True):
        system, chords = elliptic_wing(aspect_ratio, AeroConfig(high_alpha_model="linear", drag_fit=NO_DRAG,
                                                                induced_drag=True, fourier_terms=15,
                                                                unsteady_lifting_line=unsteady_lifting_line))
        context = system.CreateDefaultContext()
        translating_at(system, context, speed, alpha)
        ss = system.state_space(context)
        context.SetContinuousState(np.linalg.solve(ss.A, -ss.B @ ss.y1))
        q_s = 0.5 * RHO * speed**2 * np.sum(chords * system.strips.width)
        force = system.get_total_force_output_port().Eval(context)
        along = np.array([math.cos(alpha), 0.0, -math.sin(alpha)])
        lift = np.sum(system.get_strip_output_port("strip_lift").Eval(context))
        c_l = lift / q_s
        assert c_l / alpha == pytest.approx(2 * math.pi / (1 + 2 / aspect_ratio), rel=0.01)
        assert force @ along / q_s == pytest.approx(-c_l**2 / (math.pi * aspect_ratio), rel=0.01)


def test_unsteady_lifting_line_step_response_of_an_elliptic_wing():
    """An elliptic wing started impulsively at α in 2-D quasi-steady flow (no Wagner lag): only the
    elliptic mode is loaded, ζ̇₁ = λ₁(G₁ − ζ₁) with λ₁ = 4U/b and G₁ = ½a0c₀(Uα − ζ₁/(2b)), so the lift goes
    from the 2-D value 2πα·qS to the 3-D one 2πα/(1 + 2/AR)·qS as e^(−t/τ), τ = (b/4U)·AR/(AR + 2)."""
    aspect_ratio, speed, alpha, span = 6.0, 5.0, math.radians(2.0), 1.0
    system, chords = elliptic_wing(aspect_ratio, AeroConfig(high_alpha_model="linear", unsteady=False,
                                                            unsteady_lifting_line=True))
    simulator = Simulator(system)
    context = simulator.get_mutable_context()
    translating_at(system, context, speed, alpha)
    simulator.get_mutable_integrator().set_target_accuracy(1e-10)
    q_s = 0.5 * RHO * speed**2 * np.sum(chords * system.strips.width)
    tau = span / (4 * speed) * aspect_ratio / (aspect_ratio + 2)
    two_d, three_d = 2 * math.pi * alpha, 2 * math.pi * alpha / (1 + 2 / aspect_ratio)
    for t in (0.0, 0.3 * tau, tau, 3 * tau):
        simulator.AdvanceTo(t)
        c_l = np.sum(system.get_strip_output_port("strip_lift").Eval(context)) / q_s
        assert c_l == pytest.approx(three_d + (two_d - three_d) * math.exp(-t / tau), rel=1e-6), t


def test_plunging_plate_thrust_is_garricks():
    """A 2-D plate in harmonic plunge at k = 0.5 and 1.5: with the induced drag the mean thrust is Garrick's
    πρbω²H²|C(k)|² (here with Jones' C_J, which Σ_Aero carries), within the time discretisation's 1 %;
    without it the paper's lift gives πρbω²H² Re C_J(k)."""
    chord, speed = 0.1155, 2.5
    b = 0.5 * chord
    for k in (0.5, 1.5):
        c_j = 1.0 - 0.165 * 1j * k / (1j * k + 0.0455) - 0.335 * 1j * k / (1j * k + 0.3)
        omega = k * speed / b
        height = 0.02 * b / k
        motion = PlainWingMotion(speed=speed, incidence=0.0, frequency=omega / (2 * math.pi), plunge_amplitude=height)
        scale = math.pi * RHO * b * omega**2 * height**2
        for induced_drag, expected in ((True, abs(c_j) ** 2), (False, c_j.real)):
            config = AeroConfig(lifting_line=False, drag_fit=NO_DRAG, induced_drag=induced_drag)
            history = fly_plain_wing(PlainWing(span=1.0, chord=chord, strips=2), motion, config).last_cycle()
            assert np.mean(history.force_W[:, 0]) / scale == pytest.approx(expected, rel=0.01), (k, induced_drag)


def test_harness_configs_name_the_field():
    with pytest.raises(ConfigError, match=r"wing\.strips"):
        plain_wing_strips(PlainWing(strips=15))
    with pytest.raises(ConfigError, match=r"motion\.pitch_axis"):
        plain_wing_motion(PlainWing(), PlainWingMotion(pitch_axis=1.5))
    with pytest.raises(ConfigError, match=r"aero\.unsteady_lifting_line"):
        AeroConfig(unsteady_lifting_line=True, lifting_line=False).validate("aero")
    with pytest.raises(ConfigError, match=r"aero\.added_mass"):
        IndicialAero(plain_wing_strips(PlainWing()), AeroConfig(added_mass=True))  # no time step
