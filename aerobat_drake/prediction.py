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

    M(φ, x) = Σ_k b_k(φ) · C_k · [1, x],   x = [L − L_nom (6), L̇ (6), ω_B (3), v_B − v_B0 (3)]

with b(φ) = [1, cos φ, sin φ, …, cos Kφ, sin Kφ] a truncated Fourier basis of K harmonics in the crank
angle, and v_B the body's velocity relative to the air, expressed in B (m/s), v_B0 the identification's
trim value. The coefficients C_k (3 × 19 each) are fitted by least squares (:func:`fit_moment_map`) to
moments sampled from the project's full model by ``scripts/identify_prediction_model.py``, which writes
them, with the inertia, the nominal lengths and the fit residuals, to a versioned JSON file
(``models/prediction_model.json``). Nothing in it is hand-tuned; the number of harmonics and the sampling
are recorded in the file.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
from pydrake.systems.framework import LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from aerobat_drake.kinematics import NOMINAL_REGULATOR_LENGTHS, REGULATOR_STROKES

NUM_REGULATORS = 6
NUM_STATES = 17
NUM_MOMENT_INPUTS = 18
"""Columns of x in the moment map: L − L_nom (6), L̇ (6), ω_B (3), v_B − v_B0 (3)."""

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

FORMAT_VERSION = 1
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


def fourier_basis_derivative(phase, harmonics: int) -> np.ndarray:
    """d b(φ) / dφ, shape (N, 2K+1)."""
    phase = np.atleast_1d(np.asarray(phase, dtype=float))
    k = np.arange(1, harmonics + 1)
    angles = phase[:, None] * k[None, :]
    derivative = np.zeros((phase.size, 2 * harmonics + 1))
    derivative[:, 1::2] = -k * np.sin(angles)
    derivative[:, 2::2] = k * np.cos(angles)
    return derivative


@dataclasses.dataclass(frozen=True)
class MomentMap:
    """M(φ, x) = Σ_k b_k(φ) C_k [1, x]: moment about the robot CoM in B (N·m).

    `coefficients` has shape (2K+1, 3, 1 + NUM_MOMENT_INPUTS); column 0 is M0(φ), columns 1.. the gains
    on x = [L − L_nom, L̇, ω_B, v_B − v_B0] (units N·m per m, per m/s, per rad/s, per m/s).
    """

    coefficients: np.ndarray

    def __post_init__(self):
        c = np.asarray(self.coefficients, dtype=float)
        if c.ndim != 3 or c.shape[0] % 2 != 1 or c.shape[1:] != (3, 1 + NUM_MOMENT_INPUTS):
            raise ValueError(f"moment map coefficients must have shape (2K+1, 3, {1 + NUM_MOMENT_INPUTS}), "
                             f"got {c.shape}")
        if not np.all(np.isfinite(c)):
            raise ValueError("moment map coefficients must be finite")
        object.__setattr__(self, "coefficients", c)
        object.__setattr__(self, "_flat", c.reshape(c.shape[0], -1))

    @property
    def harmonics(self) -> int:
        """K, the number of harmonics of the crank angle."""
        return (self.coefficients.shape[0] - 1) // 2

    def matrices(self, phase) -> np.ndarray:
        """[M0 | G](φ) for each φ: shape (N, 3, 19)."""
        basis = fourier_basis(phase, self.harmonics)
        return (basis @ self._flat).reshape(-1, 3, 1 + NUM_MOMENT_INPUTS)

    def matrices_derivative(self, phase) -> np.ndarray:
        """d[M0 | G]/dφ for each φ: shape (N, 3, 19)."""
        basis = fourier_basis_derivative(phase, self.harmonics)
        return (basis @ self._flat).reshape(-1, 3, 1 + NUM_MOMENT_INPUTS)

    def moment(self, phase, x) -> np.ndarray:
        """M for each (φ, x): x of shape (N, 18), result (N, 3)."""
        x = np.atleast_2d(x)
        m = self.matrices(phase)
        return m[:, :, 0] + np.einsum("nij,nj->ni", m[:, :, 1:], x)

    def moment_generic(self, phase, x):
        """M for one (φ, x) with any scalar type (float, AutoDiffXd, Expression): a length-3 array."""
        k = np.arange(1, self.harmonics + 1)
        basis = np.concatenate([[1.0], np.ravel(np.column_stack([np.cos(k * phase), np.sin(k * phase)]))])
        m = np.tensordot(basis, self.coefficients, axes=(0, 0))
        return m[:, 0] + m[:, 1:] @ np.asarray(x)


def fit_moment_map(phase, x, moment, harmonics: int) -> tuple[MomentMap, dict]:
    """Least-squares fit of a :class:`MomentMap` to sampled moments.

    Args:
        phase: (N,) crank angles, radians.
        x: (N, 18) moment-map inputs [L − L_nom, L̇, ω_B, v_B − v_B0].
        moment: (N, 3) moment about the CoM in B, N·m.
        harmonics: K.

    Returns:
        The map and fit statistics: rms residual and rms moment per axis (N·m), the design matrix's rank
        and condition number (of the column-scaled design matrix).
    """
    phase = np.asarray(phase, dtype=float)
    x = np.asarray(x, dtype=float)
    moment = np.asarray(moment, dtype=float)
    n = phase.size
    if x.shape != (n, NUM_MOMENT_INPUTS) or moment.shape != (n, 3):
        raise ValueError(f"need phase (N,), x (N, {NUM_MOMENT_INPUTS}), moment (N, 3); got "
                         f"{phase.shape}, {x.shape}, {moment.shape}")
    regressors = np.column_stack([np.ones(n), x])
    basis = fourier_basis(phase, harmonics)
    design = (basis[:, :, None] * regressors[:, None, :]).reshape(n, -1)
    scale = np.linalg.norm(design, axis=0)
    scale[scale == 0] = 1.0
    solution, _, rank, singular = np.linalg.lstsq(design / scale, moment, rcond=None)
    solution = solution / scale[:, None]
    coefficients = solution.reshape(2 * harmonics + 1, 1 + NUM_MOMENT_INPUTS, 3).transpose(0, 2, 1)
    residual = moment - design @ solution
    stats = {
        "samples": int(n),
        "harmonics": int(harmonics),
        "rank": int(rank),
        "unknowns": int(design.shape[1]),
        "condition_number": float(singular[0] / singular[-1]) if singular[-1] > 0 else math.inf,
        "rms_residual_Nm": np.sqrt(np.mean(residual**2, axis=0)).tolist(),
        "rms_moment_Nm": np.sqrt(np.mean(moment**2, axis=0)).tolist(),
    }
    return MomentMap(coefficients), stats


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
        object.__setattr__(self, "lengths_nominal", np.asarray(self.lengths_nominal, dtype=float).reshape(6))
        object.__setattr__(self, "air_velocity_nominal", np.asarray(self.air_velocity_nominal, dtype=float).reshape(3))

    @property
    def phase_rate(self) -> float:
        """φ̇ = 2πf, rad/s."""
        return 2 * math.pi * self.crank_frequency

    # ---- batched float evaluation (the controller's hot loop) ----

    def _moment_inputs(self, y: np.ndarray, air_velocity_B: np.ndarray) -> np.ndarray:
        n = y.shape[0]
        x = np.empty((n, NUM_MOMENT_INPUTS))
        x[:, 0:6] = y[:, LENGTHS] - self.lengths_nominal
        x[:, 6:12] = y[:, RATES]
        x[:, 12:15] = y[:, OMEGA]
        x[:, 15:18] = air_velocity_B - self.air_velocity_nominal
        return x

    def derivatives(self, y, command, phase, air_velocity_B=None) -> np.ndarray:
        """F for a batch: y (N, 17), command Ω (N, 6) m, phase (N,) rad, air_velocity_B (3,) m/s → (N, 17)."""
        return self.derivatives_and_jacobians(y, command, phase, air_velocity_B, jacobians=False)[0]

    def derivatives_and_jacobians(self, y, command, phase, air_velocity_B=None, jacobians: bool = True):
        """F and its partial derivatives for a batch of points.

        Returns:
            (F, F_Y, F_Ω, F_φ): (N, 17), (N, 17, 17), (17, 6) (constant), (N, 17); the last three are None
            when `jacobians` is False.
        """
        y = np.atleast_2d(np.asarray(y, dtype=float))
        command = np.atleast_2d(np.asarray(command, dtype=float))
        phase = np.atleast_1d(np.asarray(phase, dtype=float))
        v = self.air_velocity_nominal if air_velocity_B is None else np.asarray(air_velocity_B, dtype=float)
        n = y.shape[0]
        wn, zeta = self.natural_frequency, self.damping_ratio
        roll, pitch = y[:, ROLL], y[:, PITCH]
        w = y[:, OMEGA]
        sr, cr, tp = np.sin(roll), np.cos(roll), np.tan(pitch)
        a = sr * w[:, 1] + cr * w[:, 2]

        f = np.empty((n, NUM_STATES))
        f[:, LENGTHS] = y[:, RATES]
        f[:, RATES] = wn**2 * (command - y[:, LENGTHS]) - 2 * zeta * wn * y[:, RATES]
        f[:, ROLL] = w[:, 0] + tp * a
        f[:, PITCH] = cr * w[:, 1] - sr * w[:, 2]
        x = self._moment_inputs(y, v)
        m = self.moment_map.matrices(phase)
        moment = m[:, :, 0] + np.einsum("nij,nj->ni", m[:, :, 1:], x)
        iw = w @ self.inertia
        f[:, OMEGA] = (moment - np.cross(w, iw)) @ self._inertia_inverse.T
        if not jacobians:
            return f, None, None, None

        fy = np.zeros((n, NUM_STATES, NUM_STATES))
        eye6 = np.eye(6)
        fy[:, LENGTHS, RATES] = eye6
        fy[:, RATES, LENGTHS] = -wn**2 * eye6
        fy[:, RATES, RATES] = -2 * zeta * wn * eye6
        b = cr * w[:, 1] - sr * w[:, 2]
        fy[:, ROLL, ROLL] = tp * b
        fy[:, ROLL, PITCH] = a / np.cos(pitch) ** 2
        fy[:, ROLL, 14] = 1.0
        fy[:, ROLL, 15] = tp * sr
        fy[:, ROLL, 16] = tp * cr
        fy[:, PITCH, ROLL] = -a
        fy[:, PITCH, 15] = cr
        fy[:, PITCH, 16] = -sr
        # d(ω × Iω)/dω = [ω]× I − [Iω]×
        d_gyro = _skew(w) @ self.inertia - _skew(iw)
        ginv = self._inertia_inverse
        gains = m[:, :, 1:]
        fy[:, OMEGA, LENGTHS] = ginv @ gains[:, :, 0:6]
        fy[:, OMEGA, RATES] = ginv @ gains[:, :, 6:12]
        fy[:, OMEGA, OMEGA] = ginv @ (gains[:, :, 12:15] - d_gyro)

        fu = np.zeros((NUM_STATES, NUM_REGULATORS))
        fu[RATES, :] = wn**2 * eye6

        dm = self.moment_map.matrices_derivative(phase)
        fphi = np.zeros((n, NUM_STATES))
        fphi[:, OMEGA] = (dm[:, :, 0] + np.einsum("nij,nj->ni", dm[:, :, 1:], x)) @ ginv.T
        return f, fy, fu, fphi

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
            "moment_inputs": ["L - L_nom (6), m", "L_dot (6), m/s", "w_B (3), rad/s", "v_B - v_B0 (3), m/s"],
            "harmonics": self.moment_map.harmonics,
            "inertia_B_kgm2": self.inertia.tolist(),
            "lengths_nominal_m": self.lengths_nominal.tolist(),
            "air_velocity_nominal_B_mps": self.air_velocity_nominal.tolist(),
            "moment_map_coefficients": self.moment_map.coefficients.tolist(),
            "metadata": metadata if metadata is not None else self.metadata,
        }
        path = Path(path)
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text(json.dumps(data, indent=1) + "\n")
        tmp.replace(path)

    @classmethod
    def load(cls, path: str | Path = DEFAULT_MODEL_FILE, *, natural_frequency: float, damping_ratio: float,
             crank_frequency: float) -> "PredictionModel":
        """Reads an identified model and combines it with the regulators' servo and the generator's frequency.

        Raises:
            FileNotFoundError, ValueError: a missing file, an unknown format version or malformed arrays
            (the message names the file and the field).
        """
        path = Path(path)
        if not path.exists():
            raise FileNotFoundError(f"{path}: no identified prediction model; run scripts/identify_prediction_model.py")
        data = json.loads(path.read_text())
        if data.get("format_version") != FORMAT_VERSION:
            raise ValueError(f"{path}: format_version = {data.get('format_version')!r}, expected {FORMAT_VERSION}")
        try:
            return cls(
                moment_map=MomentMap(np.array(data["moment_map_coefficients"])),
                inertia=np.array(data["inertia_B_kgm2"]),
                natural_frequency=natural_frequency,
                damping_ratio=damping_ratio,
                crank_frequency=crank_frequency,
                lengths_nominal=np.array(data["lengths_nominal_m"]),
                air_velocity_nominal=np.array(data["air_velocity_nominal_B_mps"]),
                metadata=data.get("metadata", {}),
            )
        except (KeyError, ValueError) as e:
            raise ValueError(f"{path}: malformed prediction model: {e}") from e


def _skew(w: np.ndarray) -> np.ndarray:
    """[w]× for a batch (N, 3) → (N, 3, 3)."""
    s = np.zeros(w.shape[:-1] + (3, 3))
    s[..., 0, 1], s[..., 0, 2] = -w[..., 2], w[..., 1]
    s[..., 1, 0], s[..., 1, 2] = w[..., 2], -w[..., 0]
    s[..., 2, 0], s[..., 2, 1] = -w[..., 1], w[..., 0]
    return s


@TemplateSystem.define("PredictionSystem_")
def PredictionSystem_(T):
    """The prediction model as an autonomous continuous system (AutoDiffXd- and Expression-capable).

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
            f = self.model.derivatives_generic(x[:NUM_STATES], command, x[NUM_STATES], self.air_velocity_B)
            derivatives.get_mutable_vector().SetFromVector(np.concatenate([f, [self.model.phase_rate]]))

        def _copy_state(self, context, output):
            output.SetFromVector(context.get_continuous_state_vector().CopyToVector())

    return Impl


PredictionSystem = PredictionSystem_[None]
"""The prediction model as a double-valued system (see :func:`PredictionSystem_`)."""
