"""Paths the robot follows, as typed scenario data, and their geometry.

A path is a chain of legs of constant curvature in the horizontal plane of W (straight legs and turns of
a given radius) with an altitude (z of W) along its arc length. A scenario chooses one by its YAML tag
(`path: !Circle {...}`, Drake's variant syntax; none by default):

    Circle       a straight lead-in, then laps of a circle tangent to it (one full lap by default)
    FigureEight  a lead-in to the crossing, then two loops of one radius turning opposite ways, joined by
                 two straight legs that cross between them
    Waypoints    straight legs between waypoints [x, y, z], each corner rounded by a turn of `turn_radius`
                 tangent to both legs; the altitude changes linearly along the path from waypoint to waypoint

Each compiles (`geometry()`) into a `PathGeometry`: its legs in order from arc length s = 0; the position,
course (the tangent's direction, rad, from x_W towards y_W), signed curvature (1/m, positive turning left,
i.e. counterclockwise seen from above) and altitude at an arc length; the closest point to a position within
a window of arc length (which keeps the progress along a path that crosses itself, or laps, on the branch
being flown) and the signed cross-track error (positive left of the path). Beyond its ends a path continues
straight along its end courses, so every position has a closest point.

Each path carries the settings of the guidance that follows it (law.py's `GuidanceConfig`), and its
validation checks every turn against them: a turn of radius R needs a bank tan φ = V²/(g R) at speed V
(the coordinated turn), so with the guidance's bank limit φ_max at the trimmed speed no turn may be
tighter than V²/(g tan φ_max); the error names the leg and that radius.
"""

import dataclasses
import math
import typing

import numpy as np

from aerobat_drake.config import ConfigError, check_choice, check_length, check_nonnegative, check_positive, check_range
from aerobat_drake.control.guidance.law import GuidanceConfig

PROGRESS_WINDOW = (-0.5, 1.0)
"""The arc lengths `follow` searches about the last progress, m: far less than the distance between two
passes of a path over the same place (a lap, a figure-eight's crossing), and more than a body moves
between two samples."""
TURNS = ("right", "left")
"""The sense of a turn: "right" is clockwise seen from above (a positive bank, docs/model.md's Conventions)."""


@dataclasses.dataclass(frozen=True)
class Leg:
    """One leg of constant curvature: from `start` (x, y in W, m) at `course` (rad), `length` m long, with
    `curvature` (1/m, positive turning left; 0: straight), beginning at the path's arc length `s0` (m)."""

    name: str
    """What the leg is, for messages (e.g. "the turn at waypoints[1]")."""
    start: typing.Tuple[float, float]
    course: float
    curvature: float
    length: float
    s0: float

    def point(self, u):
        """(…, 2) positions at the leg's own arc lengths `u` (m; beyond its ends the same circle or line)."""
        u = np.asarray(u, dtype=float)
        x0, y0 = self.start
        if self.curvature == 0.0:
            return np.stack([x0 + u * math.cos(self.course), y0 + u * math.sin(self.course)], axis=-1)
        k, chi = self.curvature, self.course + self.curvature * u
        return np.stack([x0 + (np.sin(chi) - math.sin(self.course)) / k,
                         y0 - (np.cos(chi) - math.cos(self.course)) / k], axis=-1)

    def candidates(self, q: np.ndarray, low: float, high: float) -> list[float]:
        """The leg's own arc lengths in [low, high] ⊆ [0, length] where the distance to `q` (x, y) may be
        least: the foot of the perpendicular (a line) or every lap's point on the ray from the centre
        through q (an arc), clipped into the range, and the range's ends."""
        if self.curvature == 0.0:
            direction = np.array([math.cos(self.course), math.sin(self.course)])
            return [float(np.clip(np.dot(q - np.asarray(self.start), direction), low, high))]
        k = self.curvature
        centre = np.asarray(self.start) + np.array([-math.sin(self.course), math.cos(self.course)]) / k
        start_angle = math.atan2(self.start[1] - centre[1], self.start[0] - centre[0])
        angle = math.atan2(q[1] - centre[1], q[0] - centre[0])
        first = ((angle - start_angle) * math.copysign(1.0, k)) % (2 * math.pi) / abs(k)
        lap = 2 * math.pi / abs(k)
        laps = np.arange(first, high + lap, lap)
        return [low, high] + [float(u) for u in np.clip(laps, low, high)]


class PathGeometry:
    """A chain of legs (module docstring): positions, courses, curvatures and altitudes along the arc length
    s (m; s < 0 and s > length continue straight along the end courses), and closest points.

    Args:
        legs: in order, each starting where the last ends, at its course.
        altitude_knots: (s_k, z_k) pairs (m), s increasing: the altitude is linear between them and held
            beyond the first and the last.
    """

    def __init__(self, legs: typing.Sequence[Leg], altitude_knots: typing.Sequence[tuple[float, float]]):
        if not legs:
            raise ValueError("a path needs at least one leg")
        self.legs = tuple(legs)
        self.length = legs[-1].s0 + legs[-1].length
        knots = np.asarray(altitude_knots, dtype=float)
        self._knot_s, self._knot_z = knots[:, 0], knots[:, 1]
        first, last = legs[0], legs[-1]
        # The straight continuations before the start (its own arc length s ≤ 0) and after the end.
        self._before = Leg("before the start", first.start, first.course, 0.0, math.inf, 0.0)
        end = last.point(last.length)
        self._after = Leg("after the end", (float(end[0]), float(end[1])), last.course + last.curvature * last.length,
                          0.0, math.inf, self.length)
        self._ranges = ((self._before, -math.inf, 0.0), *((leg, leg.s0, leg.s0 + leg.length) for leg in self.legs),
                        (self._after, self.length, math.inf))

    def _leg(self, s: float) -> typing.Tuple[Leg, float]:
        """The leg at arc length s and s on it."""
        if s < 0.0:
            return self._before, s
        for leg in self.legs:
            if s <= leg.s0 + leg.length:
                return leg, s - leg.s0
        return self._after, s - self.length

    def point(self, s: float) -> np.ndarray:
        """(x, y) in W at arc length s, m."""
        leg, u = self._leg(s)
        return leg.point(u)

    def course(self, s: float) -> float:
        """The tangent's direction at s, rad from x_W towards y_W (not wrapped: it grows through the laps)."""
        leg, u = self._leg(s)
        return leg.course + leg.curvature * u

    def curvature(self, s: float) -> float:
        """Signed curvature at s, 1/m (positive turning left; 0 beyond the ends)."""
        return self._leg(s)[0].curvature

    def altitude(self, s):
        """z of W at s (m), linear between the altitude knots."""
        return np.interp(s, self._knot_s, self._knot_z)

    def closest(self, p, low: float = -math.inf, high: float = math.inf) -> tuple[float, float]:
        """(s, e): the arc length s in [low, high] of the point of the path closest to the horizontal position
        p (x, y, m; a longer vector's z is ignored), and the signed cross-track error e (m, positive when p
        lies left of the path's direction there). Of equally close points (laps of a circle), the first."""
        q = np.asarray(p, dtype=float)[:2]
        best_s, best_distance = None, math.inf
        for leg, start, end in self._ranges:
            lo, hi = max(low, start), min(high, end)
            if lo > hi:
                continue
            for u in leg.candidates(q, lo - leg.s0, hi - leg.s0):
                distance = float(np.linalg.norm(q - leg.point(u)))
                if distance < best_distance - 1e-12:
                    best_s, best_distance = leg.s0 + u, distance
        offset = q - self.point(best_s)
        chi = self.course(best_s)
        return best_s, float(math.cos(chi) * offset[1] - math.sin(chi) * offset[0])

    def follow(self, p, progress: float) -> tuple[float, float]:
        """`closest` within PROGRESS_WINDOW of the last `progress` s (m): the closest point of the branch
        being flown."""
        return self.closest(p, progress + PROGRESS_WINDOW[0], progress + PROGRESS_WINDOW[1])

    def track(self, positions) -> tuple[np.ndarray, np.ndarray]:
        """(s, e) per row of `positions` (K, 2 or 3; m), a flight's samples in order: the first the closest
        point of the whole path (the first of equally close ones), each next one `follow`ed from the last."""
        positions = np.asarray(positions, dtype=float)
        s, e = np.empty(len(positions)), np.empty(len(positions))
        s[0], e[0] = self.closest(positions[0])
        for k in range(1, len(positions)):
            s[k], e[k] = self.follow(positions[k], s[k - 1])
        return s, e

    def sample(self, spacing: float = 0.05) -> np.ndarray:
        """(K, 3) points [x, y, z] along the path every `spacing` m or closer, both ends included."""
        s = np.linspace(0.0, self.length, max(2, int(math.ceil(self.length / spacing)) + 1))
        return np.array([[*self.point(si), self.altitude(si)] for si in s])

    def check_turns(self, field: str, value, min_radius: float, why: str) -> None:
        """Raises ConfigError naming `field` (= `value`) and the first leg that turns tighter than
        `min_radius` (m), with `why` (the formula that sets it)."""
        for index, leg in enumerate(self.legs):
            if leg.curvature != 0.0 and 1.0 / abs(leg.curvature) < min_radius * (1 - 1e-12):
                raise ConfigError(f"{field} = {value!r} is invalid: leg {index} ({leg.name}) turns at a radius of "
                                  f"{1.0 / abs(leg.curvature):.3g} m and needs at least {min_radius:.3g} m ({why})")


class _Chain:
    """Builds a PathGeometry's legs one after the other from a start pose."""

    def __init__(self, start, course: float):
        self.legs: list[Leg] = []
        self._start, self._course, self._s = (float(start[0]), float(start[1])), float(course), 0.0

    def add(self, name: str, length: float, curvature: float = 0.0) -> None:
        """Appends a leg `length` m long of `curvature` (1/m) where the last one ends; none if length is 0."""
        if length <= 0.0:
            return
        leg = Leg(name, self._start, self._course, float(curvature), float(length), self._s)
        self.legs.append(leg)
        end = leg.point(length)
        self._start, self._course, self._s = (float(end[0]), float(end[1])), self._course + curvature * length, \
            self._s + length

    @property
    def s(self) -> float:
        """The arc length so far, m."""
        return self._s


def _sign(turn: str) -> float:
    """+1 for a left turn (curvature positive), −1 for a right one."""
    return 1.0 if turn == "left" else -1.0


def _loop_altitude(altitude: float, climb: float, lead_in: float, length: float) -> list[tuple[float, float]]:
    """Altitude knots of a lead-in at `altitude` then loops climbing `climb` (m) evenly to the end."""
    return [(0.0, altitude), (lead_in, altitude), (length, altitude + climb)] if lead_in > 0 else \
        [(0.0, altitude), (length, altitude + climb)]


@dataclasses.dataclass
class _Loops:
    """The fields a Circle and a FigureEight share (SI units, radians, W's x, y)."""

    radius: float = 3.0
    """The turns' radius, m."""
    start: list[float] = dataclasses.field(default_factory=lambda: [0.0, 0.0])
    """Where the lead-in starts, [x, y] in W, m."""
    course: float = 0.0
    """The lead-in's course, rad from x_W towards y_W (0: along x_W, the trimmed start's heading)."""
    lead_in: float = 2.0
    """The straight leg flown before the first turn, m (≥ 0)."""
    laps: int = 1
    """Times round the loops."""
    altitude: float = 0.0
    """z of W at the start, m."""
    climb: float = 0.0
    """Altitude gained (m; negative: lost) evenly over the laps, after the lead-in."""
    guidance: GuidanceConfig = dataclasses.field(default_factory=GuidanceConfig)
    """How the path is followed (law.py)."""

    def _validate_loops(self, path: str) -> None:
        check_positive(f"{path}.radius", self.radius)
        check_length(f"{path}.start", self.start, 2)
        check_range(f"{path}.course", self.course, -2 * math.pi, 2 * math.pi)
        check_nonnegative(f"{path}.lead_in", self.lead_in)
        if isinstance(self.laps, bool) or not isinstance(self.laps, int) or not 1 <= self.laps <= 100:
            raise ConfigError(f"{path}.laps = {self.laps!r} is invalid: must be an integer in [1, 100]")
        check_range(f"{path}.altitude", self.altitude, -1e4, 1e4)
        check_range(f"{path}.climb", self.climb, -1e4, 1e4)

    def _check_radius(self, path: str) -> None:
        self.geometry().check_turns(f"{path}.radius", self.radius, self.guidance.min_turn_radius(),
                                    self.guidance.min_turn_radius_reason())


@dataclasses.dataclass
class Circle(_Loops):
    """A straight lead-in, then `laps` full laps of a circle of `radius` tangent to it, turning `turn`."""

    turn: str = "right"
    """"right" (clockwise seen from above: a positive bank) or "left"."""

    def validate(self, path: str) -> None:
        self._validate_loops(path)
        check_choice(f"{path}.turn", self.turn, TURNS)
        self._check_radius(path)

    def geometry(self) -> PathGeometry:
        chain = _Chain(self.start, self.course)
        chain.add("the lead-in", self.lead_in)
        chain.add("the circle", self.laps * 2 * math.pi * self.radius, _sign(self.turn) / self.radius)
        return PathGeometry(chain.legs, _loop_altitude(self.altitude, self.climb, self.lead_in, chain.s))


@dataclasses.dataclass
class FigureEight(_Loops):
    """A lead-in to the crossing, then per lap: a straight leg to the first loop, the loop (turning
    `first_turn`), a straight leg back through the crossing to the second loop, the second loop (turning the
    other way), and a straight leg back to the crossing. The loops' centres lie `separation` apart on a line
    through the crossing; each straight leg is an inner tangent of the two circles, at sin α = 2R/separation
    to that line, so each loop turns through π + 2α."""

    separation: float = 9.0
    """Distance between the loops' centres, m (more than twice the radius)."""
    first_turn: str = "right"
    """The first loop's sense: "right" (clockwise seen from above) or "left"."""

    def validate(self, path: str) -> None:
        self._validate_loops(path)
        check_choice(f"{path}.first_turn", self.first_turn, TURNS)
        if not self.separation > 2 * self.radius:
            raise ConfigError(f"{path}.separation = {self.separation!r} is invalid: the loops' centres must lie more "
                              f"than twice the radius apart ({2 * self.radius:g} m) for the legs to cross between them")
        self._check_radius(path)

    def geometry(self) -> PathGeometry:
        half = 0.5 * self.separation
        alpha = math.asin(self.radius / half)
        tangent = math.sqrt(half**2 - self.radius**2)  # from the crossing to either loop
        sweep = math.pi + 2 * alpha
        chain = _Chain(self.start, self.course)
        chain.add("the lead-in", self.lead_in)
        first = _sign(self.first_turn)
        for lap in range(self.laps):
            chain.add(f"lap {lap + 1}: the leg to the first loop", tangent)
            chain.add(f"lap {lap + 1}: the first loop", sweep * self.radius, first / self.radius)
            chain.add(f"lap {lap + 1}: the leg through the crossing", 2 * tangent)
            chain.add(f"lap {lap + 1}: the second loop", sweep * self.radius, -first / self.radius)
            chain.add(f"lap {lap + 1}: the leg back to the crossing", tangent)
        return PathGeometry(chain.legs, _loop_altitude(self.altitude, self.climb, self.lead_in, chain.s))


@dataclasses.dataclass
class Waypoints:
    """Straight legs from waypoint to waypoint; each corner rounded by a turn of `turn_radius` tangent to its
    two legs (starting `turn_radius`·tan(Δχ/2) before the corner, Δχ the change of course there). The
    altitude is linear along the path between the waypoints' altitudes (a corner's at its turn's middle)."""

    waypoints: list[list[float]] = dataclasses.field(default_factory=lambda: [[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
    """[[x, y, z], ...] in W, m: at least two, each horizontally apart from the last."""
    turn_radius: float = 3.0
    """The corners' radius, m."""
    guidance: GuidanceConfig = dataclasses.field(default_factory=GuidanceConfig)
    """How the path is followed (law.py)."""

    def validate(self, path: str) -> None:
        if len(self.waypoints) < 2:
            raise ConfigError(f"{path}.waypoints is invalid: a path needs at least two waypoints")
        for k, point in enumerate(self.waypoints):
            check_length(f"{path}.waypoints[{k}]", point, 3)
        check_positive(f"{path}.turn_radius", self.turn_radius)
        points = np.asarray(self.waypoints, dtype=float)
        legs = np.diff(points[:, :2], axis=0)
        lengths = np.linalg.norm(legs, axis=1)
        for k, length in enumerate(lengths):
            if length < 1e-6:
                raise ConfigError(f"{path}.waypoints[{k + 1}] is invalid: it lies on waypoints[{k}] (seen from above)")
        turns = self._turns()
        for k, turn in enumerate(turns, start=1):
            if abs(turn) > math.pi - 1e-6:
                raise ConfigError(f"{path}.waypoints[{k}] is invalid: the path turns back on itself there")
        cut = self.turn_radius * np.tan(np.abs(np.concatenate([[0.0], turns, [0.0]])) / 2)
        for k, length in enumerate(lengths):
            if cut[k] + cut[k + 1] > length * (1 + 1e-9):
                raise ConfigError(
                    f"{path}.turn_radius = {self.turn_radius!r} is invalid: the straight leg from waypoints[{k}] to "
                    f"waypoints[{k + 1}] ({length:.3g} m) is too short for the turns at its ends, which take "
                    f"{cut[k] + cut[k + 1]:.3g} m of it")
        self.geometry().check_turns(f"{path}.turn_radius", self.turn_radius, self.guidance.min_turn_radius(),
                                    self.guidance.min_turn_radius_reason())

    def _courses(self) -> np.ndarray:
        legs = np.diff(np.asarray(self.waypoints, dtype=float)[:, :2], axis=0)
        return np.arctan2(legs[:, 1], legs[:, 0])

    def _turns(self) -> np.ndarray:
        """The change of course at each inner waypoint, rad in (−π, π] (positive: left)."""
        return (np.diff(self._courses()) + math.pi) % (2 * math.pi) - math.pi

    def geometry(self) -> PathGeometry:
        points = np.asarray(self.waypoints, dtype=float)
        lengths = np.linalg.norm(np.diff(points[:, :2], axis=0), axis=1)
        turns = self._turns()
        cut = self.turn_radius * np.tan(np.abs(np.concatenate([[0.0], turns, [0.0]])) / 2)
        chain = _Chain(points[0, :2], self._courses()[0])
        knots = [(0.0, points[0, 2])]
        for k, length in enumerate(lengths):
            chain.add(f"the straight leg from waypoints[{k}] to waypoints[{k + 1}]", length - cut[k] - cut[k + 1])
            if k + 1 < len(lengths):
                turn = turns[k]
                middle = chain.s + 0.5 * self.turn_radius * abs(turn)
                chain.add(f"the turn at waypoints[{k + 1}]", self.turn_radius * abs(turn),
                          math.copysign(1.0 / self.turn_radius, turn))
                knots.append((middle, points[k + 1, 2]))
        knots.append((chain.s, points[-1, 2]))
        return PathGeometry(chain.legs, knots)


PathChoice = typing.Union[Circle, FigureEight, Waypoints, None]
"""The paths a scenario can follow, by YAML tag (`!Circle`, `!FigureEight`, `!Waypoints`), or none."""
