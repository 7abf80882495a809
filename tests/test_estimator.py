"""The inertial estimator against a closed-form flight, and the estimator in the closed loop.

The closed-form flight has what the flapping robot's has: the body's pitch swinging by ±2.5° at 10 Hz, its
vertical velocity bobbing by ±1 m/s at 10 Hz (6.4 g peak), a bank of 15° rolled in over 1 s and a steady
turn; its angular velocity, specific force and air velocity are the derivatives of its attitude and
velocity in closed form, so the filter's errors are measured against an exact truth.
"""

import math

import numpy as np
import scipy.linalg
import scipy.stats
from pydrake.math import RollPitchYaw
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import LogVectorOutput

from aerobat_drake.sensing.estimator import EstimatorConfig, InertialEstimator, rpy_jacobian
from aerobat_drake.sensing.imu import AirspeedConfig, AirspeedSensor, ImuConfig, ImuSampler

GRAVITY_W = np.array([0.0, 0.0, -9.81])
FLAP = 2 * math.pi * 10.0


def closed_form(t: float):
    """(rpy, rpy_dot, v_W, a_W) of the closed-form flight at t."""
    bank, rate = math.radians(15.0), -0.3
    ramp = min(t, 1.0)
    roll, roll_dot = bank * (1 - math.cos(math.pi * ramp)) / 2, (bank * math.pi / 2 * math.sin(math.pi * t) if t < 1 else 0.0)
    pitch, pitch_dot = -0.13 + math.radians(2.5) * math.sin(FLAP * t), math.radians(2.5) * FLAP * math.cos(FLAP * t)
    yaw = rate * t
    v_W = np.array([2.1 * math.cos(yaw), 2.1 * math.sin(yaw), -0.3 + math.sin(FLAP * t + 0.5)])
    a_W = np.array([-2.1 * math.sin(yaw) * rate, 2.1 * math.cos(yaw) * rate, FLAP * math.cos(FLAP * t + 0.5)])
    return np.array([roll, pitch, yaw]), np.array([roll_dot, pitch_dot, rate]), v_W, a_W


class ClosedFormFlight(LeafSystem):
    """Outputs the ideal readings of the closed-form flight: ``angular_velocity`` (ω_B), ``specific_force``
    (R_BW (a − g)), ``air_velocity_B`` (R_BW v, still air) and the ``truth`` [rpy, ω_B, v_B]."""

    def __init__(self):
        super().__init__()
        for name, size, part in (("angular_velocity", 3, slice(3, 6)), ("specific_force", 3, slice(9, 12)),
                                 ("air_velocity_B", 3, slice(6, 9)), ("truth", 9, slice(0, 9))):
            self.DeclareVectorOutputPort(name, size, lambda c, o, part=part: o.SetFromVector(self.values(c.get_time())[part]),
                                         {self.time_ticket()})

    @staticmethod
    def values(t: float) -> np.ndarray:
        rpy, rpy_dot, v_W, a_W = closed_form(t)
        angles = RollPitchYaw(rpy)
        R_BW = angles.ToRotationMatrix().inverse()
        return np.concatenate([rpy, angles.CalcAngularVelocityInChildFromRpyDt(rpy_dot), R_BW @ v_W,
                               R_BW @ (a_W - GRAVITY_W)])


def fly_estimator(imu: ImuConfig, seed: int = 0, duration: float = 2.0, prior_error=(0.0, 0.0, 0.0),
                  velocity_error=0.0, airspeed: AirspeedConfig = AirspeedConfig(enabled=True)):
    """The IMU, the probe and the inertial estimator on the closed-form flight; returns (times, estimates
    (16, K), truth at each estimate's time (9, K), attitude covariances (9, K), the sampler)."""
    builder = DiagramBuilder()
    flight = builder.AddSystem(ClosedFormFlight())
    sampler = builder.AddSystem(ImuSampler(imu, seed))
    probe = builder.AddSystem(AirspeedSensor(airspeed, imu.period, seed))
    rpy0, _, v0, _ = closed_form(0.0)
    v0_B = RollPitchYaw(rpy0).ToRotationMatrix().inverse() @ v0
    estimator = builder.AddSystem(InertialEstimator(imu, airspeed, EstimatorConfig(), GRAVITY_W,
                                                    rpy0 + np.asarray(prior_error), v0_B + velocity_error))
    builder.Connect(flight.GetOutputPort("angular_velocity"), sampler.get_angular_velocity_input_port())
    builder.Connect(flight.GetOutputPort("specific_force"), sampler.get_specific_force_input_port())
    builder.Connect(flight.GetOutputPort("air_velocity_B"), probe.get_input_port())
    for name, source in (("gyro", sampler.GetOutputPort("gyro")), ("accel", sampler.GetOutputPort("accel")),
                         ("airspeed", probe.get_output_port())):
        builder.Connect(source, estimator.GetInputPort(name))
    estimate = LogVectorOutput(estimator.GetOutputPort("estimate"), builder, 0.01)
    covariance = LogVectorOutput(estimator.GetOutputPort("attitude_covariance"), builder, 0.01)
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(duration)
    context = simulator.get_context()
    estimates = estimate.FindLog(context).data()
    known = estimates[-1] >= 0
    estimates = estimates[:, known]
    truth = np.array([ClosedFormFlight.values(t)[:9] for t in estimates[-1]]).T
    return estimates[-1], estimates, truth, covariance.FindLog(context).data()[:, known], sampler


def quiet_imu(**changes) -> ImuConfig:
    """The IMU without noise or bias, with `changes`."""
    values = dict(gyro_noise_density=0.0, gyro_bias_std=0.0, gyro_bias_random_walk=0.0, accel_noise_density=0.0,
                  accel_bias_std=0.0, accel_bias_random_walk=0.0)
    values.update(changes)
    return ImuConfig(enabled=True, **values)


def test_without_noise_the_estimator_converges_to_the_truth():
    # Started 3° off in roll and pitch, 5° in yaw and 0.2 m/s off in each air-velocity component, with perfect
    # sensors. The roll and pitch errors shrink as the filter learns (its time constant is set by the
    # unmodelled acceleration it allows, EstimatorConfig.velocity_process_noise), to below 0.05° after 2.5 s:
    # 60× below the prior error, and decreasing (the strap-down integration's own error at 1 kHz, Heun's rule
    # on the 10 Hz swing, is of order (2π·10 Hz·1 ms)²·2.5° ≈ 1e-3°). The yaw has no reference and keeps its
    # error. The air velocity, measured exactly, is exact to round-off.
    times, estimates, truth, _, _ = fly_estimator(quiet_imu(), prior_error=np.radians([3.0, -3.0, 5.0]),
                                                  velocity_error=0.2, duration=3.0,
                                                  airspeed=AirspeedConfig(enabled=True, noise_std=0.0))
    attitude_error = np.degrees(np.abs(estimates[:2] - truth[:2])).max(axis=0)
    assert attitude_error[times > 2.5].max() < 0.05
    assert attitude_error[(times > 2.0) & (times < 2.5)].max() > attitude_error[times > 2.9].max()
    assert np.abs(estimates[6:9, times > 1.0] - truth[6:9, times > 1.0]).max() < 1e-6
    # The body rates are the gyroscope's samples less a bias estimate that stays at zero: exact.
    assert np.abs(estimates[3:6, times > 1.0] - truth[3:6, times > 1.0]).max() < 1e-6


def test_a_constant_gyro_bias_is_estimated_within_two_seconds():
    # A turn-on bias of 1 °/s (the BMI088's zero-rate offset) on each axis drawn by the seed, no IMU noise, the
    # probe's datasheet-free default noise (0.05 m/s per sample). The roll and pitch axes' biases tilt the
    # attitude, which gravity shows in the air velocity: from 1.5 s on, each is within 0.2 °/s (20 % of the
    # spread; what is left is the probe's noise seen through the tilt). The yaw axis's bias turns the heading,
    # which nothing measures, and tilts the attitude only through the pitch and the bank (sin 7.5°, sin 15°): it
    # is learned slowly, its error below three quarters of the bias at 3 s.
    imu = quiet_imu(gyro_bias_std=math.radians(1.0))
    times, estimates, _, _, sampler = fly_estimator(imu, seed=3, duration=3.0)
    true_bias = sampler.constant_bias[:3]
    assert np.all(np.abs(np.degrees(true_bias)) > 0.4)  # a bias worth estimating on every axis
    error = np.degrees(np.abs(estimates[9:12] - true_bias[:, None]))
    assert error[:2, times >= 1.5].max() < 0.2
    assert error[2, -1] < 0.75 * abs(np.degrees(true_bias[2]))


def test_the_estimator_error_stays_inside_its_reported_covariance():
    # NEES of the roll–pitch error at the datasheet's noise and biases over M = 12 seeds: at each time the
    # average over the runs of eᵀ C⁻¹ e (C the reported covariance of [roll, pitch]) is, for a consistent
    # filter, chi-square with 2M degrees of freedom over M. The error stays inside the reported covariance:
    # the average lies below the band's upper 97.5 % bound at 95 % of the times (0.05 s apart, so not quite
    # independent). The filter is cautious here (NEES about 1, not 2: it allows for an unmodelled acceleration,
    # EstimatorConfig.velocity_process_noise, that the closed-form flight does not have), but not blind:
    # its average stays above a tenth of the degrees of freedom.
    runs = 12
    nees = []
    for seed in range(runs):
        _, estimates, truth, covariance, _ = fly_estimator(ImuConfig(enabled=True), seed=seed, duration=1.5)
        errors = estimates[:2] - truth[:2]
        nees.append([e @ np.linalg.solve(c.reshape(3, 3)[:2, :2], e) for e, c in zip(errors.T, covariance.T)])
    average = np.mean(nees, axis=0)[10::5]  # from 0.1 s, every 0.05 s
    high = scipy.stats.chi2.ppf(0.975, 2 * runs) / runs
    assert np.mean(average <= high) >= 0.95, f"NEES above {high:.2f}: {np.round(average, 2)}"
    assert average.mean() > 0.2


def test_the_rpy_jacobian_is_that_of_a_small_body_rotation():
    # δrpy = J δθ for R = R̂ Exp(δθ): against the roll-pitch-yaw of a rotated matrix (a central difference).
    rpy = np.array([0.3, -0.2, 1.0])
    R = RollPitchYaw(rpy).ToRotationMatrix().matrix()
    J = rpy_jacobian(rpy)
    h = 1e-6
    for k in range(3):
        d = np.zeros(3)
        d[k] = h
        plus = RollPitchYaw(R @ scipy.linalg.expm(np.cross(np.eye(3), d))).vector()
        minus = RollPitchYaw(R @ scipy.linalg.expm(np.cross(np.eye(3), -d))).vector()
        np.testing.assert_allclose((plus - minus) / (2 * h), J[:, k], atol=1e-8)
