"""Σ_Aero alone on a plain wing in prescribed rigid motion: the harness that unit-tests and validates it.

A flat rectangular wing of two mirror-image halves (`PlainWing`), each hinged at its root chord line, flies
at a constant speed and incidence (`PlainWingMotion`) while it plunges, pitches about a point of its chord
and flaps both halves about their hinge lines, each a sinusoid at one frequency. No plant: the bodies' poses
and velocities come from `PrescribedBodyMotion`, and `IndicialAero` steps its lag states (and the added
mass's accelerations) with a fixed time step, as it does beside the robot's plant.

Frames (SI units, radians): W fixed to the still air, x along the flight, z up. The wing's frame A has its
origin at the leading edge of the root chord, x_A along the chord towards the leading edge (the chord runs
from x_A = 0 to −c), y_A along the span (left), z_A up; it turns nose up by the incidence and θ(t) about the
pitch axis P, the point of the root chord a fraction `pitch_axis` of the chord behind the leading edge,
which moves at p_WP = (U t, 0, h(t)): R_WA = RotY(−(incidence + θ)). The halves' frames L (body index 1,
the left half, y > 0, and 2, the right; index 0 is the world, as in a plant) sit on their hinge lines at
y_A = ±`root_offset`, on the leading edge, turned about x_A by ±φ(t) (both tips up for φ > 0). Motions:

    φ(t) = Φ sin ωt,   h(t) = H sin(ωt + ψ_h),   θ(t) = Θ sin(ωt + ψ_θ),   ω = 2πf.

`fly_plain_wing` flies it and returns the force on the wing in W (lift along +z, thrust along +x) and the
nose-up moment about the pitch axis. It starts the lag states at their periodic response to the motion, so
that the second cycle is the periodic one. aero_validation.py compares it with a panel method.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable, NamedTuple

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.math import SpatialVelocity
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, EventStatus

from aerobat_drake.aero.indicial_aero import AeroConfig, IndicialAero, StripGeometry, _cross, periodic_lag_response
from aerobat_drake.aero.prescribed_motion import PrescribedBodyMotion
from aerobat_drake.config import ConfigError, check_nonnegative, check_positive, check_range, validate

HARNESS_BODY_INDEX = {"left": 1, "right": 2}
"""Body indices of the half-wings in the harness's pose lists (index 0 is the world)."""


@dataclasses.dataclass
class PlainWing:
    """A flat rectangular wing: two mirror-image halves hinged at their root chord lines."""

    span: float = 0.414
    """Tip-to-tip span b, m (also the lifting line's span). Default: the robot's extended wing."""
    chord: float = 0.1155
    """Chord c, m. Default: the robot's wing area (0.0478 m²) over its span: aspect ratio 3.6."""
    strips: int = 16
    """Strips over the whole span (half on each half), of equal width."""
    root_offset: float = 0.0
    """Distance of each hinge line from the centre line, m: the halves span root_offset ≤ |y| ≤ b/2."""

    def validate(self, path: str) -> None:
        check_positive(f"{path}.span", self.span)
        check_positive(f"{path}.chord", self.chord)
        check_range(f"{path}.root_offset", self.root_offset, 0.0, 0.49 * self.span)
        if isinstance(self.strips, bool) or not isinstance(self.strips, int) or self.strips < 2 or self.strips % 2:
            raise ConfigError(f"{path}.strips = {self.strips!r} is invalid: must be an even integer >= 2")

    @property
    def area(self) -> float:
        """The two halves' planform area, m²."""
        return self.chord * (self.span - 2.0 * self.root_offset)


@dataclasses.dataclass
class PlainWingMotion:
    """The wing's prescribed motion (module docstring): flight at a speed and incidence, and sinusoidal
    flapping, plunge and pitch at one frequency."""

    speed: float = 2.5
    """U, m/s, along +x_W."""
    incidence: float = math.radians(5.0)
    """Mean angle of the chord to the flight path, nose up, rad."""
    frequency: float = 10.0
    """f, Hz."""
    flap_amplitude: float = 0.0
    """Φ, each half about its hinge line (tips up for φ > 0), rad."""
    plunge_amplitude: float = 0.0
    """H, up positive, m."""
    plunge_phase: float = 0.0
    """ψ_h, rad."""
    pitch_amplitude: float = 0.0
    """Θ, nose up positive, rad."""
    pitch_phase: float = 0.0
    """ψ_θ, rad."""
    pitch_axis: float = 0.25
    """The pitch axis P as a fraction of the chord behind the leading edge."""

    def validate(self, path: str) -> None:
        check_positive(f"{path}.speed", self.speed)
        check_range(f"{path}.incidence", self.incidence, -math.pi / 2, math.pi / 2)
        check_positive(f"{path}.frequency", self.frequency)
        check_range(f"{path}.flap_amplitude", self.flap_amplitude, 0.0, math.pi / 2)
        check_nonnegative(f"{path}.plunge_amplitude", self.plunge_amplitude)
        check_range(f"{path}.pitch_amplitude", self.pitch_amplitude, 0.0, math.pi / 2)
        check_range(f"{path}.pitch_axis", self.pitch_axis, 0.0, 1.0)

    @property
    def period(self) -> float:
        """T = 1/f, s."""
        return 1.0 / self.frequency


def reduced_frequency(wing: PlainWing, motion: PlainWingMotion) -> float:
    """k = ωc/(2U) = πfc/U."""
    return math.pi * motion.frequency * wing.chord / motion.speed


def plain_wing_strips(wing: PlainWing) -> StripGeometry:
    """The strips of the two halves on the bodies of HARNESS_BODY_INDEX (left half first, root to tip): equal
    widths, quarter-chord points Q at x_L = −c/4, chord along x_L, span outwards, normal z_L."""
    validate(wing, "wing")
    per_side = wing.strips // 2
    width = (0.5 * wing.span - wing.root_offset) / per_side
    distance = (np.arange(per_side) + 0.5) * width  # from the hinge line
    names, slots, p, e_s, theta = [], [], [], [], []
    for slot, (side, s) in enumerate((("left", 1.0), ("right", -1.0))):
        for k, d in enumerate(distance):
            names.append(f"{side}_strip_{k + 1}")
            slots.append(slot)
            p.append([-0.25 * wing.chord, s * d, 0.0])
            e_s.append([0.0, s, 0.0])
            theta.append(math.acos(2.0 * s * (wing.root_offset + d) / wing.span))
    n = len(names)
    return StripGeometry(tuple(names), (HARNESS_BODY_INDEX["left"], HARNESS_BODY_INDEX["right"]), np.array(slots),
                         np.array(p), np.tile([1.0, 0.0, 0.0], (n, 1)), np.array(e_s), np.tile([0.0, 0.0, 1.0], (n, 1)),
                         np.full(n, wing.chord), np.full(n, width), np.array(theta), wing.span)


def _pitch_axis_position(motion: PlainWingMotion, t: float) -> np.ndarray:
    """p_WP(t) = (U t, 0, h(t)), m."""
    return np.array([motion.speed * t, 0.0, motion.plunge_amplitude
                     * math.sin(2.0 * math.pi * motion.frequency * t + motion.plunge_phase)])


def plain_wing_motion(wing: PlainWing, motion: PlainWingMotion) -> Callable[[float], tuple[list, list]]:
    """A `PrescribedBodyMotion` function: the poses and spatial velocities (in W) of [world, left half, right
    half] at time t."""
    validate(motion, "motion")
    omega = 2.0 * math.pi * motion.frequency
    p_AP = np.array([-motion.pitch_axis * wing.chord, 0.0, 0.0])

    def at(t: float) -> tuple[list, list]:
        phase = omega * t
        flap, flap_rate = motion.flap_amplitude * math.sin(phase), omega * motion.flap_amplitude * math.cos(phase)
        pitch = motion.incidence + motion.pitch_amplitude * math.sin(phase + motion.pitch_phase)
        pitch_rate = omega * motion.pitch_amplitude * math.cos(phase + motion.pitch_phase)
        plunge_rate = omega * motion.plunge_amplitude * math.cos(phase + motion.plunge_phase)
        R_WA = RotationMatrix.MakeYRotation(-pitch)
        R = R_WA.matrix()
        w_WA = np.array([0.0, -pitch_rate, 0.0])
        # From P to A's origin, and from A's origin to each hinge line's origin (left, right), in W.
        r = np.stack([-(R @ p_AP), R[:, 1] * wing.root_offset, -R[:, 1] * wing.root_offset])
        w_cross_r = _cross(np.tile(w_WA, (3, 1)), r)
        p_WA = _pitch_axis_position(motion, t) + r[0]
        v_WA = np.array([motion.speed, 0.0, plunge_rate]) + w_cross_r[0]
        poses, velocities = [RigidTransform()], [SpatialVelocity(np.zeros(3), np.zeros(3))]
        for side, s in ((1, 1.0), (2, -1.0)):
            poses.append(RigidTransform(R_WA @ RotationMatrix.MakeXRotation(s * flap), p_WA + r[side]))
            velocities.append(SpatialVelocity(w_WA + R[:, 0] * (s * flap_rate), v_WA + w_cross_r[side]))
        return poses, velocities

    return at


class PlainWingHistory(NamedTuple):
    """The loads on the wing at Σ_Aero's steps."""

    time: np.ndarray
    """(n,) s: the times of the steps (the airflow each step's loads are of)."""
    force_W: np.ndarray
    """(n, 3) the aerodynamic force in W, N: [thrust, side force, lift]."""
    pitch_moment: np.ndarray
    """(n,) the nose-up moment about the pitch axis P (about −y_A), N·m."""
    period: float
    """T, s."""

    def last_cycle(self) -> "PlainWingHistory":
        """The steps of the last whole cycle."""
        keep = self.time > self.time[-1] - self.period + 1e-12
        return PlainWingHistory(self.time[keep], self.force_W[keep], self.pitch_moment[keep], self.period)


def periodic_start(aero: IndicialAero, motion_at: Callable, period: float, samples: int = 200) -> np.ndarray:
    """ξ at t = 0 of the lag states' periodic response to the prescribed motion (aero.periodic_lag_response
    on the state-space form sampled at `samples` instants of a period)."""
    context = aero.CreateDefaultContext()
    A, forcing = [], []
    for t in period * np.arange(samples) / samples:
        poses, velocities = motion_at(t)
        aero.get_body_poses_input_port().FixValue(context, poses)
        aero.get_body_spatial_velocities_input_port().FixValue(context, velocities)
        ss = aero.state_space(context)
        A.append(ss.A)
        forcing.append(ss.B @ ss.y1)
    return periodic_lag_response(np.array(A), np.array(forcing), period / samples)[0]


def fly_plain_wing(wing: PlainWing, motion: PlainWingMotion, config: AeroConfig | None = None, cycles: int = 2,
                   steps_per_cycle: int = 2000) -> PlainWingHistory:
    """Flies `cycles` periods of the motion with Σ_Aero stepped `steps_per_cycle` times a period, its lag
    states starting at their periodic response (`periodic_start`), and returns the loads at every step.

    At each step (at t_k = (k + ½)h, h = T/steps_per_cycle, as beside a plant) Σ_Aero steps its states at the
    airflow of t_k and computes the forces it then holds; the history is those forces, at t_k.
    """
    config = config if config is not None else AeroConfig()
    motion_at = plain_wing_motion(wing, motion)
    h = motion.period / steps_per_cycle
    builder = DiagramBuilder()
    source = builder.AddSystem(PrescribedBodyMotion(motion_at))
    aero = builder.AddSystem(IndicialAero(plain_wing_strips(wing), config, name="plain_wing_aero", time_step=h))
    builder.Connect(source.get_body_poses_output_port(), aero.get_body_poses_input_port())
    builder.Connect(source.get_body_spatial_velocities_output_port(), aero.get_body_spatial_velocities_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    aero_context = aero.GetMyMutableContextFromRoot(context)
    aero.set_lag_state(aero_context, periodic_start(aero, motion_at, motion.period))
    forces_port = aero.get_spatial_forces_output_port()
    steps, wrenches = [], []  # per step of Σ_Aero: its index and the bodies' held [τ; f] in W (K, 6)

    def record(root_context):
        # Drake applies an update at the start of the simulator's step from its time, so the monitor, at the
        # end of each step, sees the forces of the last update before it: that of step j, at (j + ½)h.
        j = math.ceil(root_context.get_time() / h - 0.5 - 1e-9) - 1
        if j >= 0 and (not steps or steps[-1] < j):
            steps.append(j)
            wrenches.append([force.F_Bq_W.get_coeffs() for force in forces_port.Eval(aero_context)])
        return EventStatus.Succeeded()

    simulator.set_monitor(record)
    simulator.AdvanceTo(cycles * motion.period)
    times, wrenches = (np.array(steps) + 0.5) * h, np.array(wrenches)  # (n,), (n, K, 6)
    bodies = [int(force.body_index) for force in forces_port.Eval(aero_context)]
    arms = np.array([[poses[b].translation() for b in bodies] - _pitch_axis_position(motion, t)
                     for t in times for poses in (motion_at(t)[0],)])  # (n, K, 3), from P
    moments = wrenches[:, :, :3] + _cross(arms.reshape(-1, 3), wrenches[:, :, 3:].reshape(-1, 3)).reshape(arms.shape)
    return PlainWingHistory(times, wrenches[:, :, 3:].sum(axis=1), -moments[:, :, 1].sum(axis=1), motion.period)
