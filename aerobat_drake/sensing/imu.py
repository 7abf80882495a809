"""The robot's own sensors: a MEMS IMU on the body (Drake's Gyroscope and Accelerometer, sampled at 1 kHz with
white noise, a constant bias and a bias random walk), a 3-axis air-data probe (noise and a first-order lag)
and a position fix (motion capture), with their configs; all off by default.

    plant ──poses, velocities, accelerations──> Gyroscope, Accelerometer ──> ImuSampler ──ω_m, f_m──> estimator
    body_sensor ──air_velocity_B (true, with the wind)──> AirspeedSensor ──v_m──> estimator
    plant ──poses──> PositionFix ──p_m (logged, exported: the future path layer's)

The IMU sits at the body's origin (its centre of mass) with its axes along B, so that Drake's sensors report ω_B
(Gyroscope) and the specific force f_B = R_BW (a_WB − g) (Accelerometer, with the plant's gravity). The
flapping's accelerations are in the plant: the body's own bobbing makes the accelerometer read up to 12 g at
10 Hz and its harmonics, with no vibration added.

Defaults: the Bosch BMI088 (the IMU of many small flight controllers, made for "harsh vibration
environments"), as its datasheet's figures are quoted in the project's reference (AEROBAT.md, "Sensors,
throttle and path following"): gyroscope noise density 0.014 °/s/√Hz and zero-rate offset ±1 °/s;
accelerometer noise density 190 µg/√Hz (the upper end of the quoted 160–190). Assumed [A], the datasheet
being silent or not quoted: the accelerometer's constant bias left by a pre-flight calibration, 2 mg (1σ per
axis; uncalibrated, of order 20 mg), bias instabilities of 10 °/h (gyroscope) and 0.1 mg (accelerometer)
over 100 s. Sampling is discrete: the
white noise of density N has the standard deviation N·√(rate) per sample (Kalibr's convention), each bias
random walk of density K adds K·√(1/rate) per sample.

Every draw comes from `np.random.default_rng([seed, stream, n])` (as sensors.SensorNoise): a function of the
scenario's seed, the sensor's stream and the sample's index alone, so a repeated or resumed flight sees the same
noise and biases.
"""


import dataclasses
import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem
from pydrake.systems.sensors import Accelerometer, Gyroscope

from aerobat_drake.config import ConfigError, check_nonnegative, check_positive, check_seed
from aerobat_drake.flight.periodic_orbit import periodic_history
from aerobat_drake.sensing.estimator import (
    CycleStateEstimator,
    EstimatorConfig,
    InertialEstimator,
    heading_rotation,
)

STANDARD_GRAVITY = 9.80665
"""g_n, m/s² (to convert the datasheets' µg and mg)."""
IMU_STREAM, AIRSPEED_STREAM, POSITION_FIX_STREAM, BIAS_STREAM = 3, 4, 5, 6
"""Mixed into the seed so that each sensor's draws are independent of each other and of other seeded noise
(sensors.SENSOR_NOISE_STREAM is 2, the turbulence's its own generator)."""


ESTIMATION_SIGNALS = ("estimated_body_state", "estimated_air_velocity_B", "estimator_estimate",
                      "estimator_attitude_covariance", "true_body_state", "true_air_velocity_B", "imu_bias",
                      "cycle_state_estimate", "cycle_state_std")
"""The signals `add_sensors_and_estimator` logs (diagram.LOGGED_SIGNALS), those the diagram has."""


@dataclasses.dataclass
class ImuConfig:
    """The IMU on the body (module docstring): its noise and biases per axis; defaults the BMI088's."""

    enabled: bool = False
    """Fly on the IMU (and the air-data probe) through the estimator: no true state reaches the controller."""
    rate: float = 1000.0
    """Sample rate, Hz (the plant step must divide its period)."""
    gyro_noise_density: float = math.radians(0.014)
    """Angle random walk, rad/s/√Hz (BMI088: 0.014 °/s/√Hz)."""
    gyro_bias_std: float = math.radians(1.0)
    """Standard deviation of the constant (turn-on) bias of each gyroscope axis, drawn once per flight, rad/s
    (BMI088 zero-rate offset: ±1 °/s)."""
    gyro_bias_random_walk: float = math.radians(10.0 / 3600.0) / math.sqrt(100.0)
    """Rate random walk, rad/s/√s [A]: a bias instability of 10 °/h reached over 100 s."""
    accel_noise_density: float = 190e-6 * STANDARD_GRAVITY
    """Velocity random walk, m/s²/√Hz (BMI088: 160–190 µg/√Hz)."""
    accel_bias_std: float = 2e-3 * STANDARD_GRAVITY
    """Standard deviation of the constant bias of each accelerometer axis, drawn once per flight, m/s² [A]: 2 mg,
    what is left after the pre-flight (six-position) calibration a flight controller makes. Uncalibrated a
    MEMS accelerometer's zero-g offset is of order 20 mg; an accelerometer bias b leaves up to b/g of tilt
    that no estimator on these sensors can tell from the attitude in level flight (20 mg: 1.1°;
    docs/sensors.md, for the banking turn flown so). The gyroscope is not calibrated: the estimator
    learns its bias in flight."""
    accel_bias_random_walk: float = 0.1e-3 * STANDARD_GRAVITY / math.sqrt(100.0)
    """Acceleration random walk, m/s²/√s [A]: a bias instability of 0.1 mg reached over 100 s."""

    def validate(self, path: str) -> None:
        check_positive(f"{path}.rate", self.rate)
        for name in ("gyro_noise_density", "gyro_bias_std", "gyro_bias_random_walk", "accel_noise_density",
                     "accel_bias_std", "accel_bias_random_walk"):
            check_nonnegative(f"{path}.{name}", getattr(self, name))

    @property
    def period(self) -> float:
        """The sampling period, s."""
        return 1.0 / self.rate


@dataclasses.dataclass
class AirspeedConfig:
    """A 3-axis air-data probe at the body's origin [A] (e.g. a multi-hole probe): the body's velocity relative
    to the air in B, through a first-order lag, with white noise, sampled with the IMU."""

    enabled: bool = False
    """Measure the air velocity (the estimator needs it: without it the velocity is unobservable)."""
    noise_std: float = 0.05
    """Standard deviation of the white noise on each axis per sample, m/s [A]."""
    time_constant: float = 0.01
    """The lag's time constant τ, s [A]: the probe's reading m follows ṁ = (v − m)/τ."""

    def validate(self, path: str) -> None:
        check_nonnegative(f"{path}.noise_std", self.noise_std)
        check_positive(f"{path}.time_constant", self.time_constant)


@dataclasses.dataclass
class PositionFixConfig:
    """A position fix of the body's origin in W (motion capture): what the throttled cycle MPC holds the
    altitude by (and the path layer's position); logged and exported as ``position_fix_W``, not fused by
    the estimator."""

    enabled: bool = False
    rate: float = 100.0
    """Fixes per second, Hz [A] (a motion-capture system's frame rate)."""
    noise_std: float = 1e-3
    """Standard deviation of the white noise on each axis, m [A] (motion capture: about 1 mm)."""

    def validate(self, path: str) -> None:
        check_positive(f"{path}.rate", self.rate)
        check_nonnegative(f"{path}.noise_std", self.noise_std)


@dataclasses.dataclass
class SensingConfig:
    """What the robot measures when it flies on sensors (docs/sensors.md); off by default,
    when the controller reads the plant's true state (sensors.BodySensor)."""

    imu: ImuConfig = dataclasses.field(default_factory=ImuConfig)
    airspeed: AirspeedConfig = dataclasses.field(default_factory=AirspeedConfig)
    position_fix: PositionFixConfig = dataclasses.field(default_factory=PositionFixConfig)
    estimator: EstimatorConfig = dataclasses.field(default_factory=EstimatorConfig)
    seed: int = 0
    """Seed of every sensor's noise and of the IMU's constant biases."""

    def validate(self, path: str) -> None:
        check_seed(f"{path}.seed", self.seed)
        if self.airspeed.enabled and not self.imu.enabled:
            raise ConfigError(f"{path}.airspeed.enabled needs the IMU ({path}.imu.enabled is false): the air-data "
                              "probe is read by the estimator, which runs on the IMU")
        if self.position_fix.enabled and not self.imu.enabled:
            raise ConfigError(f"{path}.position_fix.enabled needs the IMU ({path}.imu.enabled is false)")
        if self.imu.enabled and not self.airspeed.enabled:
            raise ConfigError(f"{path}.imu.enabled needs {path}.airspeed.enabled: without an air-data probe the "
                              "estimator cannot observe the air velocity the controller uses")

    @property
    def enabled(self) -> bool:
        """Whether the controller flies on the sensors and the estimator."""
        return self.imu.enabled


def _draw(seed: int, stream: int, n: int, size: int) -> np.ndarray:
    """Standard normal draws that depend on (seed, stream, n) alone."""
    return np.random.default_rng([seed, stream, n]).standard_normal(size)


class ImuSampler(LeafSystem):
    """Samples a gyroscope's and an accelerometer's ideal readings every `period` with the ImuConfig's errors.

    Input ports ``angular_velocity`` (3, rad/s; Drake Gyroscope's measurement) and ``specific_force`` (3, m/s²;
    Drake Accelerometer's). Output ports ``gyro`` (3, rad/s) and ``accel`` (3, m/s²): the last samples, held
    (discrete state: no direct feedthrough), and ``bias`` (6: the gyroscope's and the accelerometer's true
    biases, for the logs). The sample taken at t_n = n·period is

        y_n = u(t_n) + b_const + b_rw,n + σ·ν_n,   b_rw,n = b_rw,n−1 + K·√period·μ_n,

    σ = N·√rate, with ν, μ standard normal (seeded per n) and b_const drawn once (seeded). Before the first
    sample (t = 0) the outputs are zero: read them from the first sample on.
    """

    def __init__(self, config: ImuConfig, seed: int):
        super().__init__()
        config.validate("imu")
        self.set_name("imu")
        self._period, self._seed = config.period, seed
        self._std = np.repeat([config.gyro_noise_density, config.accel_noise_density], 3) * math.sqrt(config.rate)
        self._walk = np.repeat([config.gyro_bias_random_walk, config.accel_bias_random_walk], 3) * math.sqrt(config.period)
        self.constant_bias = np.repeat([config.gyro_bias_std, config.accel_bias_std], 3) * _draw(seed, BIAS_STREAM, 0, 6)
        """b_const (6): [gyroscope (rad/s), accelerometer (m/s²)]."""
        self._omega = self.DeclareVectorInputPort("angular_velocity", 3)
        self._force = self.DeclareVectorInputPort("specific_force", 3)
        # [gyro sample (3), accel sample (3), bias random walk (6)]
        self._state = self.DeclareDiscreteState(np.zeros(12))
        self.DeclareVectorOutputPort("gyro", 3, lambda c, o: o.SetFromVector(self._sample(c)[:3]),
                                     {self.discrete_state_ticket(self._state)})
        self.DeclareVectorOutputPort("accel", 3, lambda c, o: o.SetFromVector(self._sample(c)[3:6]),
                                     {self.discrete_state_ticket(self._state)})
        self.DeclareVectorOutputPort("bias", 6, self._calc_bias, {self.discrete_state_ticket(self._state)})
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._update)

    def get_angular_velocity_input_port(self):
        return self._omega

    def get_specific_force_input_port(self):
        return self._force

    def _sample(self, context: Context) -> np.ndarray:
        return context.get_discrete_state(self._state).get_value()

    def _calc_bias(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self.constant_bias + self._sample(context)[6:])

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        n = round(context.get_time() / self._period)
        draws = _draw(self._seed, IMU_STREAM, n, 12)
        walk = self._sample(context)[6:] + (self._walk * draws[6:] if n else 0.0)
        ideal = np.concatenate([self._omega.Eval(context), self._force.Eval(context)])
        discrete_state.get_mutable_vector(self._state).SetFromVector(
            np.concatenate([ideal + self.constant_bias + walk + self._std * draws[:6], walk]))


class AirspeedSensor(LeafSystem):
    """The air-data probe of an AirspeedConfig, sampled every `period`.

    Input port ``air_velocity_B`` (3, m/s: the true velocity of the body's origin relative to the air, in B);
    output port ``air_velocity_B`` (3, m/s: the last reading, held). Discrete state: the lag m and the reading.
    The lag is stepped exactly for an input held over the step, m_n = a·m_{n−1} + (1 − a)·v(t_n) with
    a = exp(−period/τ), starting at the first input (m_0 = v(0)); the reading is m_n + σ·ν_n.
    """

    def __init__(self, config: AirspeedConfig, period: float, seed: int):
        super().__init__()
        config.validate("airspeed")
        check_positive("period", period)
        self.set_name("airspeed_sensor")
        self._period, self._seed, self._std = period, seed, config.noise_std
        self.decay = math.exp(-period / config.time_constant)
        """a = exp(−period/τ)."""
        self._input = self.DeclareVectorInputPort("air_velocity_B", 3)
        self._state = self.DeclareDiscreteState(np.zeros(6))  # [lag m (3), reading (3)]
        self.DeclareVectorOutputPort(
            "air_velocity_B", 3, lambda c, o: o.SetFromVector(c.get_discrete_state(self._state).get_value()[3:]),
            {self.discrete_state_ticket(self._state)})
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        n = round(context.get_time() / self._period)
        v = self._input.Eval(context)
        lag = self.decay * context.get_discrete_state(self._state).get_value()[:3] + (1 - self.decay) * v if n else v
        discrete_state.get_mutable_vector(self._state).SetFromVector(
            np.concatenate([lag, lag + self._std * _draw(self._seed, AIRSPEED_STREAM, n, 3)]))


class PositionFix(LeafSystem):
    """A position fix of the body's origin in W (PositionFixConfig), every 1/rate s.

    Input port ``body_poses`` (the plant's); output port ``position_W`` (3, m: the last fix, held).
    """

    def __init__(self, config: PositionFixConfig, body_index: int, seed: int):
        super().__init__()
        config.validate("position_fix")
        self.set_name("position_fix")
        self._period, self._seed, self._std, self._body = 1.0 / config.rate, seed, config.noise_std, body_index
        self._poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self._state = self.DeclareDiscreteState(np.zeros(3))
        self.DeclareStateOutputPort("position_W", self._state)
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._update)

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        n = round(context.get_time() / self._period)
        p = self._poses.Eval(context)[self._body].translation()
        discrete_state.get_mutable_vector(self._state).SetFromVector(
            p + self._std * _draw(self._seed, POSITION_FIX_STREAM, n, 3))


def add_imu(builder, aerobat, config: ImuConfig, seed: int) -> ImuSampler:
    """Drake's Gyroscope and Accelerometer at the body's origin (axes along B, the plant's gravity), read from
    the plant's body poses, velocities and accelerations, and their ImuSampler; returns the sampler."""
    plant, body = aerobat.plant, aerobat.body
    gyroscope = builder.AddNamedSystem("gyroscope", Gyroscope(body, RigidTransform()))
    accelerometer = builder.AddNamedSystem(
        "accelerometer", Accelerometer(body, RigidTransform(), plant.gravity_field().gravity_vector()))
    for sensor in (gyroscope, accelerometer):
        builder.Connect(plant.get_body_poses_output_port(), sensor.get_body_poses_input_port())
        builder.Connect(plant.get_body_spatial_velocities_output_port(), sensor.get_body_velocities_input_port())
    # With the plant's live output ports the accelerations are those of its next step, computed once for the
    # step (the same cache entry as the step itself): sampling them at 1 kHz costs nothing measurable.
    builder.Connect(plant.get_body_spatial_accelerations_output_port(), accelerometer.get_body_accelerations_input_port())
    sampler = builder.AddSystem(ImuSampler(config, seed))
    builder.Connect(gyroscope.get_measurement_output_port(), sampler.get_angular_velocity_input_port())
    builder.Connect(accelerometer.get_measurement_output_port(), sampler.get_specific_force_input_port())
    return sampler


def cycle_filter_samples(sensing: SensingConfig, model) -> int:
    """Samples per wing beat of the periodic orbit the cycle-start estimator reads (estimator.CycleStateEstimator):
    the flap-cycle model `model`'s period over the inertial filter's (the IMU's)."""
    return int(round(model.period / sensing.imu.period))


def add_sensors_and_estimator(builder, scenario, aerobat, body_sensor, regulator_state, cycle_filter: bool) -> dict:
    """The scenario's sensors (`scenario.sensing`) and the estimator on them (estimator.py), wired into `builder`.

    `body_sensor` (sensors.BodySensor, connected and reading the wind) gives the true air velocity the probe
    measures and the crank encoder's angle; `regulator_state` is the regulators' state output port. With `cycle_filter` (the cycle MPC's, unless
    `sensing.estimator.cycle_filter` is false) the controller's body state and air velocity are the
    CycleStateEstimator's, else the InertialEstimator's.

    Returns {"measured": the controller's inputs by name, "logged": the signals to log by name}: the estimates,
    the truth beside them (``true_body_state``, ``true_air_velocity_B``), the IMU's true biases, the filter's
    attitude covariance and, with a position fix, ``position_fix_W``.
    """
    sensing = scenario.sensing
    imu = add_imu(builder, aerobat, sensing.imu, sensing.seed)
    probe = builder.AddSystem(AirspeedSensor(sensing.airspeed, sensing.imu.period, sensing.seed))
    builder.Connect(body_sensor.GetOutputPort("air_velocity_B"), probe.get_input_port())
    model = scenario.controller.load_model() if cycle_filter else None
    if model is not None and model.frequency is not None:
        raise ConfigError("scenario.sensing.estimator.cycle_filter needs a constant flapping frequency: its cycles "
                          "are kept by the time, and the controller's model commands the frequency (set it false, "
                          "or fly a model without the throttle, e.g. scenarios/banking_turn_imu.yaml's)")
    # The prior: the periodic flight the controller's model was linearised at (the nominal launch), or the
    # scenario's initial attitude and velocity for a controller without one.
    if model is not None:
        initial_rpy, initial_v_B = [model.state[0], model.state[1], 0.0], heading_rotation(*model.state[:2]).T @ model.state[5:8]
    else:
        initial = scenario.initial
        R_WB = RollPitchYaw(initial.roll_pitch_yaw).ToRotationMatrix()
        initial_rpy, initial_v_B = initial.roll_pitch_yaw, R_WB.inverse() @ np.asarray(initial.velocity, dtype=float)
    inertial = builder.AddSystem(InertialEstimator(sensing.imu, sensing.airspeed, sensing.estimator,
                                                   aerobat.plant.gravity_field().gravity_vector(), initial_rpy,
                                                   initial_v_B))
    builder.Connect(imu.GetOutputPort("gyro"), inertial.GetInputPort("gyro"))
    builder.Connect(imu.GetOutputPort("accel"), inertial.GetInputPort("accel"))
    builder.Connect(probe.get_output_port(), inertial.GetInputPort("airspeed"))
    logged = {"estimated_body_state": inertial.GetOutputPort("body_state"),
              "estimated_air_velocity_B": inertial.GetOutputPort("air_velocity_B"),
              "estimator_estimate": inertial.GetOutputPort("estimate"),
              "estimator_attitude_covariance": inertial.GetOutputPort("attitude_covariance"),
              "true_body_state": body_sensor.GetOutputPort("body_state"),
              "true_air_velocity_B": body_sensor.GetOutputPort("air_velocity_B"),
              "imu_bias": imu.GetOutputPort("bias")}
    measured = {"body_state": inertial.GetOutputPort("body_state"),
                "air_velocity_B": inertial.GetOutputPort("air_velocity_B"),
                "crank_angle": body_sensor.GetOutputPort("crank_angle")}  # the motor's encoder
    if model is not None:
        cycle = builder.AddSystem(CycleStateEstimator(
            model, periodic_history(scenario, cycle_filter_samples(sensing, model),
                                    field="scenario.sensing.estimator.cycle_filter"),
            inertial.period, sensing.estimator))
        for name in ("cycle_state", "cycle_state_covariance", "estimate"):
            builder.Connect(inertial.GetOutputPort(name), cycle.GetInputPort(name))
        builder.Connect(regulator_state, cycle.GetInputPort("regulator_state"))
        measured.update(body_state=cycle.GetOutputPort("body_state"), air_velocity_B=cycle.GetOutputPort("air_velocity_B"))
        logged.update(cycle_state_estimate=cycle.GetOutputPort("cycle_state"),
                      cycle_state_std=cycle.GetOutputPort("cycle_state_std"))
    if sensing.position_fix.enabled:
        fix = builder.AddSystem(PositionFix(sensing.position_fix, int(aerobat.body.index()), sensing.seed))
        builder.Connect(aerobat.plant.get_body_poses_output_port(), fix.GetInputPort("body_poses"))
        logged["position_fix_W"] = measured["position_W"] = fix.GetOutputPort("position_W")
    return {"measured": measured, "logged": logged}
