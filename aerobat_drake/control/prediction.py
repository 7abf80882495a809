"""The collocation controller's prediction model F(Y, Ω, φ) (paper Section IV, eqs. 3 and 5).

Y and Ω: see :mod:`aerobat_drake.control.state`. F has three parts:

(a) The computational structure's response to the regulators, the paper's eq. (3), linear in Y and Ω:
    L̈ = ωn²(Ω − L) − 2ζωn L̇, with ωn and ζ the regulators' servo parameters (from the regulators' config).
(b) The crank phase φ (crank angle θ1, radians), a known function of time φ(t) = φ0 + 2πf t; the
    autonomous form used by DirectCollocation carries it as an 18th state with φ̇ = 2πf.
(c) Rotational rigid-body dynamics about the robot's centre of mass, I ω̇ + ω × Iω = M, with the
    roll/pitch kinematics ṙ = ωx + tan p (sin r ωy + cos r ωz), ṗ = cos r ωy − sin r ωz, I the robot's
    inertia about its CoM in B (mean over a crank cycle), and M the moment map
    (:mod:`aerobat_drake.control.moment_map`).

Evaluation (the controller's hot loop, :meth:`PredictionModel.evaluate`): F for a batch of points with its
Jacobians F_Y, F_Ω, F_φ and, for the SQP's Lagrangian Hessian, the weighted second derivatives ∇²(wᵀF)
over [Y, φ] (:meth:`ModelEvaluation.weighted_hessians`; F is linear in Ω). The coefficients are stored
premultiplied by I⁻¹ (the map gives angular accelerations), the gyroscopic term and its derivatives are
fixed tensors in ω, and what depends on the lengths and the crank angle alone (splines, interaction
monomials and their derivatives, the Fourier maps: :meth:`PredictionModel.length_and_phase_terms`) can be
computed once for all the collocation points of an iteration.

The identified part (moment map, inertia, nominal point) is read from and written to a versioned JSON
file (``models/prediction_model.json``: :meth:`PredictionModel.load`, :meth:`PredictionModel.to_json`).
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np

from aerobat_drake.control.moment_map import NUM_INTERACTIONS, LengthSplines, MomentMap, fourier_bases, interactions
from aerobat_drake.control.state import (
    LENGTHS,
    LENGTHS_MAX,
    LENGTHS_MIN,
    LENGTHS_NOMINAL,
    NUM_REGULATORS,
    NUM_STATES,
    OMEGA,
    PITCH,
    RATES,
    ROLL,
    STATE_NAMES,
)

FORMAT_VERSION = 2
DEFAULT_MODEL_FILE = Path(__file__).parents[1] / "models" / "prediction_model.json"
_COLUMNS = np.arange(NUM_REGULATORS)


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
            FileNotFoundError: a missing file.
            ValueError: an unknown format version or malformed arrays (the message names the file and the
                field).
        """
        from aerobat_drake.robot.generator import GeneratorConfig
        from aerobat_drake.robot.regulators import RegulatorConfig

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
