"""The wing planform: the one source of the aerodynamic strips and of the membranes drawn in the model.

Each armwing has two membrane segments, the proximal one on the humerus and the distal one on the radius.
A segment's planform is given in the segment's own frame, as the Aerobat group codes it: y spanwise
along the bone from the segment's root (the shoulder P5 for the proximal segment, the elbow P6 for the
distal one), x chordwise forward of the bone line; at each station y the membrane spans from its rear
edge x_rear to its front edge x_front (linear in between; a station with x_front = x_rear closes the
segment to a point, as at the wing tip).

The strips follow the group's rule: a segment is cut into `strips` spanwise cells of equal width; at
each cell's centre the chord is c = x_front − x_rear and the force point (the quarter chord from the
front edge) lies at

    dc_x = (x_front + x_rear)/2 + (x_front − x_rear)/4 = x_front − c/4

forward of the bone line (negative: behind it). Its body x is the wing plane's x plus dc_x.

`layout` chooses between the group's two planforms [S]: "forward" is the segment table as given (their
4.75 Hz models: dc_x = 25…99 mm, every force point ahead of the bone line); "reversed" mirrors each
segment fore–aft about its bone line (x_front ← −x_rear, x_rear ← −x_front), which is what their 10 Hz
model, the paper's, uses: root strips 58–62 mm ahead of the bone line, the tip strip 88 mm behind it (the
bat-like layout, bones near the leading edge of the outer wing).

Lengths in metres. Spanwise positions from the body's centre line add the body radius (25 mm) and, for
the distal segment, the proximal span.
"""

import dataclasses
import math
from typing import NamedTuple

import numpy as np

from aerobat_drake.config import ConfigError, check_choice, check_positive, validate

_MM = 1e-3

LAYOUTS = ("forward", "reversed")
"""Choices of `WingPlanform.layout` (module docstring)."""


@dataclasses.dataclass
class SegmentPlanform:
    """One membrane segment in its own frame (module docstring), m."""

    stations: list[float]
    """Spanwise stations y from the segment's root, increasing, first 0, m."""
    front: list[float]
    """x_front at each station, forward of the bone line, m (the forward layout's values)."""
    rear: list[float]
    """x_rear at each station, m (the forward layout's values)."""
    strips: int
    """Number of equal-width strips the segment is cut into."""

    def validate(self, path: str) -> None:
        n = len(self.stations)
        if n < 2:
            raise ConfigError(f"{path}.stations = {self.stations!r} is invalid: needs at least two stations")
        for name in ("front", "rear"):
            if len(getattr(self, name)) != n:
                raise ConfigError(f"{path}.{name} = {getattr(self, name)!r} is invalid: needs one value per "
                                  f"station ({n})")
        if self.stations[0] != 0.0 or not all(b > a for a, b in zip(self.stations, self.stations[1:])):
            raise ConfigError(f"{path}.stations = {self.stations!r} is invalid: must start at 0 and increase")
        for i, (f, r) in enumerate(zip(self.front, self.rear)):
            if f < r:
                raise ConfigError(f"{path}.front[{i}] = {f!r} is invalid: lies behind rear[{i}] = {r!r}")
        check_positive(f"{path}.strips", self.strips)

    @property
    def span(self) -> float:
        """Spanwise length of the segment, m."""
        return self.stations[-1]


class StripTable(NamedTuple):
    """The strips of the left wing derived from the planform (arrays over the strips, root to tip), m."""

    bone: tuple[str, ...]
    """"humerus" (proximal segment) or "radius" (distal segment)."""
    spanwise_position: np.ndarray
    """Strip centre from the body's centre line, m (sets the Glauert angle arccos(2y/b))."""
    distance_along_bone: np.ndarray
    """Strip centre from its segment's root (shoulder or elbow) along the bone, m."""
    chord: np.ndarray
    """c = x_front − x_rear, m."""
    force_point_forward: np.ndarray
    """dc_x = x_front − c/4, the force point forward of the bone line, m."""
    width: np.ndarray
    """Spanwise width of the strip, m."""


@dataclasses.dataclass
class WingPlanform:
    """The left wing's planform (the right wing is its mirror image); defaults: the group's segments [S]."""

    layout: str = "reversed"
    """"forward" or "reversed" (module docstring); default: the group's 10 Hz model, the paper's."""
    body_radius: float = 25.0 * _MM
    """Spanwise position of the proximal segment's root (the shoulder) from the centre line, m."""
    proximal: SegmentPlanform = dataclasses.field(default_factory=lambda: SegmentPlanform(
        stations=[0.0, 50.0 * _MM], front=[63.5 * _MM, 76.5 * _MM], rear=[-95.6 * _MM, -111.0 * _MM], strips=2))
    """The membrane on the humerus, root at the shoulder."""
    distal: SegmentPlanform = dataclasses.field(default_factory=lambda: SegmentPlanform(
        stations=[0.0, 8.5 * _MM, 84.0 * _MM, 132.0 * _MM], front=[76.5 * _MM, 80.7 * _MM, 118.0 * _MM, 101.0 * _MM],
        rear=[-111.0 * _MM, -115.0 * _MM, 17.05 * _MM, 101.0 * _MM], strips=6))
    """The membrane on the radius, root at the elbow."""

    def validate(self, path: str) -> None:
        check_choice(f"{path}.layout", self.layout, LAYOUTS)
        check_positive(f"{path}.body_radius", self.body_radius)

    @property
    def span(self) -> float:
        """Tip-to-tip span b of the extended wings, m."""
        return 2.0 * (self.body_radius + self.proximal.span + self.distal.span)

    def segments(self) -> dict[str, tuple[SegmentPlanform, float]]:
        """{bone: (segment, spanwise position of its root from the centre line)}, root to tip."""
        return {"humerus": (self.proximal, self.body_radius),
                "radius": (self.distal, self.body_radius + self.proximal.span)}

    def edges(self, segment: SegmentPlanform) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(stations, x_front, x_rear) of `segment` in this layout, m."""
        front, rear = np.asarray(segment.front, dtype=float), np.asarray(segment.rear, dtype=float)
        if self.layout == "reversed":
            front, rear = -rear, -front
        return np.asarray(segment.stations, dtype=float), front, rear

    def strips(self) -> StripTable:
        """The strips by the group's rule (module docstring)."""
        validate(self, "planform")
        rows = []
        for bone, (segment, root) in self.segments().items():
            stations, front, rear = self.edges(segment)
            width = segment.span / segment.strips
            along = (np.arange(segment.strips) + 0.5) * width
            x_front, x_rear = np.interp(along, stations, front), np.interp(along, stations, rear)
            chord = x_front - x_rear
            if np.any(chord <= 0):
                raise ConfigError(f"planform.{'proximal' if bone == 'humerus' else 'distal'} has a strip of zero "
                                  "chord: a strip centre falls on a closed station")
            rows.append(([bone] * segment.strips, root + along, along, chord, x_front - 0.25 * chord,
                         np.full(segment.strips, width)))
        bone, y, along, chord, forward, width = (sum((r[0] for r in rows), []),
                                                 *(np.concatenate([r[k] for r in rows]) for k in range(1, 6)))
        return StripTable(tuple(bone), y, along, chord, forward, width)

    def outline(self, segment: SegmentPlanform) -> list[tuple[float, float]]:
        """The segment's membrane polygon as (x forward of the bone line, y along the bone) vertices, m: the
        front edge root to tip, then the rear edge back (a closed station is one vertex)."""
        stations, front, rear = self.edges(segment)
        polygon = [(float(f), float(y)) for y, f in zip(stations, front)]
        for y, f, r in zip(stations[::-1], front[::-1], rear[::-1]):
            if not math.isclose(f, r, abs_tol=1e-12):
                polygon.append((float(r), float(y)))
        return polygon
