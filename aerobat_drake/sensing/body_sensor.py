"""What the controller measures, read from the plant: the body's attitude and angular velocity, the crank
angle, and the body's velocity relative to the air (a perfect-state sensor, whatever the body's mount),
and the seeded noise and bias that a scenario may add to the attitude and rates."""

import dataclasses

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.math import SpatialVelocity
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

from aerobat_drake.config import check_length, check_nonnegative, check_positive, check_seed
from aerobat_drake.robot.plant import AerobatPlant

SENSOR_NOISE_STREAM = 2
"""Mixed into the sensor noise's seed so that its noise is independent of other seeded noise of a flight."""


class BodySensor(LeafSystem):
    """Input ports ``body_poses`` and ``body_spatial_velocities`` (the plant's ports of those names),
    ``plant_state`` (the plant's [q, v]) and ``wind_velocity_W`` (3, m/s; unconnected: still air). Output ports:

    - ``body_state`` (6): [roll, pitch, yaw] of R_WB (Drake RollPitchYaw, rad) and ω_B, the body's angular
      velocity expressed in B (rad/s);
    - ``crank_angle`` (1): θ1 of the left crank, rad;
    - ``air_velocity_B`` (3): velocity of the body origin relative to the air, expressed in B, m/s;
    - ``position_W`` (3): p_WB, the body's origin (its centre of mass) in W, m.
    """

    def __init__(self, aerobat: AerobatPlant):
        super().__init__()
        self.set_name("body_sensor")
        self._body = int(aerobat.body.index())
        self._crank = aerobat.position_indices(["left_crank_joint"])[0]
        self._poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self._velocities = self.DeclareAbstractInputPort("body_spatial_velocities",
                                                         AbstractValue.Make([SpatialVelocity()]))
        self._state = self.DeclareVectorInputPort("plant_state", aerobat.plant.num_multibody_states())
        self._wind = self.DeclareVectorInputPort("wind_velocity_W", 3)
        kinematics = {self.input_port_ticket(p.get_index()) for p in (self._poses, self._velocities)}
        self.DeclareVectorOutputPort("body_state", 6, self._calc_body_state, kinematics)
        self.DeclareVectorOutputPort("crank_angle", 1, self._calc_crank_angle,
                                     {self.input_port_ticket(self._state.get_index())})
        self.DeclareVectorOutputPort("air_velocity_B", 3, self._calc_air_velocity,
                                     kinematics | {self.input_port_ticket(self._wind.get_index())})
        self.DeclareVectorOutputPort("position_W", 3, self._calc_position, kinematics)

    def connect(self, builder, aerobat: AerobatPlant) -> None:
        """Connects the plant's ports to this sensor's inputs (the wind is left to the caller)."""
        plant = aerobat.plant
        builder.Connect(plant.get_body_poses_output_port(), self._poses)
        builder.Connect(plant.get_body_spatial_velocities_output_port(), self._velocities)
        builder.Connect(plant.get_state_output_port(), self._state)

    def get_wind_velocity_input_port(self):
        return self._wind

    def _calc_body_state(self, context: Context, output: BasicVector) -> None:
        R_WB = self._poses.Eval(context)[self._body].rotation()
        w_W = self._velocities.Eval(context)[self._body].rotational()
        output.SetFromVector(np.concatenate([RollPitchYaw(R_WB).vector(), R_WB.inverse() @ w_W]))

    def _calc_crank_angle(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector([self._state.Eval(context)[self._crank]])

    def _calc_position(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._poses.Eval(context)[self._body].translation())

    def _calc_air_velocity(self, context: Context, output: BasicVector) -> None:
        v_W = self._velocities.Eval(context)[self._body].translational()
        if self._wind.HasValue(context):
            v_W = v_W - self._wind.Eval(context)
        output.SetFromVector(self._poses.Eval(context)[self._body].rotation().inverse() @ v_W)


class CycleMeanFilter(LeafSystem):
    """The flap-cycle mean of a measured signal, for a controller that acts on the gait cycle's scale.

    The flapping swings the body's attitude, rates and velocity within every cycle (pitch by several
    degrees, the pitch rate by ~1 rad/s); a controller whose prediction is cycle-averaged must see the
    cycle-mean state, not the phase of that swing. Every `period` this system stores its input; its output
    is the mean over the last flap cycle T = N·period (trapezoidal rule over the N + 1 samples), corrected
    for the half-cycle lag of a moving average:

        x̂(t) = (1/N) [x(t − T)/2 + Σ_{k=1}^{N−1} x(t − k·period) + x(t)/2] + (x(t) − x(t − T))/2,

    which is exact for a linear trend plus any T-periodic signal sampled at N points per cycle. Entries
    listed in `angles` are unwrapped against the current sample first (so a yaw through ±π averages right).

    Input port ``u`` (size), output port ``y`` (size, direct feedthrough of u: the current sample enters).
    Discrete state: the last N samples (oldest first). `set_history` fills it, e.g. with a trimmed flight's
    own cycle so that a run starting in that flight sees its cycle mean from the first tick; by default the
    history is the first input held.
    """

    def __init__(self, size: int, cycle: float, period: float, angles=(), name: str = "cycle_mean_filter"):
        super().__init__()
        samples = cycle / period
        if not (samples >= 2 and abs(samples - round(samples)) < 1e-6):
            raise ValueError(f"CycleMeanFilter: the cycle ({cycle} s) must be a whole number >= 2 of sampling "
                             f"periods ({period} s)")
        self.set_name(name)
        self._n, self._size = int(round(samples)), size
        self._angles = np.asarray(angles, dtype=int)
        self._input = self.DeclareVectorInputPort("u", size)
        self._history = self.DeclareDiscreteState(np.zeros(self._n * size + 1))
        self.DeclareVectorOutputPort("y", size, self._calc_output,
                                     {self._input.ticket(), self.discrete_state_ticket(self._history)})
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._store)

    @property
    def samples_per_cycle(self) -> int:
        """N."""
        return self._n

    def set_history(self, context: Context, samples) -> None:
        """Sets the stored cycle: (N, size) samples at t − N·period … t − period, oldest first."""
        samples = np.asarray(samples, dtype=float)
        if samples.shape != (self._n, self._size):
            raise ValueError(f"CycleMeanFilter.set_history needs ({self._n}, {self._size}) samples, got {samples.shape}")
        context.SetDiscreteState(self._history, np.concatenate([samples.ravel(), [1.0]]))

    def _samples(self, context: Context, current: np.ndarray) -> np.ndarray:
        state = context.get_discrete_state(self._history).get_value()
        if state[-1] != 1.0:  # no history yet: the current sample held
            return np.tile(current, (self._n, 1))
        samples = state[:-1].reshape(self._n, self._size).copy()
        if self._angles.size:
            a = self._angles
            samples[:, a] += 2 * np.pi * np.round((current[a] - samples[:, a]) / (2 * np.pi))
        return samples

    def _calc_output(self, context: Context, output: BasicVector) -> None:
        current = self._input.Eval(context)
        samples = self._samples(context, current)
        mean = (0.5 * samples[0] + samples[1:].sum(axis=0) + 0.5 * current) / self._n
        output.SetFromVector(mean + 0.5 * (current - samples[0]))

    def _store(self, context: Context, discrete_state) -> None:
        current = self._input.Eval(context)
        samples = self._samples(context, current)
        discrete_state.get_mutable_vector(self._history).SetFromVector(
            np.concatenate([samples[1:].ravel(), current, [1.0]]))


@dataclasses.dataclass
class SensorNoiseConfig:
    """Noise and bias on the body state the controller sees (``body_state``: roll, pitch, yaw of R_WB and
    ω_B); all off by default. The noise is Gaussian, white from one controller sample to the next."""

    attitude_std: float = 0.0
    """Standard deviation of the noise on each of roll, pitch and yaw, rad."""
    rate_std: float = 0.0
    """Standard deviation of the noise on each component of ω_B, rad/s."""
    attitude_bias: list[float] = dataclasses.field(default_factory=lambda: [0.0, 0.0, 0.0])
    """Constant error of [roll, pitch, yaw], rad."""
    rate_bias: list[float] = dataclasses.field(default_factory=lambda: [0.0, 0.0, 0.0])
    """Constant error of ω_B, rad/s."""
    seed: int = 0
    """Seed of the noise."""

    def validate(self, path: str) -> None:
        check_nonnegative(f"{path}.attitude_std", self.attitude_std)
        check_nonnegative(f"{path}.rate_std", self.rate_std)
        check_length(f"{path}.attitude_bias", self.attitude_bias, 3)
        check_length(f"{path}.rate_bias", self.rate_bias, 3)
        check_seed(f"{path}.seed", self.seed)

    @property
    def enabled(self) -> bool:
        return bool(self.attitude_std > 0 or self.rate_std > 0 or any(self.attitude_bias) or any(self.rate_bias))


class SensorNoise(LeafSystem):
    """Adds the noise and bias of a SensorNoiseConfig to a measured body state.

    Input port ``body_state`` (6: roll, pitch, yaw, rad; ω_B, rad/s), output port ``body_state`` (6, the
    input plus the error; direct feedthrough). The error is held in discrete state and drawn anew every
    `period` (s; the controller's sampling period, so that each of its samples sees a fresh draw):
    e[n] = bias + σ·ν[n], with ν[n] standard normal from a generator seeded by (seed, n) alone, so a repeated
    or resumed flight sees the same noise.
    """

    def __init__(self, config: SensorNoiseConfig, period: float):
        super().__init__()
        config.validate("sensor_noise")
        check_positive("period", period)
        self.set_name("sensor_noise")
        self._period = period
        self._bias = np.concatenate([config.attitude_bias, config.rate_bias])
        self._std = np.repeat([config.attitude_std, config.rate_std], 3)
        self._seed = config.seed
        self._input = self.DeclareVectorInputPort("body_state", 6)
        self._error = self.DeclareDiscreteState(self.error(0))
        self.DeclareVectorOutputPort("body_state", 6, self._calc_output,
                                     {self._input.ticket(), self.discrete_state_ticket(self._error)})
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)

    def error(self, n: int) -> np.ndarray:
        """e[n], the error added from t = n·period (rad, rad/s)."""
        return self._bias + self._std * np.random.default_rng([self._seed, SENSOR_NOISE_STREAM, n]).standard_normal(6)

    def _calc_output(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._input.Eval(context) + context.get_discrete_state(self._error).get_value())

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        n = round(context.get_time() / self._period)
        discrete_state.get_mutable_vector(self._error).SetFromVector(self.error(n + 1))
