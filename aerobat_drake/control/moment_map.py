"""The moment map M(φ, x) of the prediction model F (:mod:`aerobat_drake.control.prediction`): its Fourier
basis, length splines and interaction features, and its least-squares fit.

The moment map is a phase-dependent linearisation of the moment about the CoM, expressed in B:

    M(φ, x) = Σ_k b_k(φ) · C_k · ψ(x),   x = [d = L − L_nom (6), L̇ (6), ω_B (3), v_B − v_B0 (3)],
    ψ(x) = [1, N_j,i(d_j) for each regulator j and level i ≠ 0, P_w,m(u) interactions within each wing,
            L̇, ω_B, v_B − v_B0]

with b(φ) = [1, cos φ, sin φ, …, cos Kφ, sin Kφ] a truncated Fourier basis of K harmonics in the crank
angle, and v_B the body's velocity relative to the air, expressed in B (m/s), v_B0 the identification's
trim value. Each regulator length enters through N_j,i, the natural cubic cardinal splines on levels
d_j,i spanning its stroke (N_j,i(d_j,l) = δ_il), because the moment is far from linear over the strokes
(it saturates; L3b's nominal value sits 0.8 mm above its lower limit); the other inputs enter linearly,
and the only interactions are those of the three regulators of one wing, which act together on its
linkage: the monomials P_w,m of degree 2 and 3 in u = d/s (s the half-strokes) that involve at least two
of them (:data:`WING_MONOMIALS`). The coefficients C_k (3 × F each) are fitted by least
squares (:func:`fit_moment_map`, :func:`fit_moment_map_on_grid`) to moments sampled from the project's full
model (:mod:`aerobat_drake.control.identification`).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.linalg

from aerobat_drake.control.state import LENGTHS_MAX, LENGTHS_MIN, NUM_REGULATORS

NUM_MOMENT_INPUTS = 18
"""Entries of x in the moment map: L − L_nom (6), L̇ (6), ω_B (3), v_B − v_B0 (3)."""


def fourier_basis(phase, harmonics: int) -> np.ndarray:
    """b(φ) = [1, cos φ, sin φ, …, cos Kφ, sin Kφ] for each φ in `phase` (radians): shape (N, 2K+1)."""
    phase = np.atleast_1d(np.asarray(phase, dtype=float))
    k = np.arange(1, harmonics + 1)
    angles = phase[:, None] * k[None, :]
    basis = np.empty((phase.size, 2 * harmonics + 1))
    basis[:, 0] = 1.0
    basis[:, 1::2] = np.cos(angles)
    basis[:, 2::2] = np.sin(angles)
    return basis


def fourier_bases(phase, harmonics: int, order: int) -> np.ndarray:
    """b(φ) and its derivatives up to `order` (≤ 2) for each φ in `phase` (rad): shape (order + 1, N, 2K+1)."""
    phase = np.atleast_1d(np.asarray(phase, dtype=float))
    k = np.arange(1, harmonics + 1)
    angles = phase[:, None] * k[None, :]
    cos, sin = np.cos(angles), np.sin(angles)
    bases = np.zeros((order + 1, phase.size, 2 * harmonics + 1))
    bases[0, :, 0] = 1.0
    bases[0, :, 1::2], bases[0, :, 2::2] = cos, sin
    if order >= 1:
        bases[1, :, 1::2], bases[1, :, 2::2] = -k * sin, k * cos
    if order >= 2:
        bases[2, :, 1::2], bases[2, :, 2::2] = -k**2 * cos, -k**2 * sin
    return bases


WING_MONOMIALS = ((1, 1, 0), (1, 0, 1), (0, 1, 1), (2, 1, 0), (1, 2, 0), (2, 0, 1), (1, 0, 2), (0, 2, 1), (0, 1, 2),
                  (1, 1, 1))
"""Exponents of (u_L3b, u_L5a, u_L5b) of one wing in the interaction features (each wing has all ten)."""
INTERACTION_SCALE = 0.5 * (LENGTHS_MAX - LENGTHS_MIN)
"""s, the half-strokes that normalise the interaction monomials (u = d/s), m."""
_EXPONENTS = np.zeros((2 * len(WING_MONOMIALS), NUM_REGULATORS), dtype=int)
for _w in range(2):
    _EXPONENTS[_w * len(WING_MONOMIALS):(_w + 1) * len(WING_MONOMIALS), 3 * _w:3 * _w + 3] = WING_MONOMIALS
NUM_INTERACTIONS = _EXPONENTS.shape[0]
# Per-wing tables of the monomials u^E in the three lengths (a, b, c) of one wing and of their first and
# second derivatives, as flat indices into the table of powers [u_j^e] (j·4 + e) and factors:
# ∂u^E/∂u_j = E_j u^(E − e_j), ∂²u^E/∂u_j∂u_k = E_j (E_k − δ_jk) u^(E − e_j − e_k); entries with a negative
# exponent have a zero factor (their exponent is clipped to 0). Rows: the value, 3 slopes, 9 curvatures.
_WING_E = np.array(WING_MONOMIALS)
_EYE3 = np.eye(3, dtype=int)
_TERM_EXPONENTS = np.concatenate([
    _WING_E[:, None, :],
    np.maximum(_WING_E[:, None, :] - _EYE3[None], 0),
    np.maximum(_WING_E[:, None, None, :] - _EYE3[None, :, None] - _EYE3[None, None, :], 0).reshape(-1, 9, 3)],
    axis=1)  # (10, 13, 3)
_TERM_INDEX = np.arange(3) * 4 + _TERM_EXPONENTS
_TERM_FACTORS = np.concatenate([
    np.ones((len(WING_MONOMIALS), 1)), _WING_E.astype(float),
    (_WING_E[:, :, None] * (_WING_E[:, None, :] - _EYE3[None])).reshape(-1, 9).astype(float)], axis=1)  # (10, 13)


def interactions(d, limits=None, curvature: bool = False):
    """The interaction monomials P(u) for a batch d (N, 6): values (N, 20), ∂P/∂d (N, 20, 6) and, if
    `curvature`, ∂²P/∂d² (N, 20, 6, 6).

    u = d̃/s with d̃ = c·tanh(d/c) (c = `limits`, m; no saturation if None): beyond the lengths at which
    they were identified the interactions level off instead of growing as cubics.
    """
    d = np.atleast_2d(d)
    n = d.shape[0]
    if limits is None:
        squashed, squash_slope, squash_curvature = d, np.ones_like(d), np.zeros_like(d)
    else:
        th = np.tanh(d / limits)
        squashed, squash_slope = limits * th, 1.0 - th * th
        squash_curvature = -2.0 * th * squash_slope / limits
    u = (squashed / INTERACTION_SCALE).reshape(n, 2, 3)
    du = (squash_slope / INTERACTION_SCALE).reshape(n, 2, 3)  # du/dd
    powers = (u[..., None] ** np.arange(4)).reshape(n, 2, 12)  # u_j^e at j·4 + e
    rows = 13 if curvature else 4
    index = _TERM_INDEX[:, :rows]
    terms = _TERM_FACTORS[:, :rows] * (powers[:, :, index[..., 0]] * powers[:, :, index[..., 1]]
                                       * powers[:, :, index[..., 2]])  # (N, 2, 10, rows) in u
    nw = len(WING_MONOMIALS)
    values = terms[..., 0].reshape(n, 2 * nw)
    slopes_u = terms[..., 1:4]
    slopes = np.zeros((n, 2 * nw, NUM_REGULATORS))
    slopes[:, :nw, :3] = slopes_u[:, 0] * du[:, 0, None, :]
    slopes[:, nw:, 3:] = slopes_u[:, 1] * du[:, 1, None, :]
    if not curvature:
        return values, slopes
    curv_d = terms[..., 4:].reshape(n, 2, nw, 3, 3) * du[:, :, None, :, None] * du[:, :, None, None, :]
    curv_d[..., [0, 1, 2], [0, 1, 2]] += slopes_u * (squash_curvature.reshape(n, 2, 3)
                                                     / INTERACTION_SCALE.reshape(2, 3))[:, :, None, :]
    curvatures = np.zeros((n, 2 * nw, NUM_REGULATORS, NUM_REGULATORS))
    curvatures[:, :nw, :3, :3] = curv_d[:, 0]
    curvatures[:, nw:, 3:, 3:] = curv_d[:, 1]
    return values, slopes, curvatures


def _interactions_generic(d, limits=None) -> np.ndarray:
    """P(u) for one d (6) of float or AutoDiffXd scalars."""
    if limits is not None:
        d = [limits[j] * np.tanh(d[j] / limits[j]) for j in range(NUM_REGULATORS)]
    u = [d[j] / INTERACTION_SCALE[j] for j in range(NUM_REGULATORS)]
    out = []
    for row in _EXPONENTS:
        term = 1.0
        for j, e in enumerate(row):
            for _ in range(e):
                term = term * u[j]
        out.append(term)
    return np.array(out)


@dataclasses.dataclass(frozen=True)
class LengthSplines:
    """Cardinal natural cubic splines N_j,i in d_j = L_j − L_nom,j, one family per regulator.

    `levels[j]` are the sorted levels of regulator j (m), one of them 0; a feature per level i ≠ 0, so
    that Σ_i c_i N_j,i(d_j) is the spline through (d_j,i, c_i) with the value 0 at d_j = 0. Outside the
    levels the end cubics extrapolate.
    """

    levels: tuple
    interaction_limits: np.ndarray | None = None
    """c (6, m): the saturation lengths of the interaction features (:func:`interactions`)."""

    def __post_init__(self):
        from scipy.interpolate import CubicSpline

        if self.interaction_limits is not None:
            limits = np.asarray(self.interaction_limits, dtype=float).reshape(NUM_REGULATORS)
            if not np.all(limits > 0):
                raise ValueError(f"interaction limits must be > 0, got {limits.tolist()}")
            object.__setattr__(self, "interaction_limits", limits)

        levels = tuple(np.asarray(lv, dtype=float) for lv in self.levels)
        if len(levels) != NUM_REGULATORS:
            raise ValueError(f"length spline levels must be given for the {NUM_REGULATORS} regulators")
        owner, pieces = [], []
        for j, lv in enumerate(levels):
            if lv.ndim != 1 or lv.size < 3 or np.any(np.diff(lv) <= 0) or not np.any(lv == 0.0):
                raise ValueError(f"length spline levels of regulator {j} must be >= 3 increasing values "
                                 f"including 0, got {lv.tolist()}")
            zero = int(np.flatnonzero(lv == 0.0)[0])
            for i in range(lv.size):
                if i != zero:
                    owner.append(j)
                    pieces.append(CubicSpline(lv, np.eye(lv.size)[i], bc_type="natural").c)  # (4, m − 1)
        object.__setattr__(self, "levels", levels)
        object.__setattr__(self, "owner", np.array(owner))
        object.__setattr__(self, "_pieces", pieces)
        intervals = max(lv.size for lv in levels) - 1
        coef = np.zeros((len(pieces), intervals, 4))
        for f, c in enumerate(pieces):
            coef[f, :c.shape[1]] = c.T
        object.__setattr__(self, "_coef", coef)
        object.__setattr__(self, "_features", np.arange(len(pieces)))
        padded = np.full((NUM_REGULATORS, intervals + 1), np.inf)
        for j, lv in enumerate(levels):
            padded[j, :lv.size] = lv
        object.__setattr__(self, "_padded_levels", padded)
        object.__setattr__(self, "_interior", padded[:, 1:-1])
        object.__setattr__(self, "_last_interval", np.array([lv.size - 2 for lv in levels]))

    @property
    def count(self) -> int:
        """The number of features."""
        return self.owner.size

    def evaluate(self, d, curvature: bool = False):
        """(N_j,i(d_j), dN_j,i/dd_j) for a batch d (N, 6), and d²N_j,i/dd_j² if `curvature`: each (N, count)."""
        d = np.atleast_2d(d)
        k = np.minimum(np.sum(d[:, :, None] >= self._interior[None], axis=2), self._last_interval)  # interval
        t = d - np.take_along_axis(self._padded_levels, k.T, axis=1).T
        kf, tf = k[:, self.owner], t[:, self.owner]
        c = self._coef[self._features[None, :], kf]  # (N, count, 4): cubic, quadratic, linear, constant
        values = ((c[..., 0] * tf + c[..., 1]) * tf + c[..., 2]) * tf + c[..., 3]
        slopes = (3 * c[..., 0] * tf + 2 * c[..., 1]) * tf + c[..., 2]
        if not curvature:
            return values, slopes
        return values, slopes, 6 * c[..., 0] * tf + 2 * c[..., 1]

    def evaluate_generic(self, d) -> np.ndarray:
        """N_j,i(d_j) for one d (6) of float or AutoDiffXd (the interval is chosen from the value)."""
        out = []
        for j, c in zip(self.owner, self._pieces):
            lv = self.levels[j]
            value = d[j].value() if hasattr(d[j], "value") else float(d[j])
            k = int(np.clip(np.searchsorted(lv, value) - 1, 0, lv.size - 2))
            t = d[j] - lv[k]
            out.append(((c[0, k] * t + c[1, k]) * t + c[2, k]) * t + c[3, k])
        return np.array(out)


@dataclasses.dataclass(frozen=True)
class MomentMap:
    """M(φ, x) = Σ_k b_k(φ) C_k ψ(x): moment about the robot CoM in B (N·m).

    ψ = [1, N (the `splines` features of d = L − L_nom), P (:func:`interactions`), L̇ (6), ω_B (3),
    v_B − v_B0 (3)]; `coefficients` has shape (2K+1, 3, num_features): column 0 is M0(φ), then the
    moments at the spline levels and of the interactions (N·m), then the gains on L̇, ω_B and v_B
    (N·m per m/s, per rad/s, per m/s).
    """

    coefficients: np.ndarray
    splines: LengthSplines

    def __post_init__(self):
        c = np.asarray(self.coefficients, dtype=float)
        nf = 1 + self.splines.count + NUM_INTERACTIONS + 12
        if c.ndim != 3 or c.shape[0] % 2 != 1 or c.shape[1:] != (3, nf):
            raise ValueError(f"moment map coefficients must have shape (2K+1, 3, {nf}), got {c.shape}")
        if not np.all(np.isfinite(c)):
            raise ValueError("moment map coefficients must be finite")
        object.__setattr__(self, "coefficients", c)
        object.__setattr__(self, "_flat", c.reshape(c.shape[0], -1))

    @property
    def harmonics(self) -> int:
        """K, the number of harmonics of the crank angle."""
        return (self.coefficients.shape[0] - 1) // 2

    @property
    def num_features(self) -> int:
        return self.coefficients.shape[2]

    def matrices(self, phase) -> np.ndarray:
        """Σ_k b_k(φ) C_k for each φ: shape (N, 3, num_features)."""
        basis = fourier_basis(phase, self.harmonics)
        return (basis @ self._flat).reshape(-1, 3, self.num_features)

    def phase_matrices(self, phase, order: int) -> np.ndarray:
        """Σ_k b_k⁽ʲ⁾(φ) C_k for j = 0..`order` (≤ 2) and each φ: shape (order + 1, N, 3, num_features)."""
        bases = fourier_bases(phase, self.harmonics, order)
        return (bases.reshape(-1, bases.shape[2]) @ self._flat).reshape(order + 1, -1, 3, self.num_features)

    def features(self, x) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(ψ(x), dN/dd_j, ∂P/∂d) for a batch x (N, 18): (N, num_features), (N, splines.count) and
        (N, NUM_INTERACTIONS, 6)."""
        x = np.atleast_2d(x)
        values, slopes = self.splines.evaluate(x[:, 0:6])
        products, product_slopes = interactions(x[:, 0:6], self.splines.interaction_limits)
        return np.column_stack([np.ones(x.shape[0]), values, products, x[:, 6:18]]), slopes, product_slopes

    def moment(self, phase, x) -> np.ndarray:
        """M for each (φ, x): x of shape (N, 18), result (N, 3)."""
        return np.einsum("nij,nj->ni", self.matrices(phase), self.features(x)[0])

    def moment_generic(self, phase, x):
        """M for one (φ, x) with float or AutoDiffXd scalars: a length-3 array."""
        k = np.arange(1, self.harmonics + 1)
        basis = np.concatenate([[1.0], np.ravel(np.column_stack([np.cos(k * phase), np.sin(k * phase)]))])
        m = np.tensordot(basis, self.coefficients, axes=(0, 0))
        x = np.asarray(x)
        nl, ni = self.splines.count, NUM_INTERACTIONS
        return (m[:, 0] + m[:, 1:1 + nl] @ self.splines.evaluate_generic(x[0:6])
                + m[:, 1 + nl:1 + nl + ni] @ _interactions_generic(x[0:6], self.splines.interaction_limits) + m[:, 1 + nl + ni:] @ x[6:18])


def fit_moment_map(phase, x, moment, harmonics: int, splines: LengthSplines) -> tuple[MomentMap, dict]:
    """Least-squares fit of a :class:`MomentMap` to sampled moments.

    Args:
        phase: (N,) crank angles, radians.
        x: (N, 18) moment-map inputs [L − L_nom, L̇, ω_B, v_B − v_B0].
        moment: (N, 3) moment about the CoM in B, N·m.
        harmonics: K.
        splines: the length features (their levels are best among the sampled lengths).

    Returns:
        The map and fit statistics: rms residual and rms moment per axis (N·m) and the rank of the
        (column-scaled) design matrix.
    """
    phase = np.asarray(phase, dtype=float)
    x = np.asarray(x, dtype=float)
    moment = np.asarray(moment, dtype=float)
    n = phase.size
    if x.shape != (n, NUM_MOMENT_INPUTS) or moment.shape != (n, 3):
        raise ValueError(f"need phase (N,), x (N, {NUM_MOMENT_INPUTS}), moment (N, 3); got "
                         f"{phase.shape}, {x.shape}, {moment.shape}")
    probe = MomentMap(np.zeros((1, 3, 13 + splines.count + NUM_INTERACTIONS)), splines)
    regressors = probe.features(x)[0]
    nf = regressors.shape[1]
    basis = fourier_basis(phase, harmonics)
    design = (basis[:, :, None] * regressors[:, None, :]).reshape(n, -1)
    scale = np.linalg.norm(design, axis=0)
    scale[scale == 0] = 1.0
    solution, _, rank, _ = scipy.linalg.lstsq(design / scale, moment, lapack_driver="gelsy")
    solution = solution / scale[:, None]
    coefficients = solution.reshape(2 * harmonics + 1, nf, 3).transpose(0, 2, 1)
    residual = moment - design @ solution
    stats = {
        "samples": int(n),
        "harmonics": int(harmonics),
        "rank": int(rank),
        "unknowns": int(design.shape[1]),
        "rms_residual_Nm": np.sqrt(np.mean(residual**2, axis=0)).tolist(),
        "rms_moment_Nm": np.sqrt(np.mean(moment**2, axis=0)).tolist(),
    }
    return MomentMap(coefficients, splines), stats


def fit_moment_map_on_grid(phases, points, moments, harmonics: int, splines: LengthSplines) -> tuple[MomentMap, dict]:
    """:func:`fit_moment_map` for samples on a full grid (every point at every phase), in two small steps.

    The design matrix is then the Kronecker product of the Fourier basis and the features, so its
    least-squares solution is the features' pseudo-inverse followed by the basis' pseudo-inverse: the
    same coefficients as :func:`fit_moment_map`, without its large dense solve.

    Args:
        phases: (N,) crank angles, rad; points: (P, 18) moment-map inputs; moments: (P, N, 3), N·m.
    """
    phases = np.asarray(phases, dtype=float)
    points = np.asarray(points, dtype=float)
    moments = np.asarray(moments, dtype=float)
    if moments.shape != (points.shape[0], phases.size, 3):
        raise ValueError(f"need moments of shape (P, N, 3) = ({points.shape[0]}, {phases.size}, 3), got {moments.shape}")
    probe = MomentMap(np.zeros((1, 3, 13 + splines.count + NUM_INTERACTIONS)), splines)
    psi = probe.features(points)[0]  # (P, F)
    basis = fourier_basis(phases, harmonics)  # (N, B)
    per_phase = np.linalg.pinv(psi) @ moments.reshape(points.shape[0], -1)  # (F, N·3)
    per_phase = per_phase.reshape(psi.shape[1], phases.size, 3)
    coefficients = np.einsum("bn,fni->bif", np.linalg.pinv(basis), per_phase)
    moment_map = MomentMap(coefficients, splines)
    predicted = np.stack([moment_map.moment(phases, np.tile(x, (phases.size, 1))) for x in points])
    residual = moments - predicted
    stats = {
        "samples": int(moments.shape[0] * moments.shape[1]),
        "harmonics": int(harmonics),
        "rank": int(np.linalg.matrix_rank(psi) * np.linalg.matrix_rank(basis)),
        "unknowns": int(coefficients.shape[0] * coefficients.shape[2]),
        "rms_residual_Nm": np.sqrt(np.mean(residual**2, axis=(0, 1))).tolist(),
        "rms_moment_Nm": np.sqrt(np.mean(moments**2, axis=(0, 1))).tolist(),
    }
    return moment_map, stats
