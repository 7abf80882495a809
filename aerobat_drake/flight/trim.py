"""Trimmed forward flight: cycle-averaged aerodynamics of the periodic gait, and the trim routine.

`cycle_average` prescribes the gait (kinematics.py: the crank at the generator's frequency, regulators
held, both wings alike) on a body that moves at a constant horizontal velocity U along +x of W with a
fixed pitch and no rotation, and returns the aerodynamic force and moment averaged over one flap cycle of
the *periodic* response of the Wagner states: the state-space form of IndicialAero (ξ̇ = A_ξ ξ + B_ξ y1) at
the cycle's samples, discretised by the trapezoidal rule, and the periodic initial state from the monodromy
matrix (aero.periodic_lag_response).

`trim` is the small optimisation that the banking turn starts from: at the body pitch of the paper's
reference, over the forward speed U and the three regulator lengths (the same on both wings), it zeroes
the cycle-averaged residuals of level, unaccelerated, non-rotating flight,

    r = [ thrust / W,  lift / W − 1,  pitch moment / (W · c_ref) ],

(thrust = mean force along +x of W, lift = mean force along +z of W, W the weight, c_ref the reference
chord); of the trimmed flights it takes the one nearest mid-stroke on every regulator. It always returns
the best point it found and its residuals; `TrimResult.trimmed` says whether they are within the
tolerances, i.e. whether the model can fly level at that pitch at all.

The gait here is prescribed on a body in steady flight: the body does not bob. In free flight the
flapping wings (45 % of the mass) make the body recoil within every cycle, and at the same mean speed,
pitch and lengths the free robot's mean lift is about a third lower (flap_cycle.py solves the free
robot's own periodic flights; docs/does_it_fly.md).

Angles are radians in Drake's RollPitchYaw convention (positive pitch = nose down); moments are about the
robot's centre of mass, in the body frame (positive y moment = nose down).
"""

import dataclasses
import math

import numpy as np
import scipy.optimize
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.math import SpatialVelocity

from aerobat_drake.aero.indicial_aero import AeroConfig, IndicialAero, periodic_lag_response, robot_strip_geometry
from aerobat_drake.aero.prescribed_motion import ROBOT_BODY_INDEX, PrescribedFlapping
from aerobat_drake.config import check_interval, check_length, check_positive, check_range
from aerobat_drake.robot.kinematics import REGULATOR_STROKES
from aerobat_drake.robot.model_file import ModelConfig

GRAVITY = 9.81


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
        aero.set_lag_state(context, xi_k)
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
    """The trim search: level flight at a prescribed pitch with the most stroke left on every regulator."""

    pitch: float = math.radians(-10.0)
    """Body pitch of the cycle-averaged trim, rad (Drake convention, positive nose down): the paper's −10°
    reference, 10° nose up."""
    speed_range: list[float] = dataclasses.field(default_factory=lambda: [0.3, 5.0])
    """Bounds on the forward speed, m/s."""
    start_speed: float = 2.0
    """Forward speed the search starts from, m/s (the regulators start at mid-stroke)."""
    samples_per_cycle: int = 120
    """Gait samples per flap cycle in the search (the result is re-evaluated with `final_samples`)."""
    final_samples: int = 400
    reference_chord: float = 0.16
    """c_ref that scales the pitch-moment residual, m (the reference's reference chord)."""
    tolerance: float = 0.02
    """Largest |residual| of a trimmed flight (2 % of the weight, of W·c_ref for the moment)."""
    max_iterations: int = 60
    """Iterations of the constrained search (and of the fallback least squares)."""
    frequency: float = 10.0
    """The flapping frequency of the cycle-averaged trim and the start of the free robot's level-flight
    search, Hz (the paper's): fixed here, so that the trim does not depend on the trim file it writes (whose
    frequency the scenario's generator starts at)."""
    throttle_headroom: float = 2.5
    """Hz the level trim's frequency keeps below the top of `generator.frequency_range`, the throttle left to
    climb with (about +0.12 m/s per Hz). Without it the widest stroke margin of a level flight is at the
    range's top: the margin grows with the frequency (docs/throttle.md)."""
    free_flight_lengths: list[float] = dataclasses.field(default_factory=lambda: [7.384e-3, 10.4e-3, 11.526e-3])
    """[L3b, L5a, L5b] (both wings, m) of the free robot's periodic flight that the banking turn starts from
    and its cycle-scale controller is linearised at (flap_cycle.periodic_orbit) [A]. The free robot cannot
    fly level at the paper's pitch inside the strokes: its least-squares trimmed flight at a −10° mean
    pitch needs L5a below its minimum (flap_cycle.periodic_flight). These lengths are where that search
    went once L5a was kept 0.6 mm inside its stroke: the free flight nearest the paper's pitch, mean pitch
    −5.4° (nose up), sinking 0.27 m/s at 2.1 m/s, L5b 0.13 mm below its maximum."""

    def validate(self, path: str) -> None:
        check_positive(f"{path}.frequency", self.frequency)
        check_range(f"{path}.throttle_headroom", self.throttle_headroom, 0.0, 8.0)
        check_range(f"{path}.pitch", self.pitch, -math.pi / 2, math.pi / 2)
        check_interval(f"{path}.speed_range", self.speed_range, within=(0.0, 20.0))
        check_range(f"{path}.start_speed", self.start_speed, *self.speed_range)
        check_positive(f"{path}.samples_per_cycle", self.samples_per_cycle)
        check_positive(f"{path}.final_samples", self.final_samples)
        check_positive(f"{path}.reference_chord", self.reference_chord)
        check_positive(f"{path}.tolerance", self.tolerance)
        check_positive(f"{path}.max_iterations", self.max_iterations)
        check_length(f"{path}.free_flight_lengths", self.free_flight_lengths, 3)
        for k, (length, stroke) in enumerate(zip(self.free_flight_lengths, REGULATOR_STROKES)):
            check_range(f"{path}.free_flight_lengths[{k}]", length, stroke.minimum, stroke.maximum)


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
    stroke_positions: list[float]
    """Each length's place in its stroke, from −1 (minimum) through 0 (mid-stroke) to +1 (maximum)."""
    average: CycleAverage


def trim_residuals(average: CycleAverage, weight: float, reference_chord: float) -> np.ndarray:
    """[thrust / W, lift / W − 1, pitch moment / (W·c_ref)]."""
    return np.array([average.thrust / weight, average.lift / weight - 1.0,
                     average.pitch_moment / (weight * reference_chord)])


def trim(aero: AeroConfig = AeroConfig(), model: ModelConfig = ModelConfig(), frequency: float = 10.0,
         pitch: float = math.radians(-10.0), config: TrimConfig = TrimConfig()) -> TrimResult:
    """Level, unaccelerated, non-rotating periodic flight at the body pitch `pitch` (rad, Drake convention:
    the default is the paper's −10° reference, 10° nose up): the forward speed U and
    the three regulator lengths (the same on both wings) that zero the three residuals.

    Four unknowns meet three conditions, so of the trimmed flights the search takes the one nearest
    mid-stroke on every regulator (least Σ u², u the stroke positions), which leaves the controller room
    both ways: SciPy's SLSQP with the residuals as equality constraints. If that finds no trim, the
    least-squares point (SciPy's bounded least squares over the same unknowns) is returned with
    `trimmed = False`.
    """
    config.validate("trim")
    weight = model.total_mass * GRAVITY
    minimum = np.array([s.minimum for s in REGULATOR_STROKES])
    maximum = np.array([s.maximum for s in REGULATOR_STROKES])
    mid, half = 0.5 * (minimum + maximum), 0.5 * (maximum - minimum)
    cache = {}

    def evaluate(z, samples):
        key = (samples, tuple(np.round(z, 12)))
        if key not in cache:
            lengths = np.clip(mid + half * z[1:], minimum, maximum)
            motion = PrescribedFlapping(frequency=frequency, left_lengths=lengths, right_lengths=lengths,
                                        samples=samples, model=model)
            average = cycle_average(aero, motion, float(z[0]), pitch)
            cache[key] = trim_residuals(average, weight, config.reference_chord), average
        return cache[key]

    def residuals(z):
        return evaluate(z, config.samples_per_cycle)[0]

    bounds = [tuple(config.speed_range)] + [(-1.0, 1.0)] * 3
    start = np.array([config.start_speed, 0.0, 0.0, 0.0])
    solution = scipy.optimize.minimize(lambda z: float(z[1:] @ z[1:]), start, method="SLSQP", bounds=bounds,
                                       constraints=[{"type": "eq", "fun": residuals}],
                                       options={"maxiter": config.max_iterations, "ftol": 1e-10})
    z = solution.x
    if not np.all(np.abs(residuals(z)) <= config.tolerance):
        fallback = scipy.optimize.least_squares(residuals, start, bounds=tuple(np.array(bounds).T),
                                                x_scale=np.array([1.0, 0.3, 0.3, 0.3]), diff_step=1e-3,
                                                max_nfev=config.max_iterations)
        z = fallback.x
    final, average = evaluate(z, config.final_samples)
    return TrimResult(speed=float(z[0]), pitch=float(pitch),
                      regulator_lengths=[float(v) for v in np.clip(mid + half * z[1:], minimum, maximum)],
                      residuals=[float(r) for r in final], trimmed=bool(np.all(np.abs(final) <= config.tolerance)),
                      stroke_positions=[float(u) for u in z[1:]], average=average)
