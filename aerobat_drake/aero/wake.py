"""Horseshoe-vortex wake of the wing strips and its vorticity field (the paper's Fig. 7).

The wake is rebuilt, after a run, from logged time histories: each strip's circulation Γ_i(t_k) (m²/s) and
the world end points of its bound vortex segment. At a frame time t_k the vortex lattice is

- one **bound** segment per strip at t_k, of strength Γ_i(t_k);
- per sample interval (t_j, t_j+1) and per strip boundary ("node") of a wing, a **trailing** segment of
  strength Γ_{i−1} − Γ_i at t_j+1 (−Γ_0 at the root, Γ_{n−1} at the tip of each wing), running downstream
  from the node's position at t_j+1 to its position at t_j;
- per sample t_j+1 and per strip, a **shed** spanwise segment of strength −(Γ_i(t_j+1) − Γ_i(t_j)) at the
  strip's position at t_j, and at the oldest retained line a **starting** segment −Γ_i(t_oldest).

The bound and shed circulations then cancel at every sample (Kelvin), and the segments meet at every node
with zero net circulation (Helmholtz): the lattice is a sum of closed vortex rings, one per strip and
interval, each of strength Γ_i at the interval's newer end.

**This is a prescribed wake.** A vortex line, once shed, moves with the air only: its position at t_k is
its position when shed plus ∫ v_air dt (``air_velocity_W``). There is no self-induced roll-up or
deformation. Logs from a free-flight run in still air have v_air = 0: the wake stays where it was shed in
W while the body flies on, i.e. it is convected with the free stream as seen from the body. Logs in a
frame that moves with the body (a wind tunnel) pass the free stream there.

Sign convention: Γ_i is right-handed about the strip's bound segment directed from its end point 0 to end
point 1 (the vortex vector is Γ_i·(p1 − p0)/|p1 − p0|). By Kutta–Joukowski the force per unit span is
ρ·V∞ × Γ⃗ with V∞ the air velocity relative to the strip; so for flight along +x with lift up the vortex
vector points along −y.

Induced velocity: Biot–Savart for straight segments with a vortex core. With r1 = x − a, r2 = x − b,
r0 = b − a and h the distance of x from the segment's line, the velocity is the singular one,
Γ/(4π)·(r1 × r2)/|r1 × r2|²·r0·(r1/|r1| − r2/|r2|), times a core factor K(h²) (:data:`CORE_MODELS`):

- ``"vatistas2"`` (default), Vatistas n = 2: K = h²/√(h⁴ + r_c⁴); swirl v(h) = Γh/(2π√(h⁴ + r_c⁴)), vorticity
  Γ r_c⁴/(π (h⁴ + r_c⁴)^{3/2});
- ``"scully"`` (Vatistas n = 1): K = h²/(h² + r_c²); v = Γh/(2π(h² + r_c²)), vorticity Γr_c²/(π(h² + r_c²)²);
- ``"lamb_oseen"``: K = 1 − exp(−α h²/r_c²), α = 1.25643 (peak swirl at h = r_c); vorticity
  Γα/(π r_c²)·exp(−α h²/r_c²).

Vorticity is the curl of that regularised velocity field, evaluated analytically: per segment
ω = Γ/(4π)·[K·(r2/|r2|³ − r1/|r1|³) + 2K'(h²)·S·r0/|r0|²], S = r0·(r1/|r1| − r2/|r2|). For a closed set of
segments the first term cancels away from the cores, so the field is the cores' own vorticity; for an
infinite line it is exactly the core's profile above. The evaluation is vectorised over (points × segments)
in blocks of at most ``WakeConfig.chunk_pairs`` pairs, so memory stays bounded.

Frames: vorticity on a grid in a frontal plane (vertical, normal to the horizontal flight direction) placed
near the wing tips (:func:`frontal_plane`). Rings of the wake farther from the grid than
``cutoff_core_radii`` core radii are left out of a frame: a closed ring's vorticity outside its core falls
off as (r_c/d)⁴ or faster, and rings are dropped whole so the rest stays closed.
"""

# No `from __future__ import annotations`: Drake's yaml_load_typed reads WakeConfig's field types at run time.
import dataclasses
import math

import numpy as np

from aerobat_drake.config import ConfigError, check_choice, check_interval, check_positive, check_range

BOUND, TRAILING, SHED, STARTING = 0, 1, 2, 3
"""Kinds of lattice segments (:attr:`VortexLattice.kind`)."""
CORE_MODELS = ("vatistas2", "scully", "lamb_oseen")
_LAMB_OSEEN_ALPHA = 1.25643
_UP_W = np.array([0.0, 0.0, 1.0])


@dataclasses.dataclass
class WakeConfig:
    """The prescribed wake, its vortex cores and the vorticity grid."""

    core_radius: float = 0.008
    """Vortex core radius r_c, m (5 % of the 0.16 m reference chord; the grid spacing should not exceed it)."""
    core_model: str = "vatistas2"
    """Core regularisation, one of CORE_MODELS."""
    max_wake_age: float = 0.1
    """Oldest wake line kept, s (one 10 Hz flap cycle)."""
    line_interval: float = 1e-3
    """Time between shed wake lines, s; logs sampled faster are thinned to this (samples on a fixed grid)."""
    max_segments: int = 20000
    """Cap on the lattice's segments; the oldest lines beyond it are dropped and counted."""
    cutoff_core_radii: float = 8.0
    """Wake rings farther than this many core radii from the grid are left out of a vorticity frame."""
    chunk_pairs: int = 65536
    """Largest block of (point, segment) pairs evaluated at once; about 20 float64 arrays of it are alive."""
    grid_points: int = 100
    """Points along each side of the square vorticity grid."""
    grid_right: list[float] = dataclasses.field(default_factory=lambda: [-0.3, 0.3])
    """Grid extent to the right of the body (−: left), m, in the frontal plane."""
    grid_up: list[float] = dataclasses.field(default_factory=lambda: [-0.25, 0.2])
    """Grid extent up from the body, m, in the frontal plane."""
    plane_offset: float = -0.02
    """Position of the frontal plane along the flight direction relative to the wing tips' mean
    quarter-chord point, m (negative: behind the tips)."""
    plane_window: float = 0.1
    """Averaging time for the flight direction and the tips' mean position, s (trailing window)."""

    def validate(self, path: str) -> None:
        check_range(f"{path}.core_radius", self.core_radius, 1e-6, 1.0)
        check_choice(f"{path}.core_model", self.core_model, CORE_MODELS)
        check_positive(f"{path}.max_wake_age", self.max_wake_age)
        check_positive(f"{path}.line_interval", self.line_interval)
        check_range(f"{path}.max_segments", self.max_segments, 1, 10_000_000)
        check_positive(f"{path}.cutoff_core_radii", self.cutoff_core_radii)
        check_range(f"{path}.chunk_pairs", self.chunk_pairs, 1024, 1 << 26)
        check_range(f"{path}.grid_points", self.grid_points, 2, 2000)
        for name in ("grid_right", "grid_up"):
            check_interval(f"{path}.{name}", getattr(self, name))
        check_range(f"{path}.plane_offset", self.plane_offset, -10.0, 10.0)
        check_positive(f"{path}.plane_window", self.plane_window)
        for name in ("max_segments", "chunk_pairs", "grid_points"):
            if int(getattr(self, name)) != getattr(self, name):
                raise ConfigError(f"{path}.{name} = {getattr(self, name)!r} is invalid: must be an integer")


def _as_array(name: str, value, shape: tuple) -> np.ndarray:
    """`value` as a float array of `shape` (None entries match any size), else a ValueError naming it."""
    array = np.asarray(value, dtype=float)
    if array.ndim != len(shape) or any(s is not None and s != n for s, n in zip(shape, array.shape)):
        expected = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"WakeHistory.{name} has shape {array.shape}; expected {expected}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"WakeHistory.{name} contains NaN or infinite values")
    return array


@dataclasses.dataclass(frozen=True)
class WakeHistory:
    """Logged strip circulations and bound vortex segments, world frame W, at sample times t (K samples).

    Strips are grouped by wing, ``strips_per_wing`` consecutive strips per wing, root to tip (the
    aerodynamics' order: the 8 left strips, then the 8 right ones). Adjacent strips of a wing share an end
    point (or nearly: the node is the midpoint of the two ends).
    """

    t: np.ndarray
    """(K,) sample times, s, strictly increasing."""
    gamma: np.ndarray
    """(K, N) circulation of each strip, m²/s, right-handed about its bound segment (end 0 → end 1)."""
    bound_W: np.ndarray
    """(K, N, 2, 3) end points 0 and 1 of each strip's bound vortex in W, m."""
    air_velocity_W: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
    """(K, 3) or (3,) velocity of the air in the frame of the logs, m/s (0: still air in W)."""
    strips_per_wing: int = 8
    p_WB: np.ndarray | None = None
    """(K, 3) body origin in W, m: anchors the frontal plane (if None, the midpoint of the wing roots)."""

    def __post_init__(self):
        t = _as_array("t", self.t, (None,))
        if len(t) < 1 or np.any(np.diff(t) <= 0):
            raise ValueError("WakeHistory.t must be a non-empty, strictly increasing array of times")
        k = len(t)
        gamma = _as_array("gamma", self.gamma, (k, None))
        n = gamma.shape[1]
        bound = _as_array("bound_W", self.bound_W, (k, n, 2, 3))
        air = np.asarray(self.air_velocity_W, dtype=float)
        air = _as_array("air_velocity_W", np.broadcast_to(air, (k, 3)) if air.shape == (3,) else air, (k, 3))
        if self.strips_per_wing < 1 or n % self.strips_per_wing:
            raise ValueError(f"WakeHistory.strips_per_wing = {self.strips_per_wing} does not divide the {n} strips")
        for name, value in (("t", t), ("gamma", gamma), ("bound_W", bound), ("air_velocity_W", air)):
            object.__setattr__(self, name, value)
        if self.p_WB is not None:
            object.__setattr__(self, "p_WB", _as_array("p_WB", self.p_WB, (k, 3)))

    @classmethod
    def from_log(cls, sample_times, gamma_data, bound_data, air_velocity_W=(0.0, 0.0, 0.0), strips_per_wing=8,
                 p_WB_data=None, bound_vortex_sense=None) -> "WakeHistory":
        """From `VectorLog` arrays (one row per vector element, one column per sample): ``gamma_data``
        (N, K), ``bound_data`` (6N, K) with each column ordered (strip, end 0/1, xyz), ``p_WB_data``
        (3, K) or None; ``air_velocity_W`` (3,) or (3, K). ``bound_vortex_sense`` (N,) is +1 where the
        logged Γ > 0 circulates about end 0 → end 1 and −1 where about end 1 → end 0 (the aerodynamics'
        ``IndicialAero.bound_vortex_sense``); None means +1 everywhere."""
        bound_data = np.asarray(bound_data, dtype=float)
        air = np.asarray(air_velocity_W, dtype=float)
        gamma = np.asarray(gamma_data, dtype=float).T
        if bound_vortex_sense is not None:
            gamma = gamma * _as_array("bound_vortex_sense", bound_vortex_sense, (gamma.shape[1],))
        return cls(
            t=sample_times,
            gamma=gamma,
            bound_W=bound_data.T.reshape(bound_data.shape[1], -1, 2, 3),
            air_velocity_W=air if air.shape == (3,) else air.T,
            strips_per_wing=strips_per_wing,
            p_WB=None if p_WB_data is None else np.asarray(p_WB_data, dtype=float).T,
        )

    @property
    def wings(self) -> int:
        return self.gamma.shape[1] // self.strips_per_wing

    def _orientation(self) -> np.ndarray:
        """(W, n) +1 where a strip's end 0 is its inner end (towards the wing root), else −1."""
        ends = self.bound_W.reshape(len(self.t), self.wings, self.strips_per_wing, 2, 3)
        n = self.strips_per_wing
        if n == 1:
            return np.ones((self.wings, 1))
        # Each strip's ends against the midpoint of a neighbour: strip 0 against strip 1 (its outer end is
        # the nearer), the others against their inner neighbour (their inner end is the nearer). Majority
        # over the samples.
        mid = ends.mean(axis=3)
        neighbour = np.concatenate([mid[:, :, 1:2], mid[:, :, :-1]], axis=2)
        d = np.linalg.norm(ends - neighbour[:, :, :, None], axis=4)
        end0_nearer = (d[..., 0] < d[..., 1]).sum(axis=0) > len(self.t) / 2
        end0_inner = end0_nearer.copy()
        end0_inner[:, 0] = ~end0_nearer[:, 0]
        return np.where(end0_inner, 1.0, -1.0)

    def nodes_W(self) -> tuple[np.ndarray, np.ndarray]:
        """Nodes (K, W, n+1, 3) of each wing root to tip, m, and the largest gap between the ends that
        meet at an interior node, m."""
        k, w, n = len(self.t), self.wings, self.strips_per_wing
        ends = self.bound_W.reshape(k, w, n, 2, 3)
        inner_is_0 = (self._orientation() > 0)[None, :, :, None]
        inner = np.where(inner_is_0, ends[:, :, :, 0], ends[:, :, :, 1])
        outer = np.where(inner_is_0, ends[:, :, :, 1], ends[:, :, :, 0])
        nodes = np.empty((k, w, n + 1, 3))
        nodes[:, :, 0] = inner[:, :, 0]
        nodes[:, :, n] = outer[:, :, n - 1]
        nodes[:, :, 1:n] = 0.5 * (outer[:, :, :-1] + inner[:, :, 1:])
        gap = float(np.linalg.norm(outer[:, :, :-1] - inner[:, :, 1:], axis=-1).max(initial=0.0))
        return nodes, gap

    def chain_gamma(self) -> np.ndarray:
        """(K, W, n) circulation about each strip's segment directed root to tip, m²/s."""
        return self.gamma.reshape(len(self.t), self.wings, self.strips_per_wing) * self._orientation()

    def air_displacement_W(self) -> np.ndarray:
        """(K, 3) ∫ v_air dt from t_0 (trapezoid rule), m."""
        v = self.air_velocity_W
        steps = 0.5 * (v[1:] + v[:-1]) * np.diff(self.t)[:, None]
        return np.concatenate([np.zeros((1, 3)), np.cumsum(steps, axis=0)])

    def anchor_W(self) -> np.ndarray:
        """(K, 3) the body origin, or the midpoint of the wing roots if the body was not logged, m."""
        if self.p_WB is not None:
            return self.p_WB
        return self.nodes_W()[0][:, :, 0].mean(axis=1)


@dataclasses.dataclass(frozen=True)
class VortexLattice:
    """The wake's straight vortex segments at one sample, W frame."""

    start: np.ndarray
    """(S, 3) segment start points, m."""
    end: np.ndarray
    """(S, 3) segment end points, m."""
    strength: np.ndarray
    """(S,) circulation right-handed about start → end, m²/s."""
    kind: np.ndarray
    """(S,) BOUND, TRAILING, SHED or STARTING."""
    strip: np.ndarray
    """(S,) strip index (0..N−1) of bound, shed and starting segments; node index w·(n+1)+m of trailing."""
    line_samples: np.ndarray
    """(M+1,) sample index of each spanwise line, newest (the bound line) first."""
    dropped_lines: int
    """Lines beyond ``max_wake_age`` that were dropped because of ``max_segments``."""
    junction_gap: float
    """Largest distance between the ends of adjacent strips that were merged into one node, m."""


def _line_samples(history: WakeHistory, k: int, config: WakeConfig) -> tuple[np.ndarray, int]:
    """Sample indices of the wake lines at frame k (newest first) and the number dropped by the segment cap."""
    if not 0 <= k < len(history.t):
        raise IndexError(f"sample {k} is outside the history's {len(history.t)} samples")
    t = history.t
    dt = float(np.median(np.diff(t))) if len(t) > 1 else config.line_interval
    stride = max(1, int(round(config.line_interval / dt)))
    oldest = int(np.searchsorted(t, t[k] - config.max_wake_age * (1 + 1e-9) - 1e-12))
    older = np.arange(k - 1, oldest - 1, -1)
    lines = np.concatenate([[k], older[older % stride == 0]]).astype(int)
    n, w = history.gamma.shape[1], history.wings
    per_interval = n + w * (history.strips_per_wing + 1)
    max_intervals = (config.max_segments - 2 * n) // per_interval
    if max_intervals < 1:
        raise ConfigError(f"wake.max_segments = {config.max_segments} is invalid: {n} strips need at least "
                          f"{2 * n + per_interval}")
    dropped = max(0, len(lines) - 1 - max_intervals)
    return lines[:len(lines) - dropped], dropped


def _lattice_geometry(history: WakeHistory, k: int, config: WakeConfig):
    """Vertices (M+1, W, n+1, 3) of the wake lines at sample k (W frame, m), their chain circulations
    (M+1, W, n), the line samples, dropped lines and the junction gap."""
    lines, dropped = _line_samples(history, k, config)
    nodes, gap = history.nodes_W()
    shift = history.air_displacement_W()
    vertices = nodes[lines] + (shift[k] - shift[lines])[:, None, None, :]
    return vertices, history.chain_gamma()[lines], lines, dropped, gap


def _ring_segments(vertices: np.ndarray, ring_gamma: np.ndarray):
    """Segments of closed rings (strip i, interval ℓ) of strength ring_gamma (M, W, n) on the line vertices
    (M+1, W, n+1, 3): spanwise segments of all lines, then trailing segments of all intervals. Returns
    start, end, strength and the (line, wing, strip) or (interval, wing, node) index of each."""
    m1, w, n1, _ = vertices.shape
    padded = np.zeros((m1 + 1, w, n1 - 1))
    padded[1:m1] = ring_gamma
    span_strength = padded[1:] - padded[:-1]  # line m: ring m's newer edge minus ring m−1's older edge
    side = np.zeros((m1 - 1, w, n1 + 1))
    side[:, :, 1:n1] = ring_gamma
    trail_strength = side[:, :, :-1] - side[:, :, 1:]  # node m: strip m−1's outer edge minus strip m's inner
    start = np.concatenate([vertices[:, :, :-1].reshape(-1, 3), vertices[:-1].reshape(-1, 3)])
    end = np.concatenate([vertices[:, :, 1:].reshape(-1, 3), vertices[1:].reshape(-1, 3)])
    strength = np.concatenate([span_strength.ravel(), trail_strength.ravel()])
    return start, end, strength


def build_lattice(history: WakeHistory, k: int, config: WakeConfig | None = None) -> VortexLattice:
    """The full vortex lattice (bound, trailing, shed and starting segments) at sample k."""
    config = config or WakeConfig()
    vertices, gamma, lines, dropped, gap = _lattice_geometry(history, k, config)
    m1, w, n1, _ = vertices.shape
    n = n1 - 1
    start, end, strength = _ring_segments(vertices, gamma[:-1])
    spans = m1 * w * n
    strip = np.tile(np.arange(w * n), m1)
    kind = np.full(spans, SHED)
    kind[:w * n] = BOUND
    # The oldest line carries the first shed change plus the starting vortex: list them separately.
    strength[spans - w * n:spans] = -(gamma[-2] - gamma[-1]).ravel() if m1 > 1 else gamma[0].ravel()
    start = np.concatenate([start, vertices[-1, :, :-1].reshape(-1, 3)])
    end = np.concatenate([end, vertices[-1, :, 1:].reshape(-1, 3)])
    strength = np.concatenate([strength, -gamma[-1].ravel()])
    kind = np.concatenate([kind, np.full(len(strength) - spans - w * n, TRAILING), np.full(w * n, STARTING)])
    strip = np.concatenate([strip, np.tile(np.arange(w * n1), m1 - 1), np.arange(w * n)])
    return VortexLattice(start, end, strength, kind, strip, lines, dropped, gap)


def _core(q: np.ndarray, core_radius: float, model: str) -> tuple[np.ndarray, np.ndarray]:
    """G = K(q)/q and K'(q) of the core factor K at squared distance q from the segment's line."""
    rc2 = core_radius * core_radius
    if model == "vatistas2":
        g = q * q
        g += rc2 * rc2
        np.sqrt(g, out=g)
        np.divide(1.0, g, out=g)
        k_prime = g * g
        k_prime *= g
        k_prime *= rc2 * rc2
        return g, k_prime
    if model == "scully":
        g = q + rc2
        np.divide(1.0, g, out=g)
        return g, rc2 * g * g
    if model == "lamb_oseen":
        z = (_LAMB_OSEEN_ALPHA / rc2) * q
        small = z < 1e-8
        safe = np.where(small, 1.0, z)
        g = np.where(small, 1.0 - 0.5 * z, -np.expm1(-safe) / safe) * (_LAMB_OSEEN_ALPHA / rc2)
        return g, (_LAMB_OSEEN_ALPHA / rc2) * np.exp(-z)
    raise ValueError(f"core model {model!r} is not one of {CORE_MODELS}")


def _biot_savart(points, start, end, strength, core_radius, core_model, chunk_pairs, velocity: bool):
    """Velocity (velocity=True) or vorticity (P, 3) induced at points (P, 3) by segments, per the module doc.

    Per block of (point, segment) pairs only scalar arrays are formed; the dot products with the points come
    from small matrix products with the points' augmented coordinates [p, 1, |p|²], and the sums over
    segments of vector terms are matrix products too.
    """
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    start = np.asarray(start, dtype=float).reshape(-1, 3)
    end = np.asarray(end, dtype=float).reshape(-1, 3)
    strength = np.asarray(strength, dtype=float).ravel()
    if not len(start) == len(end) == len(strength):
        raise ValueError(f"start, end and strength must have one row per segment: {len(start)}, {len(end)}, "
                         f"{len(strength)}")
    r0 = end - start
    l2 = np.einsum("ij,ij->i", r0, r0)
    keep = (l2 > 0) & (strength != 0)
    out = np.zeros((len(points), 3))
    if not keep.any() or len(points) == 0:
        return out
    origin = points.mean(axis=0)  # work relative to the points for precision far from W's origin
    p_all, a, b, r0, l2 = points - origin, start[keep] - origin, end[keep] - origin, r0[keep], l2[keep]
    k = strength[keep] / (4 * math.pi)
    ones = np.ones(len(a))
    augmented = np.column_stack([p_all, np.ones(len(p_all)), np.einsum("ij,ij->i", p_all, p_all)])
    to_d1 = np.vstack([r0.T, -np.einsum("ij,ij->i", a, r0), 0 * ones])        # → r0·r1
    to_n1 = np.vstack([-2 * a.T, np.einsum("ij,ij->i", a, a), ones])          # → |r1|²
    to_n2 = np.vstack([-2 * b.T, np.einsum("ij,ij->i", b, b), ones])          # → |r2|²
    if velocity:
        r0_k = r0 * (k / l2)[:, None]
        r0_x_a_k = np.cross(r0, a) * (k / l2)[:, None]
    else:
        r0_k = r0 * (2 * k / l2)[:, None]
        a_k = np.column_stack([a * k[:, None], k])
        b_k = np.column_stack([b * k[:, None], k])
    floor = (1e-6 * core_radius) ** 2
    seg_block = min(len(a), chunk_pairs)
    pt_block = max(1, chunk_pairs // seg_block)
    for s0 in range(0, len(a), seg_block):
        sl = slice(s0, s0 + seg_block)
        for p0 in range(0, len(p_all), pt_block):
            p = augmented[p0:p0 + pt_block]
            d1 = p @ to_d1[:, sl]
            n1 = np.maximum(p @ to_n1[:, sl], floor)
            n2 = np.maximum(p @ to_n2[:, sl], floor)
            q = d1 * d1                                   # h² = |r1|² − (r0·r1)²/|r0|², distance to the line
            q /= l2[sl]
            np.subtract(n1, q, out=q)
            np.maximum(q, 0.0, out=q)
            np.sqrt(n1, out=n1)
            np.divide(1.0, n1, out=n1)                    # 1/|r1|
            np.sqrt(n2, out=n2)
            np.divide(1.0, n2, out=n2)                    # 1/|r2|
            s = d1 * n1                                   # S = r0·r1/|r1| − r0·r2/|r2|, r0·r2 = r0·r1 − |r0|²
            d1 -= l2[sl]
            d1 *= n2
            s -= d1
            g, k_prime = _core(q, core_radius, core_model)
            if velocity:                                  # u = Σ Γ/(4π)·G·S/|r0|²·(r0 × r1)
                g *= s
                out[p0:p0 + pt_block] += np.cross(g @ r0_k[sl], p[:, :3]) - g @ r0_x_a_k[sl]
                continue
            k_prime *= s                                  # the core term 2K'S r0/|r0|²
            result = k_prime @ r0_k[sl]
            g *= q                                        # K, then the monopole terms K r2/|r2|³ − K r1/|r1|³
            w1 = g * n1
            w1 *= n1
            w1 *= n1
            g *= n2
            g *= n2
            g *= n2
            w1 = w1 @ a_k[sl]
            w2 = g @ b_k[sl]
            result += (w2[:, 3] - w1[:, 3])[:, None] * p[:, :3] - w2[:, :3] + w1[:, :3]
            out[p0:p0 + pt_block] += result
    return out


def induced_velocity(points, start, end, strength, config: WakeConfig | None = None) -> np.ndarray:
    """Velocity (P, 3), m/s, induced at points (P, 3) by straight vortex segments start → end (S, 3) of
    circulation strength (S,), m²/s, with the config's core model and radius."""
    config = config or WakeConfig()
    return _biot_savart(points, start, end, strength, config.core_radius, config.core_model, config.chunk_pairs,
                        velocity=True)


def vorticity(points, start, end, strength, config: WakeConfig | None = None) -> np.ndarray:
    """Vorticity (P, 3), rad/s: the analytic curl of :func:`induced_velocity` at points (P, 3)."""
    config = config or WakeConfig()
    return _biot_savart(points, start, end, strength, config.core_radius, config.core_model, config.chunk_pairs,
                        velocity=False)


@dataclasses.dataclass(frozen=True)
class FrontalPlane:
    """A grid in a vertical plane normal to the horizontal flight direction, W frame."""

    origin_W: np.ndarray
    """(3,) the plane's origin (in line with the body anchor), m."""
    e_right_W: np.ndarray
    """(3,) unit vector to the right of the flight direction."""
    e_up_W: np.ndarray
    """(3,) unit vector up (W's z)."""
    e_forward_W: np.ndarray
    """(3,) unit normal, the horizontal flight direction relative to the air."""
    right: np.ndarray
    """(n,) grid coordinates along e_right, m."""
    up: np.ndarray
    """(n,) grid coordinates along e_up, m."""

    def points_W(self) -> np.ndarray:
        """(n_up, n_right, 3) grid points in W, m."""
        return (self.origin_W + self.right[None, :, None] * self.e_right_W
                + self.up[:, None, None] * self.e_up_W)

    def to_plane(self, p_W: np.ndarray) -> np.ndarray:
        """(..., 3) points in W → (..., 3) coordinates (right, up, forward) from the origin, m."""
        d = np.asarray(p_W, dtype=float) - self.origin_W
        return np.stack([d @ self.e_right_W, d @ self.e_up_W, d @ self.e_forward_W], axis=-1)


def frontal_plane(history: WakeHistory, k: int, config: WakeConfig | None = None) -> FrontalPlane:
    """The frontal plane of sample k: normal to the horizontal flight direction relative to the air
    (averaged over ``plane_window``; +x of W if the body does not move through the air), at
    ``plane_offset`` along it from the wing tips' mean quarter-chord point, its in-plane origin at the
    body anchor, with the config's grid."""
    config = config or WakeConfig()
    t = history.t
    window = (t >= t[k] - config.plane_window) & (t <= t[k])
    anchor = history.anchor_W()
    v_rel = (np.gradient(anchor, t, axis=0) if len(t) > 1 else np.zeros((1, 3))) - history.air_velocity_W
    forward = v_rel[window].mean(axis=0) * np.array([1.0, 1.0, 0.0])
    speed = np.linalg.norm(forward)
    forward = forward / speed if speed > 1e-6 else np.array([1.0, 0.0, 0.0])
    right = np.cross(forward, _UP_W)
    tips = history.nodes_W()[0][:, :, -1]
    tip_ahead = float(np.mean(((tips - anchor[:, None]) @ forward)[window]))
    origin = anchor[k] + (tip_ahead + config.plane_offset) * forward
    g = int(config.grid_points)
    return FrontalPlane(origin, right, _UP_W.copy(), forward, np.linspace(*config.grid_right, g),
                        np.linspace(*config.grid_up, g))


@dataclasses.dataclass(frozen=True)
class VorticityFrame:
    """The wake's vorticity on a frontal plane at one sample."""

    time: float
    """Sample time, s."""
    sample: int
    plane: FrontalPlane
    vorticity_W: np.ndarray
    """(n_up, n_right, 3) vorticity at the grid points, rad/s, W frame."""
    outline: np.ndarray
    """(W, n+1, 2) the wings' bound-vortex nodes root to tip in plane coordinates (right, up), m."""
    tip_up_rate: float
    """Mean rate of the tips' height relative to the anchor, m/s (negative on the downstroke)."""
    segments: int
    """Segments evaluated."""
    rings_left_out: int
    """Wake rings beyond the cutoff distance."""
    dropped_lines: int
    """Wake lines dropped by the segment cap."""

    @property
    def magnitude(self) -> np.ndarray:
        """(n_up, n_right) |ω|, rad/s."""
        return np.linalg.norm(self.vorticity_W, axis=-1)


def vorticity_frame(history: WakeHistory, k: int, config: WakeConfig | None = None) -> VorticityFrame:
    """Vorticity of the wake at sample k on the frontal plane's grid."""
    config = config or WakeConfig()
    plane = frontal_plane(history, k, config)
    vertices, gamma, _, dropped, _ = _lattice_geometry(history, k, config)
    # Leave out whole rings whose bounding box lies beyond the cutoff from the grid's rectangle.
    corners = plane.to_plane(vertices)
    lo = np.minimum(np.minimum(corners[:-1, :, :-1], corners[:-1, :, 1:]),
                    np.minimum(corners[1:, :, :-1], corners[1:, :, 1:]))
    hi = np.maximum(np.maximum(corners[:-1, :, :-1], corners[:-1, :, 1:]),
                    np.maximum(corners[1:, :, :-1], corners[1:, :, 1:]))
    box_lo = np.array([plane.right[0], plane.up[0], 0.0])
    box_hi = np.array([plane.right[-1], plane.up[-1], 0.0])
    gap = np.maximum(0.0, np.maximum(lo - box_hi, box_lo - hi))
    near = np.linalg.norm(gap, axis=-1) <= config.cutoff_core_radii * config.core_radius
    start, end, strength = _ring_segments(vertices, np.where(near, gamma[:-1], 0.0))
    used = strength != 0
    points = plane.points_W()
    omega = vorticity(points.reshape(-1, 3), start[used], end[used], strength[used], config)
    nodes = history.nodes_W()[0]
    anchor = history.anchor_W()
    tip_height = (nodes[:, :, -1] - anchor[:, None]) @ _UP_W
    rate = np.gradient(tip_height, history.t, axis=0)[k].mean() if len(history.t) > 1 else 0.0
    return VorticityFrame(float(history.t[k]), k, plane, omega.reshape(points.shape),
                          plane.to_plane(nodes[k])[..., :2], float(rate), int(used.sum()), int((~near).sum()),
                          dropped)


def cycle_samples(history: WakeHistory, cycle_start: float, period: float, panels: int) -> np.ndarray:
    """Sample indices nearest to cycle_start + i·period/panels, i = 0..panels−1."""
    times = cycle_start + period * np.arange(panels) / panels
    if times[0] < history.t[0] - 1e-9 or times[-1] > history.t[-1] + 1e-9:
        raise ValueError(f"the cycle [{cycle_start}, {cycle_start + period}) s is outside the history "
                         f"[{history.t[0]}, {history.t[-1]}] s")
    return np.abs(history.t[None, :] - times[:, None]).argmin(axis=1)


def synthetic_flapping_history(frequency: float = 10.0, sample_rate: float = 1000.0, cycles: float = 1.0,
                               strips_per_wing: int = 8, semi_span: float = 0.207, root: float = 0.025,
                               heave: float = 0.05, flight_speed: float = 2.0, gamma_peak: float = 0.1,
                               chord_offset: float = -0.08) -> WakeHistory:
    """Two flat wings flying along +x of W at flight_speed (still air), heaving together as
    z = heave·cos(2πft), with elliptic circulation Γ = gamma_peak·√(1 − (y/semi_span)²)·(0.6 + 0.4·sin 2πft)
    (largest mid-downstroke), lift-positive (vortex vector along −y). Strips of equal width from `root` to
    `semi_span`, bound segments at chord_offset (m, along x) from the body origin. For tests and benchmarks."""
    t = np.arange(int(round(cycles * sample_rate / frequency)) + 1) / sample_rate
    phase = 2 * math.pi * frequency * t
    edges = np.linspace(root, semi_span, strips_per_wing + 1)
    mids = 0.5 * (edges[1:] + edges[:-1])
    spanwise = np.sqrt(1.0 - (mids / semi_span) ** 2)
    gamma_wing = gamma_peak * spanwise[None, :] * (0.6 + 0.4 * np.sin(phase))[:, None]
    body = np.stack([flight_speed * t, 0 * t, 0 * t], axis=1)
    z = heave * np.cos(phase)
    bound = np.empty((len(t), 2 * strips_per_wing, 2, 3))
    for wing, sign in enumerate((1.0, -1.0)):  # left (+y), right (−y); every segment directed along −y
        high, low = (edges[1:], edges[:-1]) if sign > 0 else (-edges[:-1], -edges[1:])
        cols = slice(wing * strips_per_wing, (wing + 1) * strips_per_wing)
        for end, y in ((0, high), (1, low)):
            bound[:, cols, end, 0] = body[:, None, 0] + chord_offset
            bound[:, cols, end, 1] = y[None, :]
            bound[:, cols, end, 2] = z[:, None]
    return WakeHistory(t=t, gamma=np.concatenate([gamma_wing, gamma_wing], axis=1), bound_W=bound,
                       strips_per_wing=strips_per_wing, p_WB=body)
