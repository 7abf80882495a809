"""The collocation controller's prediction model F(Y, Ω, φ) (paper Section IV, eqs. 3 and 5).

State (17), SI units, angles in radians:

    Y = [L (6), L̇ (6), roll, pitch, ω_B (3)]

L are the six regulator lengths in the order [left L3b, L5a, L5b, right L3b, L5a, L5b] (metres), L̇ their
rates (m/s), roll and pitch are Drake's RollPitchYaw angles of R_WB (R_WB = Rz(yaw)·Ry(pitch)·Rx(roll); with
B x forward, y left, z up, positive pitch is nose down, so the paper's −10° pitch is nose up), and ω_B is
the body's angular velocity in W expressed in B (rad/s). Yaw does not enter the roll/pitch kinematics or
the moment map, so it is not carried. The input Ω (6) are the commanded regulator lengths (metres).

F has three parts:

(a) The computational structure's response to the regulators, the paper's eq. (3), linear in Y and Ω:
    L̈ = ωn²(Ω − L) − 2ζωn L̇, with ωn and ζ the regulators' servo parameters (from the regulators' config).
(b) The crank phase φ (crank angle θ1, radians), a known function of time φ(t) = φ0 + 2πf t; the
    autonomous form used by DirectCollocation carries it as an 18th state with φ̇ = 2πf.
(c) Rotational rigid-body dynamics about the robot's centre of mass, I ω̇ + ω × Iω = M, with the
    roll/pitch kinematics ṙ = ωx + tan p (sin r ωy + cos r ωz), ṗ = cos r ωy − sin r ωz, I the robot's
    inertia about its CoM in B (mean over a crank cycle), and M the moment map below.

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
squares (:func:`fit_moment_map`) to
moments sampled from the project's full model by ``scripts/identify_prediction_model.py``, which writes
them, with the inertia, the nominal lengths and the fit residuals, to a versioned JSON file
(``models/prediction_model.json``). Nothing in it is hand-tuned; the number of harmonics and the sampling
are recorded in the file.

Evaluation (the controller's hot loop, :meth:`PredictionModel.evaluate`): F for a batch of points with its
Jacobians F_Y, F_Ω, F_φ and, for the SQP's Lagrangian Hessian, the weighted second derivatives ∇²(wᵀF)
over [Y, φ] (:meth:`ModelEvaluation.weighted_hessians`; F is linear in Ω). The coefficients are stored
premultiplied by I⁻¹ (the map gives angular accelerations), the gyroscopic term and its derivatives are
fixed tensors in ω, and what depends on the lengths and the crank angle alone (splines, interaction
monomials and their derivatives, the Fourier maps: :meth:`PredictionModel.length_and_phase_terms`) can be
computed once for all the collocation points of an iteration.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
from pathlib import Path

import numpy as np
import scipy.linalg
from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, ExtractValue, InitializeAutoDiff
from pydrake.systems.framework import LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from aerobat_drake.aero import periodic_lag_response
from aerobat_drake.kinematics import NOMINAL_REGULATOR_LENGTHS, REGULATOR_STROKES

NUM_REGULATORS = 6
NUM_STATES = 17
NUM_MOMENT_INPUTS = 18
"""Entries of x in the moment map: L − L_nom (6), L̇ (6), ω_B (3), v_B − v_B0 (3)."""

LENGTHS = slice(0, 6)
RATES = slice(6, 12)
ROLL = 12
PITCH = 13
OMEGA = slice(14, 17)
STATE_NAMES = tuple(
    [f"{side}_{name}" for side in ("left", "right") for name in ("l3b", "l5a", "l5b")]
    + [f"{side}_{name}_rate" for side in ("left", "right") for name in ("l3b", "l5a", "l5b")]
    + ["roll", "pitch", "wx_B", "wy_B", "wz_B"]
)

FORMAT_VERSION = 2
DEFAULT_MODEL_FILE = Path(__file__).parent / "models" / "prediction_model.json"

LENGTHS_NOMINAL = np.concatenate([NOMINAL_REGULATOR_LENGTHS, NOMINAL_REGULATOR_LENGTHS])
"""Nominal regulator lengths, metres, in the order of L."""
LENGTHS_MIN = np.array([s.minimum for s in REGULATOR_STROKES] * 2)
"""Lower stroke limits, metres, in the order of L."""
LENGTHS_MAX = np.array([s.maximum for s in REGULATOR_STROKES] * 2)
"""Upper stroke limits, metres, in the order of L."""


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
_COLUMNS = np.arange(NUM_REGULATORS)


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


@dataclasses.dataclass(frozen=True)
class PredictionModel:
    """F(Y, Ω, φ) of the module docstring. Build it with :meth:`load` (identified data + servo parameters)."""

    moment_map: MomentMap
    inertia: np.ndarray
    """I, the robot's inertia about its CoM, expressed in B, kg·m² (3×3, mean over a crank cycle)."""
    natural_frequency: float
    """ωn of the regulator servo, rad/s."""
    damping_ratio: float
    """ζ of the regulator servo."""
    crank_frequency: float
    """f, flapping (crank) frequency, Hz."""
    lengths_nominal: np.ndarray = dataclasses.field(default_factory=lambda: LENGTHS_NOMINAL.copy())
    """L_nom, metres (6)."""
    air_velocity_nominal: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
    """v_B0, the body's air-relative velocity in B at which the map was identified, m/s."""
    lengths_min: np.ndarray = dataclasses.field(default_factory=lambda: LENGTHS_MIN.copy())
    """Lower stroke limits of L and Ω, metres (6)."""
    lengths_max: np.ndarray = dataclasses.field(default_factory=lambda: LENGTHS_MAX.copy())
    """Upper stroke limits of L and Ω, metres (6)."""
    crank_angle_initial: float = -math.pi / 2
    """φ0 of φ(t) = φ0 + 2πf t, rad (the generator's crank angle at t = 0)."""
    metadata: dict = dataclasses.field(default_factory=dict, compare=False)
    """Provenance and fit statistics from the data file."""

    def __post_init__(self):
        inertia = np.asarray(self.inertia, dtype=float)
        if inertia.shape != (3, 3) or not np.allclose(inertia, inertia.T) or np.any(np.linalg.eigvalsh(inertia) <= 0):
            raise ValueError(f"inertia must be a symmetric positive-definite 3×3 matrix, got {inertia.tolist()}")
        for name in ("natural_frequency", "damping_ratio", "crank_frequency"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} = {value!r} must be a finite number > 0")
        object.__setattr__(self, "inertia", inertia)
        object.__setattr__(self, "_inertia_inverse", np.linalg.inv(inertia))
        wn, zeta = self.natural_frequency, self.damping_ratio
        constant = np.zeros((NUM_STATES, NUM_STATES))
        constant[LENGTHS, RATES] = np.eye(6)
        constant[RATES, LENGTHS] = -wn**2 * np.eye(6)
        constant[RATES, RATES] = -2 * zeta * wn * np.eye(6)
        constant[ROLL, 14] = 1.0
        object.__setattr__(self, "_constant_jacobian", constant)
        command_jacobian = np.zeros((NUM_STATES, NUM_REGULATORS))
        command_jacobian[RATES, :] = wn**2 * np.eye(6)
        command_jacobian.setflags(write=False)
        object.__setattr__(self, "_command_jacobian", command_jacobian)
        # (ω × Iω)_i = Σ_jk G_ijk ω_j ω_k with G_ijk = Σ_m ε_ijm I_mk. −I⁻¹ ∂(ω × Iω)/∂ω = Σ_k ω_k J_k and
        # ∇²(−νᵀ ω × Iω) = Σ_i ν_i K_i (ν = I⁻¹ w): J and K as (3, 9) maps of ω and of w.
        levi_civita = np.zeros((3, 3, 3))
        for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
            levi_civita[i, j, k], levi_civita[i, k, j] = 1.0, -1.0
        g = np.einsum("ijm,mk->ijk", levi_civita, inertia)
        symmetric = g + np.swapaxes(g, 1, 2)  # ∂²(ω × Iω)_i/∂ω_j∂ω_k
        inverse = np.linalg.inv(inertia)
        object.__setattr__(self, "_gyro_jacobian",
                           -np.einsum("ai,ijk->kaj", inverse, symmetric).reshape(3, 9))
        object.__setattr__(self, "_gyro_hessian", -np.einsum("wi,ijk->wjk", inverse, symmetric).reshape(3, 9))
        # I⁻¹ C_k: the moment map's coefficients as angular accelerations, flattened as in MomentMap._flat.
        coefficients = np.einsum("ij,kjf->kif", np.linalg.inv(inertia), self.moment_map.coefficients)
        object.__setattr__(self, "_accel_flat", coefficients.reshape(coefficients.shape[0], -1))
        owner = self.moment_map.splines.owner
        object.__setattr__(self, "_spline_owner", (owner[:, None] == np.arange(6)[None, :]).astype(float))
        object.__setattr__(self, "lengths_nominal", np.asarray(self.lengths_nominal, dtype=float).reshape(6))
        object.__setattr__(self, "air_velocity_nominal", np.asarray(self.air_velocity_nominal, dtype=float).reshape(3))
        for name in ("lengths_min", "lengths_max"):
            object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=float).reshape(6))
        if not np.all(self.lengths_min < self.lengths_max):
            raise ValueError(f"stroke limits must satisfy min < max, got {self.lengths_min} and {self.lengths_max}")

    @property
    def phase_rate(self) -> float:
        """φ̇ = 2πf, rad/s."""
        return 2 * math.pi * self.crank_frequency

    # ---- batched float evaluation (the controller's hot loop) ----

    def derivatives(self, y, command, phase, air_velocity_B=None) -> np.ndarray:
        """F for a batch: y (N, 17), command Ω (N, 6) m, phase (N,) rad, air_velocity_B (3,) m/s → (N, 17)."""
        return self.evaluate(y, command, phase, air_velocity_B, order=0).f

    def derivatives_and_jacobians(self, y, command, phase, air_velocity_B=None, jacobians: bool = True):
        """F and its partial derivatives for a batch of points.

        Returns:
            (F, F_Y, F_Ω, F_φ): (N, 17), (N, 17, 17), (17, 6) (constant), (N, 17); the last three are None
            when `jacobians` is False.
        """
        e = self.evaluate(y, command, phase, air_velocity_B, order=1 if jacobians else 0)
        return e.f, e.fy, e.fu, e.fphi

    def weighted_hessians(self, y, command, phase, weights, air_velocity_B=None) -> np.ndarray:
        """∇²(wᵀF) with respect to [Y, φ] at each point of a batch, for weights w (N, 17): (N, 18, 18)
        (see :meth:`ModelEvaluation.weighted_hessians`)."""
        return self.evaluate(y, command, phase, air_velocity_B, order=2).weighted_hessians(weights)

    def length_and_phase_terms(self, lengths, phase, order: int = 1) -> "LengthAndPhaseTerms":
        """The parts of F that depend on the regulator lengths L (N, 6) m and the crank angle φ (N,) rad alone
        (the length features with their derivatives, the crank-angle maps), for :meth:`evaluate`."""
        d = np.atleast_2d(np.asarray(lengths, dtype=float)) - self.lengths_nominal
        phase = np.atleast_1d(np.asarray(phase, dtype=float))
        splines = self.moment_map.splines
        bases = fourier_bases(phase, self.moment_map.harmonics, order)
        matrices = (bases.reshape(-1, bases.shape[2]) @ self._accel_flat).reshape(order + 1, phase.size, 3, -1)
        return LengthAndPhaseTerms(splines.evaluate(d, order == 2), interactions(d, splines.interaction_limits, order == 2),
                                   matrices)

    def evaluate(self, y, command, phase, air_velocity_B=None, order: int = 1,
                 terms: "LengthAndPhaseTerms | None" = None) -> "ModelEvaluation":
        """F at a batch of points, with its first derivatives if `order` ≥ 1 and what its second derivatives
        need if `order` = 2: y (N, 17), command Ω (N, 6) m, phase (N,) rad, air_velocity_B (3,) m/s.
        `terms`: :meth:`length_and_phase_terms` of these points' lengths and phases, if already known."""
        y = np.atleast_2d(np.asarray(y, dtype=float))
        command = np.atleast_2d(np.asarray(command, dtype=float))
        phase = np.atleast_1d(np.asarray(phase, dtype=float))
        v = self.air_velocity_nominal if air_velocity_B is None else np.asarray(air_velocity_B, dtype=float)
        n = y.shape[0]
        if terms is None:
            terms = self.length_and_phase_terms(y[:, LENGTHS], phase, order)
        spline_terms, interaction_terms, matrices = terms.splines, terms.interactions, terms.matrices
        wn, zeta = self.natural_frequency, self.damping_ratio
        w = y[:, OMEGA]
        (sr, sp), (cr, cp) = np.sin(y[:, ROLL:PITCH + 1]).T, np.cos(y[:, ROLL:PITCH + 1]).T
        tp = sp / cp
        a = sr * w[:, 1] + cr * w[:, 2]
        b = cr * w[:, 1] - sr * w[:, 2]
        splines = self.moment_map.splines
        psi = np.empty((n, self.moment_map.num_features))
        psi[:, 0] = 1.0
        nl = splines.count
        r0 = 1 + nl + NUM_INTERACTIONS
        psi[:, 1:1 + nl] = spline_terms[0]
        psi[:, 1 + nl:r0] = interaction_terms[0]
        psi[:, r0:r0 + 6] = y[:, RATES]
        psi[:, r0 + 6:r0 + 9] = w
        psi[:, r0 + 9:r0 + 12] = v - self.air_velocity_nominal
        # −I⁻¹ ∂(ω × Iω)/∂ω, linear in ω; −I⁻¹ ω × Iω is half of it times ω (a quadratic form).
        gyro_jacobian = (w @ self._gyro_jacobian).reshape(n, 3, 3)

        f = np.empty((n, NUM_STATES))
        f[:, LENGTHS] = y[:, RATES]
        f[:, RATES] = wn**2 * (command - y[:, LENGTHS]) - 2 * zeta * wn * y[:, RATES]
        f[:, ROLL] = w[:, 0] + tp * a
        f[:, PITCH] = b
        f[:, OMEGA] = (matrices[0] @ psi[:, :, None] + 0.5 * gyro_jacobian @ w[:, :, None])[:, :, 0]
        evaluation = ModelEvaluation(self, f, y, phase, psi, matrices, spline_terms, interaction_terms,
                                     (sr, cr, tp, 1.0 / cp**2, a, b))
        if order == 0:
            return evaluation
        fy = np.repeat(self._constant_jacobian[None], n, axis=0)
        fy[:, ROLL, ROLL] = tp * b
        fy[:, ROLL, PITCH] = a / cp**2
        fy[:, ROLL, 15] = tp * sr
        fy[:, ROLL, 16] = tp * cr
        fy[:, PITCH, ROLL] = -a
        fy[:, PITCH, 15] = cr
        fy[:, PITCH, 16] = -sr
        # ∂ω̇/∂[d, L̇, ω]: the splines' slopes summed per regulator, the interactions, the linear gains, and
        # the gyroscopic term.
        m = matrices[0]
        fy[:, OMEGA, LENGTHS] = ((m[:, :, 1:1 + nl] * spline_terms[1][:, None, :]) @ self._spline_owner
                                 + m[:, :, 1 + nl:r0] @ interaction_terms[1])
        fy[:, OMEGA, RATES] = m[:, :, r0:r0 + 6]
        fy[:, OMEGA, OMEGA] = m[:, :, r0 + 6:r0 + 9] + gyro_jacobian
        evaluation.fy = fy
        evaluation.fu = self._command_jacobian
        fphi = np.zeros((n, NUM_STATES))
        fphi[:, OMEGA] = (matrices[1] @ psi[:, :, None])[:, :, 0]
        evaluation.fphi = fphi
        return evaluation

    # ---- any scalar type (the DirectCollocation reference, symbolic checks) ----

    def derivatives_generic(self, y, command, phase, air_velocity_B=None):
        """F at one point with any scalar type (float, AutoDiffXd, Expression): a length-17 array."""
        y = np.asarray(y)
        command = np.asarray(command)
        v = self.air_velocity_nominal if air_velocity_B is None else np.asarray(air_velocity_B)
        wn, zeta = self.natural_frequency, self.damping_ratio
        lengths, rates = y[LENGTHS], y[RATES]
        roll, pitch = y[ROLL], y[PITCH]
        w = y[OMEGA]
        sr, cr = np.sin(roll), np.cos(roll)
        x = np.concatenate([lengths - self.lengths_nominal, rates, w, v - self.air_velocity_nominal])
        moment = self.moment_map.moment_generic(phase, x)
        iw = self.inertia @ w
        gyro = np.array([w[1] * iw[2] - w[2] * iw[1], w[2] * iw[0] - w[0] * iw[2], w[0] * iw[1] - w[1] * iw[0]])
        return np.concatenate([
            rates,
            wn**2 * (command - lengths) - 2 * zeta * wn * rates,
            [w[0] + np.tan(pitch) * (sr * w[1] + cr * w[2]), cr * w[1] - sr * w[2]],
            self._inertia_inverse @ (moment - gyro),
        ])

    # ---- the data file ----

    def to_json(self, path: str | Path, metadata: dict | None = None) -> None:
        """Writes the identified part (moment map, inertia, nominal point) atomically to `path`.

        The servo parameters and the crank frequency are not written: they belong to the regulators'
        and the generator's configs and are supplied by :meth:`load`.
        """
        data = {
            "format_version": FORMAT_VERSION,
            "state": list(STATE_NAMES),
            "moment_features": ["1", "cardinal splines of L - L_nom at length_levels_m (levels != 0)",
                                "L_dot (6), m/s", "w_B (3), rad/s", "v_B - v_B0 (3), m/s"],
            "harmonics": self.moment_map.harmonics,
            "inertia_B_kgm2": self.inertia.tolist(),
            "lengths_nominal_m": self.lengths_nominal.tolist(),
            "air_velocity_nominal_B_mps": self.air_velocity_nominal.tolist(),
            "length_levels_m": [lv.tolist() for lv in self.moment_map.splines.levels],
            "interaction_limits_m": (None if self.moment_map.splines.interaction_limits is None
                                     else self.moment_map.splines.interaction_limits.tolist()),
            "moment_map_coefficients": self.moment_map.coefficients.tolist(),
            "metadata": metadata if metadata is not None else self.metadata,
        }
        path = Path(path)
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text(json.dumps(data, indent=1) + "\n")
        tmp.replace(path)

    @classmethod
    def load(cls, path: str | Path = DEFAULT_MODEL_FILE, regulators=None, generator=None) -> "PredictionModel":
        """Reads an identified model and completes it from the regulators' and the generator's configs.

        Args:
            path: the data file written by scripts/identify_prediction_model.py.
            regulators: a RegulatorConfig (ωn, ζ, strokes); the default config if None.
            generator: a GeneratorConfig (frequency, initial crank angle); the default config if None.

        Raises:
            FileNotFoundError, ValueError: a missing file, an unknown format version or malformed arrays
            (the message names the file and the field).
        """
        from aerobat_drake.generator import GeneratorConfig
        from aerobat_drake.regulators import RegulatorConfig

        regulators = RegulatorConfig() if regulators is None else regulators
        generator = GeneratorConfig() if generator is None else generator
        path = Path(path)
        if not path.exists():
            raise FileNotFoundError(f"{path}: no identified prediction model; run scripts/identify_prediction_model.py")
        data = json.loads(path.read_text())
        if data.get("format_version") != FORMAT_VERSION:
            raise ValueError(f"{path}: format_version = {data.get('format_version')!r}, expected {FORMAT_VERSION}")
        lower, upper = regulators.stroke_limits()
        try:
            return cls(
                moment_map=MomentMap(np.array(data["moment_map_coefficients"]),
                                     LengthSplines(tuple(np.array(lv) for lv in data["length_levels_m"]),
                                                   data.get("interaction_limits_m"))),
                inertia=np.array(data["inertia_B_kgm2"]),
                natural_frequency=regulators.natural_frequency,
                damping_ratio=regulators.damping_ratio,
                crank_frequency=generator.frequency,
                lengths_nominal=np.array(data["lengths_nominal_m"]),
                air_velocity_nominal=np.array(data["air_velocity_nominal_B_mps"]),
                lengths_min=lower,
                lengths_max=upper,
                crank_angle_initial=generator.initial_crank_angle,
                metadata=data.get("metadata", {}),
            )
        except (KeyError, ValueError) as e:
            raise ValueError(f"{path}: malformed prediction model: {e}") from e


@dataclasses.dataclass
class LengthAndPhaseTerms:
    """What F needs of the regulator lengths and the crank angle of a batch of points
    (:meth:`PredictionModel.length_and_phase_terms`)."""

    splines: tuple
    """The length splines' values, slopes (and curvatures), each (N, count)."""
    interactions: tuple
    """The interaction monomials' values, slopes (and curvatures)."""
    matrices: np.ndarray
    """I⁻¹ Σ_k b_k⁽ʲ⁾(φ) C_k, the angular-acceleration map and its crank-angle derivatives: (order + 1, N, 3, F)."""

    def rows(self, index) -> "LengthAndPhaseTerms":
        """The terms of the points `index` (a slice or index array)."""
        return LengthAndPhaseTerms(tuple(a[index] for a in self.splines), tuple(a[index] for a in self.interactions),
                                   self.matrices[:, index])


class ModelEvaluation:
    """F(Y, Ω, φ) at a batch of N points (:meth:`PredictionModel.evaluate`): `f` (N, 17) and, if evaluated
    with order ≥ 1, `fy` (N, 17, 17), `fu` (17, 6) and `fphi` (N, 17); with order 2, the weighted Hessians."""

    def __init__(self, model, f, y, phase, psi, matrices, spline_terms, interaction_terms, trig):
        self.model, self.f, self.y, self.phase, self.psi = model, f, y, phase, psi
        self.fy = self.fu = self.fphi = None
        self._matrices, self._splines, self._interactions, self._trig = matrices, spline_terms, interaction_terms, trig

    def weighted_hessians(self, weights) -> np.ndarray:
        """∇²(wᵀF) with respect to [Y, φ] at each point, for weights w (N, 17): (N, 18, 18).

        F is linear in Ω, so these are all of its second derivatives. Used for the Hessian of the
        collocation program's Lagrangian (the weights are then multipliers of the defects).
        """
        if self._matrices.shape[0] < 3:
            raise ValueError("weighted_hessians needs an evaluation of order 2")
        model = self.model
        weights = np.atleast_2d(np.asarray(weights, dtype=float))
        n = self.f.shape[0]
        sr, cr, tp, sec2, a, b = self._trig
        mr, mp = weights[:, ROLL], weights[:, PITCH]
        hessian = np.zeros((n, NUM_STATES + 1, NUM_STATES + 1))
        # ṙ = ωx + tan p (sin r ωy + cos r ωz), ṗ = cos r ωy − sin r ωz.
        upper = ((ROLL, ROLL, -mr * tp * a - mp * b), (ROLL, PITCH, mr * b * sec2),
                 (ROLL, 15, mr * tp * cr - mp * sr), (ROLL, 16, -mr * tp * sr - mp * cr),
                 (PITCH, PITCH, 2 * mr * a * sec2 * tp), (PITCH, 15, mr * sr * sec2), (PITCH, 16, mr * cr * sec2))
        # ω̇ = I⁻¹M(φ, x) − I⁻¹(ω × Iω): w_ωᵀ I⁻¹ M = aᵀψ with a = (I⁻¹M)ᵀ w_ω; the gyroscopic term's
        # Hessian is linear in w_ω (PredictionModel._gyro_hessian).
        a0, a1, a2 = np.einsum("ni,knif->knf", weights[:, OMEGA], self._matrices)
        spline_slopes, spline_curvatures = self._splines[1], self._splines[2]
        product_slopes, product_curvatures = self._interactions[1], self._interactions[2]
        nl = model.moment_map.splines.count
        r0 = 1 + nl + NUM_INTERACTIONS
        owner = model._spline_owner
        lengths = np.einsum("nm,nmjl->njl", a0[:, 1 + nl:r0], product_curvatures)
        lengths[:, _COLUMNS, _COLUMNS] += (a0[:, 1:1 + nl] * spline_curvatures) @ owner
        hessian[:, LENGTHS, LENGTHS] = lengths
        phi = NUM_STATES
        hessian[:, phi, phi] = np.einsum("nf,nf->n", a2, self.psi)
        hessian[:, phi, LENGTHS] = ((a1[:, 1:1 + nl] * spline_slopes) @ owner
                                    + np.einsum("nm,nmj->nj", a1[:, 1 + nl:r0], product_slopes))
        hessian[:, phi, RATES] = a1[:, r0:r0 + 6]
        hessian[:, phi, OMEGA] = a1[:, r0 + 6:r0 + 9]
        hessian[:, :phi, phi] = hessian[:, phi, :phi]
        hessian[:, OMEGA, OMEGA] = (weights[:, OMEGA] @ model._gyro_hessian).reshape(n, 3, 3)
        for i, j, value in upper:
            hessian[:, i, j] += value
            if i != j:
                hessian[:, j, i] += value
        return hessian


@TemplateSystem.define("PredictionSystem_")
def PredictionSystem_(T):
    """The prediction model as an autonomous continuous system (double and AutoDiffXd; the AutoDiffXd
    derivatives carry the analytic Jacobians of :meth:`PredictionModel.derivatives_and_jacobians`).

    State (18): [Y (17), φ (crank angle, rad)] with φ̇ = 2πf. Input port `regulator_command`: Ω (6), m.
    Output port `state`: the state (18). The air-relative velocity v_B is fixed at construction (m/s, B).
    """

    class Impl(LeafSystem_[T]):
        def _construct(self, model: PredictionModel, air_velocity_B=None, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.model = model
            self.air_velocity_B = (model.air_velocity_nominal if air_velocity_B is None
                                   else np.asarray(air_velocity_B, dtype=float))
            self.DeclareContinuousState(NUM_STATES + 1)
            self.command_input = self.DeclareVectorInputPort("regulator_command", NUM_REGULATORS)
            self.state_output = self.DeclareVectorOutputPort(
                "state", NUM_STATES + 1, self._copy_state, prerequisites_of_calc={self.all_state_ticket()})

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.model, other.air_velocity_B, converter=converter)

        def DoCalcTimeDerivatives(self, context, derivatives):
            x = context.get_continuous_state_vector().CopyToVector()
            command = self.command_input.Eval(context)
            if T == AutoDiffXd:
                f = self._autodiff_derivatives(x, command)
            else:
                f = self.model.derivatives_generic(x[:NUM_STATES], command, x[NUM_STATES], self.air_velocity_B)
            derivatives.get_mutable_vector().SetFromVector(np.concatenate([f, [self.model.phase_rate]]))

        def _autodiff_derivatives(self, x, command):
            """F with its gradient from the analytic Jacobians (chain rule through x's and Ω's derivatives)."""
            xv, uv = ExtractValue(x).ravel(), ExtractValue(command).ravel()
            gx, gu = ExtractGradient(x), ExtractGradient(command)
            f, fy, fu, fphi = self.model.derivatives_and_jacobians(xv[None, :NUM_STATES], uv[None], [xv[NUM_STATES]],
                                                                   self.air_velocity_B)
            gradient = np.column_stack([fy[0], fphi[0]]) @ gx if gx.size else np.zeros((NUM_STATES, 0))
            if gu.size:
                gradient = gradient + fu @ gu if gradient.size else fu @ gu
            return InitializeAutoDiff(f[0], gradient).ravel()

        def _copy_state(self, context, output):
            output.SetFromVector(context.get_continuous_state_vector().CopyToVector())

    return Impl


PredictionSystem = PredictionSystem_[None]
"""The prediction model as a double-valued system (see :func:`PredictionSystem_`)."""


# ---- identification from the full model (kinematics + plant + indicial aerodynamics) ----

@dataclasses.dataclass
class IdentificationConfig:
    """Settings of :func:`identify` (SI units, radians)."""

    forward_speed: float = 2.0
    """Level flight speed relative to still air at the trim point, m/s."""
    pitch: float = math.radians(-10.0)
    """Body pitch at the trim point, rad (the paper's −10° reference: nose up)."""
    samples_per_cycle: int = 120
    """Time samples of one crank cycle (the periodic lag solution uses the trapezoidal rule on them)."""
    harmonics: int = 12
    """K, harmonics of the crank angle in the moment map (the regulators' effect on the moment changes
    sharply within a cycle: at K = 6 the fit leaves 20–30 % of the roll and yaw response)."""
    steps: list[float] = dataclasses.field(default_factory=lambda: [5e-4] * 6 + [0.02] * 6 + [0.5] * 3 + [0.2] * 3)
    """Central-difference steps of x = [L − L_nom (m), L̇ (m/s), ω_B (rad/s), v_B − v_B0 (m/s)]."""
    stroke_fractions: list[float] = dataclasses.field(default_factory=lambda: [0.02, 0.15, 0.35, 0.6, 0.8, 0.98])
    """Each regulator alone is also set to these fractions of its stroke (the spline levels)."""
    regulator_lengths: list[float] = dataclasses.field(default_factory=list)
    """L_nom, the regulator lengths the map is expanded about (m): empty for the linkage's nominal lengths,
    3 values for both wings alike (a symmetric trim), or all 6."""
    joint_reach: float = 0.15
    """The three regulators of each wing are also set together to every combination of {−r, 0, +r} of the
    way from nominal to each end of their strokes that moves at least two of them (20 per wing, for the
    interaction terms). The interactions are fitted near nominal: a reach of 0.4 halves the accuracy
    there (tested at 1–1.5 mm) for little gain farther out."""

    def validate(self, path: str) -> None:
        from aerobat_drake.config import check_length, check_positive, check_range

        check_positive(f"{path}.forward_speed", self.forward_speed)
        check_range(f"{path}.pitch", self.pitch, -math.pi / 3, math.pi / 3)
        if not (isinstance(self.samples_per_cycle, int) and self.samples_per_cycle >= 24):
            raise ValueError(f"{path}.samples_per_cycle = {self.samples_per_cycle!r} is invalid: must be an integer >= 24")
        if not (isinstance(self.harmonics, int) and 0 <= 2 * self.harmonics + 1 <= self.samples_per_cycle):
            raise ValueError(f"{path}.harmonics = {self.harmonics!r} is invalid: must be an integer with "
                             f"2K + 1 <= samples_per_cycle")
        check_length(f"{path}.steps", self.steps, NUM_MOMENT_INPUTS)
        for i, s in enumerate(self.steps):
            check_positive(f"{path}.steps[{i}]", s)
        for i, f in enumerate(self.stroke_fractions):
            check_range(f"{path}.stroke_fractions[{i}]", f, 0.0, 1.0)
        check_range(f"{path}.joint_reach", self.joint_reach, 0.0, 1.0)
        if len(self.regulator_lengths) not in (0, 3, 6):
            raise ValueError(f"{path}.regulator_lengths = {self.regulator_lengths!r} is invalid: give 0, 3 or 6 lengths")
        for i, (value, low, high) in enumerate(zip(self.lengths_nominal(), LENGTHS_MIN, LENGTHS_MAX)):
            check_range(f"{path}.regulator_lengths (as L[{i}])", value, low, high)

    def lengths_nominal(self) -> np.ndarray:
        """L_nom (6), m."""
        lengths = np.asarray(self.regulator_lengths, dtype=float)
        if lengths.size == 0:
            return LENGTHS_NOMINAL.copy()
        return np.concatenate([lengths, lengths]) if lengths.size == 3 else lengths


class FullModelMoments:
    """The full model's moment about the robot's CoM over one crank cycle in a prescribed, periodic motion.

    The plant (plant.py) places every body for a crank angle φ, the regulator lengths L and rates L̇
    (`AerobatPlant.set_posture`) and the body's attitude and spatial velocity; `IndicialAero` (aero.py)
    gives the moment about the CoM of all bodies, in B. The Wagner lag states obey the linear
    time-periodic ξ̇ = A_ξ(t) ξ + B_ξ(t) y1(t) along the motion; their periodic solution ξ(0) = ξ(T) is
    found exactly for the trapezoidal discretisation on the samples (monodromy), so each moment is the
    periodic steady state of the flow, not a transient.
    """

    def __init__(self, regulators=None, generator=None, plant_config=None, aero_config=None,
                 config: IdentificationConfig | None = None):
        from pydrake.systems.framework import DiagramBuilder

        from aerobat_drake.aero import AeroConfig, add_indicial_aero
        from aerobat_drake.generator import GeneratorConfig
        from aerobat_drake.plant import PlantConfig, add_aerobat
        from aerobat_drake.regulators import RegulatorConfig

        self.config = config if config is not None else IdentificationConfig()
        self.config.validate("identification")
        self.regulators = regulators if regulators is not None else RegulatorConfig()
        self.generator = generator if generator is not None else GeneratorConfig()
        builder = DiagramBuilder()
        self.aerobat = add_aerobat(builder, plant_config if plant_config is not None else PlantConfig())
        self.aero = add_indicial_aero(builder, self.aerobat.plant,
                                      aero_config if aero_config is not None else AeroConfig(), connect_forces=False)
        self.diagram = builder.Build()
        self._context = self.diagram.CreateDefaultContext()
        self._plant_context = self.aerobat.plant.GetMyMutableContextFromRoot(self._context)
        self._aero_context = self.aero.GetMyMutableContextFromRoot(self._context)
        n = self.config.samples_per_cycle
        self.period = 1.0 / self.generator.frequency
        self.times = self.period * np.arange(n) / n
        self.phases = self.generator.initial_crank_angle + self.generator.crank_rate * self.times
        from pydrake.math import RollPitchYaw

        self.R_WB = RollPitchYaw(0.0, self.config.pitch, 0.0).ToRotationMatrix()
        self.air_velocity_nominal = self.R_WB.inverse() @ np.array([self.config.forward_speed, 0.0, 0.0])
        self.lengths_nominal = self.config.lengths_nominal()
        self._posture_cache: dict[tuple, list] = {}
        self._rate_columns = None

    def _postures(self, lengths) -> list[tuple[np.ndarray, np.ndarray]]:
        """(q, v) of the plant at each sample for lengths L held (L̇ = 0), cached."""
        key = tuple(np.round(np.asarray(lengths, dtype=float), 12))
        if key not in self._posture_cache:
            plant, context = self.aerobat.plant, self._plant_context
            out = []
            for phase in self.phases:
                self.aerobat.set_posture(context, phase, lengths, self.generator.crank_rate, np.zeros(6))
                out.append((plant.GetPositions(context).copy(), plant.GetVelocities(context).copy()))
            self._posture_cache[key] = out
        return self._posture_cache[key]

    def _length_rate_columns(self) -> np.ndarray:
        """∂v/∂L̇_j at each nominal-length sample: (samples, nv, 6) (v is linear in the rates)."""
        if self._rate_columns is None:
            plant, context = self.aerobat.plant, self._plant_context
            cols = np.zeros((len(self.phases), plant.num_velocities(), 6))
            for k, phase in enumerate(self.phases):
                for j in range(6):
                    self.aerobat.set_posture(context, phase, self.lengths_nominal, 0.0, np.eye(6)[j])
                    cols[k, :, j] = plant.GetVelocities(context)
            body_dofs = self._body_velocity_indices()
            cols[:, body_dofs, :] = 0.0
            self._rate_columns = cols
        return self._rate_columns

    def _body_velocity_indices(self) -> list[int]:
        body = self.aerobat.body
        start = body.floating_velocities_start_in_v() if body.is_floating_base_body() else 0
        return list(range(start, start + 6)) if body.is_floating_base_body() else []

    def inertia(self) -> np.ndarray:
        """The robot's rotational inertia about its CoM in B, mean over the nominal cycle, kg·m²."""
        plant, context = self.aerobat.plant, self._plant_context
        body = self.aerobat.body
        bodies = [plant.get_body(i).index() for i in plant.GetBodyIndices(self.aerobat.model_instance)]
        total = np.zeros((3, 3))
        for q, _ in self._postures(self.lengths_nominal):
            plant.SetPositions(context, q)
            M_BBo_B = plant.CalcSpatialInertia(context, body.body_frame(), bodies)
            total += M_BBo_B.Shift(M_BBo_B.get_com()).CalcRotationalInertia().CopyToFullMatrix3()
        return total / len(self.phases)

    def cycle_moments(self, x) -> np.ndarray:
        """The periodic moment over one cycle (samples, 3), N·m, for fixed moment-map inputs x (18)."""
        from pydrake.math import RigidTransform
        from pydrake.multibody.math import SpatialVelocity

        x = np.asarray(x, dtype=float)
        plant, pc, ac, aero = self.aerobat.plant, self._plant_context, self._aero_context, self.aero
        lengths = self.lengths_nominal_for(x)
        postures = self._postures(lengths)
        rate_columns = self._length_rate_columns() if np.any(x[6:12]) else None
        R = self.R_WB.matrix()
        X_WB = RigidTransform(self.R_WB, np.zeros(3))
        V_WB = SpatialVelocity(R @ x[12:15], R @ (self.air_velocity_nominal + x[15:18]))
        n = len(self.phases)
        nx = aero.num_continuous_states()
        A, forcing = np.zeros((n, nx, nx)), np.zeros((n, nx))

        def set_sample(k):
            q, v = postures[k]
            if rate_columns is not None:
                v = v + rate_columns[k] @ x[6:12]
            plant.SetPositions(pc, q)
            plant.SetVelocities(pc, v)
            self.aerobat.set_body_state(pc, X_WB, V_WB)

        for k in range(n):
            set_sample(k)
            ss = aero.state_space(ac)
            A[k], forcing[k] = ss.A, ss.B @ ss.y1
        xi = periodic_lag_response(A, forcing, self.period / n)
        moments = np.zeros((n, 3))
        for k in range(n):
            set_sample(k)
            ac.SetContinuousState(xi[k])
            moments[k] = aero.get_total_moment_output_port().Eval(ac)
        return moments

    def lengths_nominal_for(self, x) -> np.ndarray:
        """L = L_nom + d for moment-map inputs x, m."""
        return self.lengths_nominal + np.asarray(x)[0:6]

    def samples(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(points (P, 18), moments (P, samples, 3)): the periodic moment over the cycle (at `phases`) of
        every point of :func:`sample_points` (105 cycles by default)."""
        points = np.array(sample_points(self.config, self.regulators.stroke_limits(), self.lengths_nominal))
        return points, np.stack([self.cycle_moments(x) for x in points])


def length_levels(config: IdentificationConfig, strokes=(LENGTHS_MIN, LENGTHS_MAX), nominal=None) -> tuple:
    """Levels of d = L − L_nom per regulator (m): 0, ± the central-difference step, and the configured
    fractions of the stroke, dropping stroke levels within half a step of another level."""
    lower, upper = strokes
    nominal = config.lengths_nominal() if nominal is None else np.asarray(nominal, dtype=float)
    out = []
    for j in range(NUM_REGULATORS):
        step = config.steps[j]
        levels = [-step, 0.0, step]
        for f in config.stroke_fractions:
            d = lower[j] + f * (upper[j] - lower[j]) - nominal[j]
            if min(abs(d - v) for v in levels) > 0.5 * step:
                levels.append(d)
        out.append(np.array(sorted(levels)))
    return tuple(out)


def interaction_limits(config: IdentificationConfig, strokes=(LENGTHS_MIN, LENGTHS_MAX), nominal=None) -> np.ndarray:
    """c = 1.5 × the farthest joint sample of each regulator from nominal (m): the interactions saturate
    beyond the region where they were identified."""
    lower, upper = strokes
    nominal = config.lengths_nominal() if nominal is None else np.asarray(nominal, dtype=float)
    return 1.5 * config.joint_reach * np.maximum(upper - nominal, nominal - lower)


def sample_points(config: IdentificationConfig, strokes=(LENGTHS_MIN, LENGTHS_MAX), nominal=None) -> list[np.ndarray]:
    """The identification's moment-map inputs x: the nominal point, ± each input in turn (central
    differences), each regulator alone at its other :func:`length_levels`, and the regulators of each
    wing together (`joint_reach`)."""
    nominal = config.lengths_nominal() if nominal is None else np.asarray(nominal, dtype=float)
    steps = np.asarray(config.steps, dtype=float)
    points = [np.zeros(NUM_MOMENT_INPUTS)]
    for j in range(NUM_MOMENT_INPUTS):
        for sign in (1.0, -1.0):
            x = np.zeros(NUM_MOMENT_INPUTS)
            x[j] = sign * steps[j]
            points.append(x)
    for j, levels in enumerate(length_levels(config, strokes, nominal)):
        for d in levels:
            if abs(d) > 1.5 * steps[j]:
                x = np.zeros(NUM_MOMENT_INPUTS)
                x[j] = d
                points.append(x)
    lower, upper = strokes
    for w in range(2):
        for signs in itertools.product((-1, 0, 1), repeat=3):
            if sum(1 for sign in signs if sign) < 2:
                continue
            x = np.zeros(NUM_MOMENT_INPUTS)
            for j, sign in zip(range(3 * w, 3 * w + 3), signs):
                end = upper[j] if sign > 0 else lower[j]
                x[j] = config.joint_reach * (end - nominal[j]) if sign else 0.0
            points.append(x)
    return points


def identify(sampler: FullModelMoments | None = None) -> tuple[PredictionModel, dict]:
    """Identifies the prediction model from the full model (deterministic: no random numbers).

    Returns the model (with the regulators' and the generator's parameters) and the metadata written to
    the data file: settings, fit statistics and the one-cycle validation error
    (:func:`validation_error`).
    """
    sampler = sampler if sampler is not None else FullModelMoments()
    cfg = sampler.config
    points, moments = sampler.samples()
    strokes = sampler.regulators.stroke_limits()
    nominal = sampler.lengths_nominal
    splines = LengthSplines(length_levels(cfg, strokes, nominal), interaction_limits(cfg, strokes, nominal))
    moment_map, stats = fit_moment_map_on_grid(sampler.phases, points, moments, cfg.harmonics, splines)
    lower, upper = sampler.regulators.stroke_limits()
    model = PredictionModel(
        moment_map=moment_map, inertia=sampler.inertia(), natural_frequency=sampler.regulators.natural_frequency,
        damping_ratio=sampler.regulators.damping_ratio, crank_frequency=sampler.generator.frequency,
        lengths_nominal=nominal, air_velocity_nominal=sampler.air_velocity_nominal, lengths_min=lower,
        lengths_max=upper, crank_angle_initial=sampler.generator.initial_crank_angle)
    lengths = np.clip(nominal + VALIDATION_POINT[0:6], lower, upper)
    validation = validation_error(model, sampler, np.concatenate([lengths - nominal, VALIDATION_POINT[6:]]))
    metadata = {
        "generated_by": "scripts/identify_prediction_model.py",
        "derivation": "central differences of the full model's periodic moment about the CoM at each of "
                      "samples_per_cycle crank angles, least-squares Fourier fit (aerobat_drake.prediction)",
        "settings": dataclasses.asdict(cfg),
        "fit": stats,
        "validation": validation,
    }
    return dataclasses.replace(model, metadata=metadata), metadata


VALIDATION_POINT = np.array([1.5e-3, -0.5e-3, 0.4e-3, 0.6e-3, 0.8e-3, -0.3e-3,
                             0.01, -0.01, 0.005, -0.005, 0.01, 0.0,
                             0.3, -0.2, 0.1, 0.1, 0.0, -0.1])
"""A point off the identification samples (all 18 inputs at once: mm-scale asymmetric lengths, rates,
body rates and a gust), at which the one-cycle moment prediction is checked against the full model."""


def validation_error(model: PredictionModel, sampler: FullModelMoments, x=VALIDATION_POINT) -> dict:
    """One-cycle moment prediction error of `model` against the full model at moment-map inputs x.

    Returns rms error and rms moment per axis (N·m), their ratio, and the error of the cycle mean.
    """
    full = sampler.cycle_moments(x)
    predicted = model.moment_map.moment(sampler.phases, np.tile(np.asarray(x, dtype=float), (len(sampler.phases), 1)))
    error = predicted - full
    rms_error = np.sqrt(np.mean(error**2, axis=0))
    rms_full = np.sqrt(np.mean(full**2, axis=0))
    return {
        "x": np.asarray(x, dtype=float).tolist(),
        "rms_error_Nm": rms_error.tolist(),
        "rms_full_Nm": rms_full.tolist(),
        "relative_rms_error": (rms_error / np.maximum(rms_full, 1e-300)).tolist(),
        "mean_full_Nm": full.mean(axis=0).tolist(),
        "mean_error_Nm": error.mean(axis=0).tolist(),
    }
