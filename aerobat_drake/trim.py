"""Trimmed forward flight: cycle-averaged aerodynamics of the periodic gait, and the trim routine.

`cycle_average` prescribes the gait (kinematics.py: the crank at the generator's frequency, regulators
held, both wings alike) on a body that moves at a constant horizontal velocity U along +x of W with a
fixed pitch and no rotation, and returns the aerodynamic force and moment averaged over one flap cycle of
the *periodic* response of the Wagner states: the state-space form of IndicialAero (ξ̇ = A_ξ ξ + B_ξ y1) at
the cycle's samples, discretised by the trapezoidal rule, and the periodic initial state from the monodromy
matrix (aero.periodic_lag_response).

`trim` is the small optimisation that the banking turn starts from: over the forward speed U, the body
pitch θ and the three regulator lengths (the same on both wings), it minimises the cycle-averaged
residuals of level, unaccelerated, non-rotating flight,

    r = [ thrust / W,  lift / W − 1,  pitch moment / (W · c_ref) ],

(thrust = mean force along +x of W, lift = mean force along +z of W, W the weight, c_ref the reference
chord) with SciPy's bounded least squares from several starts. It always returns the best point it found
and its residuals; `TrimResult.trimmed` says whether they are within the tolerances, i.e. whether the
model can fly level at all. The initial body velocity and pitch of a trimmed start then follow directly.

Angles are radians in Drake's RollPitchYaw convention (positive pitch = nose down); moments are about the
robot's centre of mass, in the body frame (positive y moment = nose down).
"""

import dataclasses
import math
from pathlib import Path

import numpy as np
import scipy.optimize
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.math import SpatialVelocity

from aerobat_drake.aero import (ROBOT_BODY_INDEX, AeroConfig, IndicialAero, PrescribedFlapping, periodic_lag_response,
                                robot_strip_geometry)
from aerobat_drake.config import check_interval, check_length, check_positive
from aerobat_drake.kinematics import NOMINAL_REGULATOR_LENGTHS, REGULATOR_STROKES
from aerobat_drake.model_file import ModelConfig

GRAVITY = 9.81
TRIM_FILE = Path(__file__).parent / "models" / "trim.json"
"""Where scripts/trim.py writes the trim of the default scenario."""


@dataclasses.dataclass
class CycleAverage:
    """Aerodynamics averaged over one flap cycle of the periodic response (SI units)."""

    speed: float
    """Forward speed U along +x of W, m/s."""
    pitch: float
    """Body pitch (Drake RollPitchYaw, positive nose down), rad."""
    thrust: float
    """Mean aerodynamic force along +x of W (negative: net drag), N."""
    lift: float
    """Mean aerodynamic force along +z of W, N."""
    side_force: float
    """Mean aerodynamic force along +y of W, N."""
    pitch_moment: float
    """Mean aerodynamic moment about the CoM about body +y (positive nose down), N·m."""
    peak_force: float
    """Largest instantaneous |aerodynamic force|, N."""
    max_abs_alpha: float
    """Largest strip angle of attack over the cycle, rad."""


def cycle_average(config: AeroConfig, motion: PrescribedFlapping, speed: float, pitch: float) -> CycleAverage:
    """The periodic response's cycle averages for the gait `motion` at speed U (m/s) and pitch (rad)."""
    X_WB0 = RigidTransform(RotationMatrix.MakeYRotation(pitch), np.zeros(3))
    motion.X_WB0, motion.V_WB = X_WB0, SpatialVelocity(np.zeros(3), [speed, 0.0, 0.0])
    aero = IndicialAero(robot_strip_geometry(motion.planform, ROBOT_BODY_INDEX), config, motion.mass_model)
    context = aero.CreateDefaultContext()

    def set_inputs(t):
        context.SetTime(t)
        poses, velocities = motion(t)
        aero.get_body_poses_input_port().FixValue(context, poses)
        aero.get_body_spatial_velocities_input_port().FixValue(context, velocities)

    matrices, forcing = [], []
    for t in motion.sample_times:
        set_inputs(t)
        ss = aero.state_space(context)
        matrices.append(ss.A)
        forcing.append(ss.B @ ss.y1)
    xi = periodic_lag_response(np.array(matrices), np.array(forcing), motion.period / len(motion.sample_times))
    R_WB = X_WB0.rotation().matrix()
    forces, moments, alphas = [], [], []
    for t, xi_k in zip(motion.sample_times, xi):
        set_inputs(t)
        context.SetContinuousState(xi_k)
        forces.append(R_WB @ aero.get_total_force_output_port().Eval(context))
        moments.append(aero.get_total_moment_output_port().Eval(context))
        alphas.append(aero.get_strip_output_port("strip_angle_of_attack").Eval(context))
    forces, moments = np.array(forces), np.array(moments)
    return CycleAverage(speed=speed, pitch=pitch, thrust=float(forces[:, 0].mean()), lift=float(forces[:, 2].mean()),
                        side_force=float(forces[:, 1].mean()), pitch_moment=float(moments[:, 1].mean()),
                        peak_force=float(np.linalg.norm(forces, axis=1).max()),
                        max_abs_alpha=float(np.abs(np.array(alphas)).max()))


@dataclasses.dataclass
class TrimConfig:
    """The trim optimisation."""

    speed_range: list[float] = dataclasses.field(default_factory=lambda: [0.3, 5.0])
    """Bounds on the forward speed, m/s."""
    pitch_range: list[float] = dataclasses.field(default_factory=lambda: [math.radians(-40.0), math.radians(40.0)])
    """Bounds on the body pitch, rad (Drake convention, positive nose down)."""
    starts: list[list[float]] = dataclasses.field(default_factory=lambda: [
        [1.0, 0.0] + list(NOMINAL_REGULATOR_LENGTHS),
        [2.0, math.radians(-10.0)] + list(NOMINAL_REGULATOR_LENGTHS),
        [3.0, math.radians(-20.0), 10e-3, 14e-3, 9.5e-3]])
    """Starting points [U, pitch, L3b, L5a, L5b] of the local searches."""
    samples_per_cycle: int = 120
    """Gait samples per flap cycle in the search (the result is re-evaluated with `final_samples`)."""
    final_samples: int = 400
    reference_chord: float = 0.16
    """c_ref that scales the pitch-moment residual, m (the reference's reference chord)."""
    tolerance: float = 0.02
    """Largest |residual| of a trimmed flight (2 % of the weight, of W·c_ref for the moment)."""
    max_evaluations: int = 80
    """Residual evaluations per start."""

    def validate(self, path: str) -> None:
        check_interval(f"{path}.speed_range", *self.speed_range, within=(0.0, 20.0))
        check_interval(f"{path}.pitch_range", *self.pitch_range, within=(-math.pi / 2, math.pi / 2))
        for i, start in enumerate(self.starts):
            check_length(f"{path}.starts[{i}]", start, 5)
        check_positive(f"{path}.samples_per_cycle", self.samples_per_cycle)
        check_positive(f"{path}.final_samples", self.final_samples)
        check_positive(f"{path}.reference_chord", self.reference_chord)
        check_positive(f"{path}.tolerance", self.tolerance)
        check_positive(f"{path}.max_evaluations", self.max_evaluations)


@dataclasses.dataclass
class TrimResult:
    """The best level-flight point found and how far it is from trim."""

    speed: float
    """m/s."""
    pitch: float
    """rad, Drake convention (positive nose down)."""
    regulator_lengths: list[float]
    """[L3b, L5a, L5b] of both wings, m."""
    residuals: list[float]
    """[thrust / W, lift / W − 1, pitch moment / (W·c_ref)] at `final_samples`."""
    trimmed: bool
    """All |residuals| <= tolerance."""
    average: CycleAverage


def trim_residuals(average: CycleAverage, weight: float, reference_chord: float) -> np.ndarray:
    """[thrust / W, lift / W − 1, pitch moment / (W·c_ref)]."""
    return np.array([average.thrust / weight, average.lift / weight - 1.0,
                     average.pitch_moment / (weight * reference_chord)])


def trim(aero: AeroConfig = AeroConfig(), model: ModelConfig = ModelConfig(), frequency: float = 10.0,
         config: TrimConfig = TrimConfig()) -> TrimResult:
    """Searches (U, pitch, L3b, L5a, L5b) for level, unaccelerated, non-rotating periodic flight."""
    config.validate("trim")
    weight = model.total_mass * GRAVITY
    lower = np.array([config.speed_range[0], config.pitch_range[0]] + [s.minimum for s in REGULATOR_STROKES])
    upper = np.array([config.speed_range[1], config.pitch_range[1]] + [s.maximum for s in REGULATOR_STROKES])

    def evaluate(z, samples):
        lengths = np.clip(z[2:], lower[2:], upper[2:])
        motion = PrescribedFlapping(frequency=frequency, left_lengths=lengths, right_lengths=lengths,
                                    samples=samples, model=model)
        average = cycle_average(aero, motion, float(z[0]), float(z[1]))
        return trim_residuals(average, weight, config.reference_chord), average

    best = None
    for start in config.starts:
        solution = scipy.optimize.least_squares(
            lambda z: evaluate(z, config.samples_per_cycle)[0], np.clip(start, lower, upper), bounds=(lower, upper),
            x_scale=np.array([1.0, 0.2, 3e-3, 3e-3, 1e-3]), diff_step=1e-3, max_nfev=config.max_evaluations)
        if best is None or solution.cost < best.cost:
            best = solution
    residuals, average = evaluate(best.x, config.final_samples)
    return TrimResult(speed=float(best.x[0]), pitch=float(best.x[1]), regulator_lengths=[float(v) for v in best.x[2:]],
                      residuals=[float(r) for r in residuals],
                      trimmed=bool(np.all(np.abs(residuals) <= config.tolerance)), average=average)
