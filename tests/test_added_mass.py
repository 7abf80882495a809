"""Σ_Aero's added mass and three-quarter-chord options against Theodorsen's closed form for a 2-D plate in
harmonic plunge and pitch, and the added mass's loop break (forces of the last step's accelerations) in a
plant against a plate falling broadside.

Theodorsen (NACA Report 496, 1935), per unit span, semichord b, pitch axis at a semichords behind the
mid-chord, h down and α nose up, reduced frequency k = ωb/U, C(k) = H₁⁽²⁾(k) / (H₁⁽²⁾(k) + i H₀⁽²⁾(k)):
    L = πρb²(ḧ + Uα̇ − baα̈) + 2πρUb C(k) Q,   Q = ḣ + Uα + b(½ − a)α̇,
    M_a = πρb²(baḧ − Ub(½ − a)α̇ − b²(⅛ + a²)α̈) + 2πρUb²(a + ½) C(k) Q.
Σ_Aero's circulatory part carries R. T. Jones' approximation of the Wagner function, whose frequency
response is C_J(k) = 1 − Σ A_j ik/(ik + b_j). So, with added mass and the three-quarter chord, its loads are
Theodorsen's with C_J in place of C, to the time discretisation: that is the tight check. Against the exact
C(k) the difference is the circulatory quasi-steady load times C_J(k) − C(k), which this file computes
(|C_J − C| = 0.0098, 0.0143, 0.0114, 0.0073 at k = 0.1, 0.5, 1, 2): that is the tolerance against the
exact closed form.
"""

import math

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialVelocity
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import SpatialInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, EventStatus
from scipy.special import hankel2

from aerobat_drake.aero.indicial_aero import AeroConfig, add_indicial_aero, plain_wing_strip_geometry
from aerobat_drake.aero.plain_wing import PlainWing, PlainWingMotion, fly_plain_wing

RHO = 1.225
SPEED, CHORD = 2.5, 0.1155
NO_DRAG = [0.0, 0.0, 2.04, -9.82]
STEPS_PER_CYCLE = 2000
DISCRETISATION = 0.005
"""Relative error of the stepped model on a harmonic at 2000 steps a cycle: its lag states see each step's
airflow from its end (a lag of h/2) and its accelerations are backward differences (h/2): a phase error of
ωh/2 = π/2000 = 0.16 %, and the small-amplitude nonlinearity of the lift law and force direction, below
(u_n/U)² = 4e-4."""


def exact_c(k):
    return hankel2(1, k) / (hankel2(1, k) + 1j * hankel2(0, k))


def jones_c(k, amplitudes=(0.165, 0.335), rates=(0.0455, 0.3)):
    return 1.0 - sum(a * 1j * k / (1j * k + b) for a, b in zip(amplitudes, rates))


def theodorsen(k, a, h0, alpha0, c_of_k):
    """Complex amplitudes (per unit span, e^{iωt}) of Theodorsen's lift and moment about the axis at a, and
    of their circulatory quasi-steady parts 2πρUbQ and 2πρUb²(a + ½)Q (C = 1)."""
    b = 0.5 * CHORD
    omega = k * SPEED / b
    hd, hdd = 1j * omega * h0, -omega**2 * h0
    ad, add = 1j * omega * alpha0, -omega**2 * alpha0
    q = hd + SPEED * alpha0 + b * (0.5 - a) * ad
    lift_nc = math.pi * RHO * b**2 * (hdd + SPEED * ad - b * a * add)
    moment_nc = math.pi * RHO * b**2 * (b * a * hdd - SPEED * b * (0.5 - a) * ad - b**2 * (0.125 + a**2) * add)
    lift_qs, moment_qs = 2 * math.pi * RHO * SPEED * b * q, 2 * math.pi * RHO * SPEED * b**2 * (a + 0.5) * q
    return lift_nc + lift_qs * c_of_k, moment_nc + moment_qs * c_of_k, lift_qs, moment_qs


def first_harmonic(history, values):
    omega = 2 * math.pi / history.period
    return 2.0 * np.mean(values * np.exp(-1j * omega * history.time))


def harness_loads(k, motion_kwargs, **options):
    """First harmonics of the lift and nose-up moment per unit span of a 2-D plate (two strips, no lifting
    line) flown in the harness."""
    b = 0.5 * CHORD
    motion = PlainWingMotion(speed=SPEED, incidence=0.0, frequency=k * SPEED / (2 * math.pi * b), **motion_kwargs)
    config = AeroConfig(lifting_line=False, drag_fit=NO_DRAG, **options)
    history = fly_plain_wing(PlainWing(span=1.0, chord=CHORD, strips=2), motion, config,
                             steps_per_cycle=STEPS_PER_CYCLE).last_cycle()
    return first_harmonic(history, history.force_W[:, 2]), first_harmonic(history, history.pitch_moment)


@pytest.mark.parametrize("k", [0.1, 0.5, 1.0, 2.0])
def test_plunge_against_theodorsen(k):
    """h_up = H sin ωt (Theodorsen's h0 = iH), H such that the plunge velocity is 2 % of U; the moment about
    the quarter chord (a = −½: only the non-circulatory part, its circulatory moment vanishes)."""
    b = 0.5 * CHORD
    H = 0.02 * b / k
    lift, moment = harness_loads(k, dict(plunge_amplitude=H, pitch_axis=0.25), added_mass=True)
    for c_of_k, tolerance in ((jones_c(k), 0.0), (exact_c(k), abs(jones_c(k) - exact_c(k)))):
        lift_ref, moment_ref, lift_qs, _ = theodorsen(k, -0.5, 1j * H, 0.0, c_of_k)
        assert abs(lift - lift_ref) <= tolerance * abs(lift_qs) + DISCRETISATION * abs(lift_ref), (k, lift, lift_ref)
        assert abs(moment - moment_ref) <= DISCRETISATION * abs(moment_ref), (k, moment, moment_ref)


@pytest.mark.parametrize("k", [0.1, 0.5, 1.0, 2.0])
def test_pitch_against_theodorsen(k):
    """θ = Θ sin ωt nose up (α0 = −iΘ) about the axis 40 % of the chord behind the leading edge (a = −0.2),
    Θ = 1°, with added mass and the circulation driven at the three-quarter chord; and without the added
    mass, the difference is Theodorsen's non-circulatory part."""
    a, theta = -0.2, math.radians(1.0)
    motion = dict(pitch_amplitude=theta, pitch_axis=0.5 * (a + 1.0))
    lift, moment = harness_loads(k, motion, added_mass=True, three_quarter_chord=True)
    for c_of_k, tolerance in ((jones_c(k), 0.0), (exact_c(k), abs(jones_c(k) - exact_c(k)))):
        lift_ref, moment_ref, lift_qs, moment_qs = theodorsen(k, a, 0.0, -1j * theta, c_of_k)
        assert abs(lift - lift_ref) <= tolerance * abs(lift_qs) + DISCRETISATION * abs(lift_ref), (k, lift, lift_ref)
        assert abs(moment - moment_ref) <= tolerance * abs(moment_qs) + DISCRETISATION * abs(moment_ref), \
            (k, moment, moment_ref)
    lift_c, moment_c = harness_loads(k, motion, three_quarter_chord=True)
    lift_ref, moment_ref, lift_qs, moment_qs = theodorsen(k, a, 0.0, -1j * theta, jones_c(k))
    assert abs(lift_c - lift_qs * jones_c(k)) <= DISCRETISATION * abs(lift_ref)
    assert abs(moment_c - moment_qs * jones_c(k)) <= DISCRETISATION * abs(moment_ref)


def test_jones_frequency_response_differs_from_theodorsen_by_at_most_0_015():
    """The stated tolerance: |C_J(k) − C(k)| over 1e-3 ≤ k ≤ 100 (C from the Hankel functions)."""
    k = np.logspace(-3, 2, 2000)
    error = np.abs(jones_c(k) - exact_c(k))
    assert error.max() < 0.0146
    assert abs(exact_c(1.0) - (0.5394 - 0.1003j)) < 1e-4  # the tabulated F(1) + iG(1)


def falling_plate(mass_ratio, duration=0.02):
    """A horizontal plate (added mass m_a = ρπc²Δy/4 over its strips) let go from rest in still air, in a
    discrete plant (SAP, 1e-4 s), with the added mass only (flat-plate lift law: none broadside; no drag).
    Returns the vertical velocities at every plant step, the plate's mass and its added mass."""
    chords, widths = np.full(4, CHORD), np.full(4, 0.1)
    added = RHO * math.pi * 0.25 * CHORD**2 * widths.sum()
    mass = added / mass_ratio
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=1e-4), builder)
    plate = plant.AddRigidBody("plate", SpatialInertia.SolidBoxWithMass(mass, CHORD, 0.4, 0.001))
    plant.Finalize()
    strips = plain_wing_strip_geometry(chords, [-0.15, -0.05, 0.05, 0.15], widths, span=0.4, quarter_chord_x=0.25 * CHORD,
                                       body_index=int(plate.index()))
    add_indicial_aero(builder, plant, AeroConfig(added_mass=True, high_alpha_model="flat_plate", drag_fit=NO_DRAG),
                      strips=strips)
    simulator = Simulator(builder.Build())
    context = plant.GetMyContextFromRoot(simulator.get_mutable_context())
    plant.SetFreeBodyPose(context, plate, RigidTransform([0.0, 0.0, 1.0]))
    plant.SetFreeBodySpatialVelocity(context, plate, SpatialVelocity(np.zeros(3), np.zeros(3)))
    velocities = []

    def record(root_context):  # at the plant's steps (the monitor also runs at Σ_Aero's, half a step later)
        if abs(root_context.get_time() / 1e-4 - round(root_context.get_time() / 1e-4)) < 1e-6:
            velocities.append(plant.EvalBodySpatialVelocityInWorld(context, plate).translational()[2])
        return EventStatus.Succeeded()

    simulator.set_monitor(record)
    simulator.AdvanceTo(duration)
    return np.array(velocities), mass, added


def test_falling_plate_accelerates_as_if_the_air_were_carried():
    """Broadside in still air the only force is the added mass's: the plate falls at g M/(M + m_a). With the
    force of the last step's acceleration (the loop broken by the plant step) the step-to-step acceleration
    a_k = (Mg − m_a a_(k−1))/M converges to it geometrically by −m_a/M; at m_a/M = 0.5 (a wing's 3.6 g of
    air against its 5.4 g is 0.66) the last 10 ms of velocities are the implicit result's."""
    velocities, mass, added = falling_plate(0.5)
    acceleration = np.diff(velocities[-100:]) / 1e-4
    np.testing.assert_allclose(acceleration, -9.81 * mass / (mass + added), rtol=1e-6)


def test_added_mass_heavier_than_the_body_makes_the_delayed_force_diverge():
    """The loop break's limit: with m_a/M = 2 the explicit scheme's step-to-step acceleration grows by −2 a
    step (documented in aero.py: the option is for wings heavier than their air)."""
    velocities, _, _ = falling_plate(2.0, duration=0.003)
    acceleration = np.diff(velocities) / 1e-4
    assert abs(acceleration[-1]) > 1e3 * 9.81


def test_added_mass_of_the_robots_flapping_wings_has_no_mean_over_a_cycle():
    """The robot's gait (strokes not centred on the chord axes) on a body in steady flight: the added-mass
    force −d(m u_n e_n)/dt is the rate of change of a periodic momentum, so its mean over a cycle vanishes;
    its vertical part swings by tenths of a newton (the normal part −m du_n/dt e_n alone would have a mean
    of about the robot's weight)."""
    from pydrake.systems.framework import DiagramBuilder

    from aerobat_drake.aero.indicial_aero import IndicialAero, robot_strip_geometry
    from aerobat_drake.aero.prescribed_motion import ROBOT_BODY_INDEX, PrescribedBodyMotion, PrescribedFlapping

    motion = PrescribedFlapping(V_WB=SpatialVelocity(np.zeros(3), [2.0, 0.0, 0.0]))
    steps = 1000
    forces = {}
    for added_mass in (False, True):
        builder = DiagramBuilder()
        source = builder.AddSystem(PrescribedBodyMotion(motion))
        aero = builder.AddSystem(IndicialAero(robot_strip_geometry(motion.planform, ROBOT_BODY_INDEX),
                                              AeroConfig(added_mass=added_mass), motion.mass_model,
                                              time_step=motion.period / steps))
        builder.Connect(source.get_body_poses_output_port(), aero.get_body_poses_input_port())
        builder.Connect(source.get_body_spatial_velocities_output_port(), aero.get_body_spatial_velocities_input_port())
        simulator = Simulator(builder.Build())
        context = aero.GetMyContextFromRoot(simulator.get_mutable_context())
        history = []

        def record(root_context):  # the forces held, once per step (those of the step before: both alike)
            k = root_context.get_time() * steps / motion.period - 0.5
            if abs(k - round(k)) < 1e-6:
                history.append(sum(np.asarray(f.F_Bq_W.translational())
                                   for f in aero.get_spatial_forces_output_port().Eval(context)))
            return EventStatus.Succeeded()

        simulator.set_monitor(record)
        simulator.AdvanceTo(2 * motion.period)
        forces[added_mass] = np.array(history)[-steps:]
    added = forces[True] - forces[False]  # (the circulatory forces are the same: no plant to feed back)
    assert np.ptp(added[:, 2]) > 0.2
    np.testing.assert_allclose(added.mean(axis=0), 0.0, atol=0.005 * np.ptp(added[:, 2]))
