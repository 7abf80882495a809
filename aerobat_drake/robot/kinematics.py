"""Closed-chain kinematics of one Aerobat armwing (the "computational structure").

Each armwing is a planar mechanism in the body's frontal plane. Planar coordinates (u, v) of the left
wing are body (y, z); the right wing is its mirror image (y -> -y). All joints rotate about body x.
Angles are absolute link angles in the (u, v) plane, in radians; lengths are in metres.

Unknowns, for a given crank angle θ1 and regulator lengths (L3b, L5a, L5b), are the absolute angles
x = (θ2, θ3, θ5, θ6, θ8, θ9) of the coupler, link 4, humerus (shoulder), radius (elbow), link 5 and
link 6. The three loop closures A, B, C (joints J4, J8, J10) give six scalar equations:

    P2  = P1 + R(θ1)[L1, 0]
    A:  P2 + R(θ2)[L2a, 0]                  = P5 + R(θ5 − α3)[−L3b, L3c]
    B:  P2 + R(θ2)[L2b, L2c] + R(θ3)[L4, 0] = P8 + R(θ8)[−L5a, L5b]
    P6  = P5 + R(θ5)[L3a + L3c·sin α3, L3c·cos α3]
    C:  P8 + R(θ8)[L5c, L5d] + R(θ9)[L6, 0] = P6 + R(θ6)[L7b, L7c]

The mechanism has two assembly branches per loop. The solver picks the branch deterministically: it
starts from the reference branch at θ1 = −90° with nominal regulator lengths and continues it by Newton
steps along a straight path in (θ1, L3b, L5a, L5b) to the requested point, so the same input always gives
the same branch, the one the real linkage is built in.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numpy as np

_MM = 1e-3


@dataclasses.dataclass(frozen=True)
class ArmwingGeometry:
    """Link lengths and ground pivots of one armwing, in metres and radians (the reference's CAD values).

    Ground pivots are planar (u, v) coordinates in the wing's plane, relative to the body's centre line
    (u outward along the span, v up).
    """

    p1: tuple[float, float] = (-10.0 * _MM, -9.8 * _MM)
    """Crank pivot P1."""
    p5: tuple[float, float] = (22.0 * _MM * math.cos(math.radians(20.0)), 22.0 * _MM * math.sin(math.radians(20.0)))
    """Shoulder pivot P5."""
    p8: tuple[float, float] = (22.0 * _MM * math.sin(math.radians(25.0)), 22.0 * _MM * math.cos(math.radians(25.0)))
    """Link-5 (lever) pivot P8."""
    l1: float = 7.5 * _MM
    l2a: float = 35.0 * _MM
    l2b: float = 5.0 * _MM * math.cos(math.radians(35.0))
    l2c: float = 5.0 * _MM * math.sin(math.radians(35.0))
    l3a: float = 50.0 * _MM
    l3c: float = 6.0 * _MM
    alpha3: float = math.radians(-15.0)
    """Bend of the humerus between its long arm and its short lever."""
    l4: float = 36.0 * _MM
    l5c: float = 78.78 * _MM
    l5d: float = -3.89 * _MM
    l6: float = 36.0 * _MM
    l7b: float = 35.0 * _MM
    l7c: float = 15.0 * _MM

    @property
    def elbow_offset(self) -> np.ndarray:
        """P6 − P5 in the humerus's planar frame (rotated by θ5), metres."""
        return np.array([self.l3a + self.l3c * math.sin(self.alpha3), self.l3c * math.cos(self.alpha3)])


@dataclasses.dataclass(frozen=True)
class RegulatorStroke:
    """Stroke range and nominal value of one regulator length, metres."""

    name: str
    minimum: float
    maximum: float
    nominal: float


REGULATOR_STROKES = (
    RegulatorStroke("l3b", 5.877e-3, 20.13e-3, 6.71e-3),
    RegulatorStroke("l5a", 9.792e-3, 18.428e-3, 11.18e-3),
    RegulatorStroke("l5b", 8.759e-3, 11.655e-3, 10.0e-3),
)
"""The three regulators of one wing, in the order (L3b, L5a, L5b) used everywhere in this package."""

NOMINAL_REGULATOR_LENGTHS = np.array([s.nominal for s in REGULATOR_STROKES])
"""(L3b, L5a, L5b) nominal, metres."""

REFERENCE_CRANK_ANGLE = math.radians(-90.0)
"""Crank angle at which the reference assembly branch is known, radians."""

REFERENCE_BRANCH = np.radians([51.06, 83.04, 11.35, -16.08, 28.38, -47.41])
"""(θ2, θ3, θ5, θ6, θ8, θ9) at θ1 = −90° and nominal lengths, radians (the reference's check values)."""

_STROKE_TOLERANCE = 1e-12  # metres; absorbs round-off of lengths written in millimetres
_NEWTON_TOL = 1e-13  # residual norm, metres
_NEWTON_MAX_ITERATIONS = 30
_CONTINUATION_STEP = math.radians(5.0)  # largest crank-angle increment of one continuation step
_CONTINUATION_STROKE_FRACTION = 0.05  # largest regulator change of one step, as a fraction of its stroke


class ArmwingPose(NamedTuple):
    """A solved armwing configuration. Angles in radians, absolute in the wing's plane unless named."""

    crank: float
    """θ1, crank angle."""
    coupler: float
    """θ2."""
    link4: float
    """θ3."""
    humerus: float
    """θ5, absolute humerus angle, the same as `shoulder`."""
    radius: float
    """θ6, absolute radius angle."""
    link5: float
    """θ8."""
    link6: float
    """θ9."""
    regulator_lengths: np.ndarray
    """(L3b, L5a, L5b), metres."""

    @property
    def shoulder(self) -> float:
        """Shoulder angle θ5, radians."""
        return self.humerus

    @property
    def elbow(self) -> float:
        """Elbow angle θ6 − θ5 (radius relative to humerus), radians."""
        return self.radius - self.humerus

    @property
    def unknowns(self) -> np.ndarray:
        """(θ2, θ3, θ5, θ6, θ8, θ9), radians."""
        return np.array([self.coupler, self.link4, self.humerus, self.radius, self.link5, self.link6])


def _rot(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


def _drot(angle: float) -> np.ndarray:
    """d R(angle) / d angle."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[-s, -c], [c, -s]])


def check_regulator_lengths(lengths) -> np.ndarray:
    """Returns (L3b, L5a, L5b) as an array, raising ValueError naming any length outside its stroke."""
    lengths = np.asarray(lengths, dtype=float)
    if lengths.shape != (3,):
        raise ValueError(f"regulator lengths must be (l3b, l5a, l5b), got shape {lengths.shape}")
    for value, stroke in zip(lengths, REGULATOR_STROKES):
        if not (stroke.minimum - _STROKE_TOLERANCE <= value <= stroke.maximum + _STROKE_TOLERANCE):
            raise ValueError(
                f"regulator length {stroke.name} = {value * 1e3:.4f} mm is outside its stroke "
                f"[{stroke.minimum * 1e3:.3f}, {stroke.maximum * 1e3:.3f}] mm"
            )
    return lengths


def loop_residual(x, crank_angle, lengths, geometry: ArmwingGeometry = ArmwingGeometry()) -> np.ndarray:
    """The six loop-closure residuals (A, B, C; u and v of each), metres."""
    t2, t3, t5, t6, t8, t9 = x
    l3b, l5a, l5b = lengths
    g = geometry
    p1, p5, p8 = np.asarray(g.p1), np.asarray(g.p5), np.asarray(g.p8)
    p2 = p1 + _rot(crank_angle) @ [g.l1, 0.0]
    p6 = p5 + _rot(t5) @ g.elbow_offset
    loop_a = p2 + _rot(t2) @ [g.l2a, 0.0] - (p5 + _rot(t5 - g.alpha3) @ [-l3b, g.l3c])
    loop_b = p2 + _rot(t2) @ [g.l2b, g.l2c] + _rot(t3) @ [g.l4, 0.0] - (p8 + _rot(t8) @ [-l5a, l5b])
    loop_c = p8 + _rot(t8) @ [g.l5c, g.l5d] + _rot(t9) @ [g.l6, 0.0] - (p6 + _rot(t6) @ [g.l7b, g.l7c])
    return np.concatenate([loop_a, loop_b, loop_c])


def loop_jacobians(x, crank_angle, lengths, geometry: ArmwingGeometry = ArmwingGeometry()):
    """Partial derivatives of `loop_residual`.

    Returns (J_x, J_crank, J_lengths): 6×6 with respect to (θ2, θ3, θ5, θ6, θ8, θ9), 6 with respect to
    θ1, and 6×3 with respect to (L3b, L5a, L5b).
    """
    t2, t3, t5, t6, t8, t9 = x
    l3b, l5a, l5b = lengths
    g = geometry
    jx = np.zeros((6, 6))
    jx[0:2, 0] = _drot(t2) @ [g.l2a, 0.0]
    jx[0:2, 2] = -_drot(t5 - g.alpha3) @ [-l3b, g.l3c]
    jx[2:4, 0] = _drot(t2) @ [g.l2b, g.l2c]
    jx[2:4, 1] = _drot(t3) @ [g.l4, 0.0]
    jx[2:4, 4] = -_drot(t8) @ [-l5a, l5b]
    jx[4:6, 2] = -_drot(t5) @ g.elbow_offset
    jx[4:6, 3] = -_drot(t6) @ [g.l7b, g.l7c]
    jx[4:6, 4] = _drot(t8) @ [g.l5c, g.l5d]
    jx[4:6, 5] = _drot(t9) @ [g.l6, 0.0]
    dp2 = _drot(crank_angle) @ [g.l1, 0.0]
    j_crank = np.concatenate([dp2, dp2, np.zeros(2)])
    j_lengths = np.zeros((6, 3))
    j_lengths[0:2, 0] = _rot(t5 - g.alpha3) @ [1.0, 0.0]
    j_lengths[2:4, 1] = _rot(t8) @ [1.0, 0.0]
    j_lengths[2:4, 2] = -_rot(t8) @ [0.0, 1.0]
    return jx, j_crank, j_lengths


def _newton(x, crank_angle, lengths, geometry) -> np.ndarray | None:
    for _ in range(_NEWTON_MAX_ITERATIONS):
        r = loop_residual(x, crank_angle, lengths, geometry)
        if np.linalg.norm(r) < _NEWTON_TOL:
            return x
        jx, _, _ = loop_jacobians(x, crank_angle, lengths, geometry)
        if np.linalg.cond(jx) > 1e10:
            return None
        x = x - np.linalg.solve(jx, r)
    return x if np.linalg.norm(loop_residual(x, crank_angle, lengths, geometry)) < 1e-10 else None


def _continue(x, start, end, geometry) -> np.ndarray:
    """Newton continuation of x from start = (θ1, L) to end = (θ1, L) along a straight path."""
    start_crank, start_lengths = start
    end_crank, end_lengths = end
    stroke_fraction = np.max(np.abs(end_lengths - start_lengths) / [s.maximum - s.minimum for s in REGULATOR_STROKES])
    steps = max(1, math.ceil(abs(end_crank - start_crank) / _CONTINUATION_STEP),
                math.ceil(stroke_fraction / _CONTINUATION_STROKE_FRACTION))
    for k in range(1, steps + 1):
        s = k / steps
        crank = start_crank + s * (end_crank - start_crank)
        lengths = start_lengths + s * (end_lengths - start_lengths)
        solution = _newton(x, crank, lengths, geometry)
        if solution is None:
            raise ValueError(
                f"the armwing linkage cannot assemble at crank angle {math.degrees(crank):.2f} deg with "
                f"regulator lengths (l3b, l5a, l5b) = {np.round(lengths * 1e3, 4).tolist()} mm"
            )
        x = solution
    return x


def solve_armwing(crank_angle: float, l3b: float, l5a: float, l5b: float,
                  geometry: ArmwingGeometry = ArmwingGeometry(), previous: ArmwingPose | None = None) -> ArmwingPose:
    """Solves the six loop-closure equations of one armwing.

    Args:
        crank_angle: θ1, radians (any value; the mechanism is 2π-periodic in it).
        l3b: regulator length, metres, inside its stroke.
        l5a: likewise.
        l5b: likewise.
        geometry: link lengths and pivots.
        previous: a nearby solution to continue from (for sweeps); by default the reference branch.

    Returns:
        The configuration on the reference assembly branch, with `shoulder` (θ5) and `elbow` (θ6 − θ5).

    Raises:
        ValueError: a length outside its stroke, or a linkage that cannot assemble.
    """
    lengths = check_regulator_lengths([l3b, l5a, l5b])
    if previous is None:
        # Continue from the reference branch, wrapping the crank angle to within half a turn of it.
        reference_crank = REFERENCE_CRANK_ANGLE + 2 * math.pi * round((crank_angle - REFERENCE_CRANK_ANGLE) / (2 * math.pi))
        x = _continue(REFERENCE_BRANCH.copy(), (REFERENCE_CRANK_ANGLE, NOMINAL_REGULATOR_LENGTHS),
                      (REFERENCE_CRANK_ANGLE, lengths), geometry)
        x = _continue(x, (reference_crank, lengths), (crank_angle, lengths), geometry)
    else:
        x = _continue(previous.unknowns, (previous.crank, previous.regulator_lengths), (crank_angle, lengths), geometry)
    return ArmwingPose(crank_angle, *x, lengths)


def armwing_rates(pose: ArmwingPose, crank_rate: float, length_rates=(0.0, 0.0, 0.0),
                  geometry: ArmwingGeometry = ArmwingGeometry()) -> np.ndarray:
    """Time derivatives of (θ2, θ3, θ5, θ6, θ8, θ9), rad/s, from θ̇1 (rad/s) and length rates (m/s)."""
    jx, j_crank, j_lengths = loop_jacobians(pose.unknowns, pose.crank, pose.regulator_lengths, geometry)
    return -np.linalg.solve(jx, j_crank * crank_rate + j_lengths @ np.asarray(length_rates, dtype=float))


def sweep_crank_cycle(lengths=NOMINAL_REGULATOR_LENGTHS, samples: int = 361, start: float = REFERENCE_CRANK_ANGLE,
                      geometry: ArmwingGeometry = ArmwingGeometry()) -> list[ArmwingPose]:
    """Poses over one crank turn [start, start + 2π), continued sample to sample."""
    lengths = check_regulator_lengths(lengths)
    angles = start + 2 * math.pi * np.arange(samples) / samples
    poses = [solve_armwing(angles[0], *lengths, geometry=geometry)]
    for angle in angles[1:]:
        poses.append(solve_armwing(angle, *lengths, geometry=geometry, previous=poses[-1]))
    return poses
