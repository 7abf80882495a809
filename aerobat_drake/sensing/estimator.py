"""The estimator between the robot's sensors (imu.py) and its controllers: an inertial navigation filter at the
IMU's rate, and for the cycle MPC a Kalman filter on the flap-cycle map that estimates each cycle's starting
state from the map's prediction over the cycle and the inertial filter's estimates against the periodic
flight's own swing.

    ImuSampler ──ω_m, f_m──┐
    AirspeedSensor ──v_m───┴─> InertialEstimator (1 kHz) ──body_state, air_velocity_B──> a controller
                                     │ cycle_state (8), its covariance
                                     v
    regulators, command ──> CycleStateEstimator (Kalman filter on the map, per cycle) ──body_state,
                                                                    air_velocity_B at the cycle's start──> CycleMPC

**InertialEstimator**: a multiplicative (error-state) extended Kalman filter, strap-down. Its nominal state
is the attitude R_WB (a quaternion), the air velocity v in B, the air-data probe's lag state m, and the
gyroscope's and accelerometer's biases b_g, b_a; its 15 errors are δθ (R = R̂·Exp(δθ), in B), δv, δm, δb_g,
δb_a. Between samples it integrates the IMU (Heun's rule over consecutive samples):

    Ṙ = R [ω_m − b_g]×,   v̇ = f_m − b_a + R_BW g − ω × v   (the air is still or uniform; a gust is
    process noise),   ṁ = (v − m)/τ,

and at every sample it corrects with the probe's reading m + noise. The flapping is not noise to it: the
body's 12 g accelerations and ±4 rad/s pitch rates are measured and integrated, and gravity enters through
v̇ — the attitude is observed through the air velocity's response to gravity (about 0.17 m/s² per degree of
tilt), not from the accelerometer taken as a plumb line, which the flapping's accelerations would swamp.
Why this and not a library: `ahrs` (PyPI) filters (Madgwick, Mahony, its EKF) and the common complementary
filters take the accelerometer as gravity, wrong here by up to 12 g; Drake's estimators
(systems.estimators: Luenberger observer, steady-state Kalman filter) are for linear time-invariant
plants, not a rotation. Limits: the accelerometer's bias along x and y is told apart from a pitch or roll
error only as the attitude changes (roll in the bank, the pitch's swing within each beat), so a bias b
leaves up to b/g of tilt error; the yaw has no reference (no magnetometer) and is carried from the start.

**CycleStateEstimator**: the cycle MPC reads the body once per wing beat, at its start, and the flapping swings
the body within every beat (pitch by ±2.5°, its rate by ±3 rad/s), so one sample of a filtered signal is late
(the chain of 1 kHz samples makes the inertial filter's estimate 2 ms old at the cycle's start: 16°/s of
pitch rate) and noisy. This filter subtracts the periodic flight's own within-cycle history x*(φ)
(x = [roll, pitch, ω_B, v in the heading frame], recorded from one cycle of the trimmed flight the
flap-cycle model was linearised at, as a function of the generator's crank phase φ = t mod T) from the
inertial filter's estimates, fits a line in time to what is left over the last `cycle_fit_window` of the
beat and takes its value at the beat's end (the next cycle's start) as a measurement of x_{k+1} − x*; its
covariance is the inertial filter's reported covariance there plus the fit's. With `cycle_map_prediction`
it is a Kalman filter on the map: it fuses that measurement with the map's prediction,

    x_{k+1} − x* = A (x_k − x*) + (B_held − B_step)(ℓ_k − L*) + B_step (ℓ_{k+1} − L*) + w_k,   w_k ~ N(0, Q_map),

(ℓ_{k+1}, the lengths the servos reached, for the command Ω_k, as the map assumes), Q_map the linear map's
one-cycle prediction error measured along the default banking turn. By default it does not: that error is
mostly systematic in the bank (EstimatorConfig.cycle_map_prediction), and a constant tilt error of the
inertial filter is, to the map, indistinguishable from a constant error of the map itself (a measurement bias
c looks like a model error (I − A) c), so the map cannot remove what an accelerometer
bias leaves. It outputs the posterior (or the measurement) at each cycle's start.
"""


import dataclasses
import math

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RollPitchYaw, RotationMatrix
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

from aerobat_drake.config import check_length, check_nonnegative, check_positive

NUM_ERRORS = 15
"""δθ (3), δv (3), δm (3), δb_g (3), δb_a (3)."""
_THETA, _V, _M, _BG, _BA = (slice(3 * i, 3 * i + 3) for i in range(5))
ESTIMATE_NAMES = ("roll", "pitch", "yaw", "wx_B", "wy_B", "wz_B", "vx_B", "vy_B", "vz_B", "bgx", "bgy", "bgz",
                  "bax", "bay", "baz", "time")
"""Entries of the inertial filter's `estimate` output."""


@dataclasses.dataclass
class EstimatorConfig:
    """The estimator's own settings (the sensors' noise model is the sensors' configs: the filter is tuned to
    the IMU it flies with); SI units, radians."""

    velocity_process_noise: float = 0.03
    """White acceleration on the air velocity that the strap-down model leaves out, m/s²/√Hz: the 1 kHz
    samples of the flapping's accelerations integrated by Heun's rule (their error is periodic and bounded:
    a few mm/s) and a non-uniform wind. On the banking turn at the datasheet's noise, 0.03 gives a roll and
    pitch NEES of 0.5–1.7 (2 expected) and 0.1 an over-cautious 0.3–0.8 with a slower filter (0.65° of roll
    error where 0.03 leaves 0.4°)."""
    initial_attitude_std: list[float] = dataclasses.field(default_factory=lambda: [math.radians(2.0)] * 2 + [
        math.radians(5.0)])
    """Prior standard deviation of the attitude error about x, y, z of B, rad."""
    initial_velocity_std: float = 0.3
    """Prior standard deviation of each air-velocity component, m/s."""
    cycle_fit_window: float = 0.005
    """The cycle filter's measurement is a line fitted to the inertial filter's residuals from the periodic
    flight over this window before each cycle's end, s: within a beat the gait's change and the bank change
    the swing itself, so that the residual is far from a line over the whole beat (on the banking turn, a
    fit over the whole beat errs by 22°/s RMS in roll rate, over the last 5 ms by 1°/s, where the last
    estimate alone, 2 ms old at the cycle's start, errs by 16°/s in pitch rate)."""
    cycle_filter: bool = True
    """Give the cycle MPC the cycle filter's estimate of each cycle's start (False: the inertial filter's last
    estimate, read at the cycle's start)."""
    cycle_map_prediction: bool = False
    """Fuse the cycle filter's measurement with the flap-cycle map's prediction (a Kalman filter on the map);
    False: the measurement alone. Off by default: along the banking turn the linear map's one-cycle
    prediction error is mostly systematic (mean / RMS: roll 0.0016 / 0.0038 rad, pitch 0.0103 / 0.0129 rad
    per cycle: the bank and the turn are far from the level flight it was linearised at), which the filter
    takes for white noise, and a constant tilt error of the inertial filter is to it a constant error of the
    map. Flown once at the datasheet's noise it helps a little (0.43° of attitude error at the cycle's start,
    0.49° without); over many seeds it is not measured (docs/sensors.md)."""
    map_process_noise_std: list[float] = dataclasses.field(default_factory=lambda: [
        0.0038, 0.0129, 0.0275, 0.0972, 0.0351, 0.0109, 0.0088, 0.0314])
    """√diag(Q_map) for x = [roll, pitch, ωx, ωy, ωz, vx, vy, vz] (rad, rad/s, m/s): the RMS one-cycle
    prediction error of the shipped flap-cycle map along the default banking turn flown on the true state
    (50 cycles; largest in the bank and the turn)."""

    def validate(self, path: str) -> None:
        check_nonnegative(f"{path}.velocity_process_noise", self.velocity_process_noise)
        check_length(f"{path}.initial_attitude_std", self.initial_attitude_std, 3)
        for k, std in enumerate(self.initial_attitude_std):
            check_positive(f"{path}.initial_attitude_std[{k}]", std)
        check_positive(f"{path}.initial_velocity_std", self.initial_velocity_std)
        check_positive(f"{path}.cycle_fit_window", self.cycle_fit_window)
        check_length(f"{path}.map_process_noise_std", self.map_process_noise_std, 8)
        for k, std in enumerate(self.map_process_noise_std):
            check_positive(f"{path}.map_process_noise_std[{k}]", std)


def _skew(w) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _exp(phi) -> np.ndarray:
    """Exp of so(3): the rotation matrix of the rotation vector `phi` (Rodrigues)."""
    angle = float(np.linalg.norm(phi))
    K = _skew(phi)
    if angle < 1e-9:
        return np.eye(3) + K
    return np.eye(3) + math.sin(angle) / angle * K + (1 - math.cos(angle)) / angle**2 * K @ K


def rpy_jacobian(rpy) -> np.ndarray:
    """J (3, 3): δ[roll, pitch, yaw] = J δθ for R = R̂·Exp(δθ) (δθ in B) at Drake RollPitchYaw `rpy`."""
    angles = RollPitchYaw(rpy)
    return np.column_stack([angles.CalcRpyDtFromAngularVelocityInChild(e) for e in np.eye(3)])


def heading_rotation(roll: float, pitch: float) -> np.ndarray:
    """R_HB (3, 3): B into the heading frame H (W turned by the yaw), = R_y(pitch) R_x(roll)."""
    return RollPitchYaw(roll, pitch, 0.0).ToRotationMatrix().matrix()


class InertialEstimator(LeafSystem):
    """The multiplicative EKF of the module docstring, stepped at the IMU's samples.

    Input ports ``gyro`` (3, rad/s), ``accel`` (3, m/s²), ``airspeed`` (3, m/s in B): the sensors' held samples.
    Output ports (the estimate at the time of the last sample it processed, `time`; −1 before its first step):

    - ``body_state`` (6): [roll, pitch, yaw] of R̂_WB (Drake RollPitchYaw, rad) and ω̂_B = ω_m − b̂_g (rad/s);
    - ``air_velocity_B`` (3, m/s);
    - ``estimate`` (16): ESTIMATE_NAMES;
    - ``cycle_state`` (8) [roll, pitch, ω_B, v in the heading frame] and ``cycle_state_covariance`` (64, row
      major): its reported covariance (the gyroscope's white noise left out: what a fit over many samples
      averages away), for the cycle filter;
    - ``attitude_covariance`` (9, row major): of the [roll, pitch, yaw] error, rad².

    Discrete state: [q_WB (4: w, x, y, z), v, m, b_g, b_a, last gyro and accelerometer samples (6), time,
    started, P (225)]. It steps every `period` from t = period on, each step processing the samples taken one
    period earlier (the sensors' samples are held from their own update).

    Args:
        imu: the IMU's noise model (imu.ImuConfig: densities, bias spreads and walks).
        airspeed: the probe's (imu.AirspeedConfig: noise, lag).
        config: EstimatorConfig.
        gravity_W: (3) m/s².
        initial_rpy: the prior attitude at t = 0, rad; biases start at zero.
        initial_air_velocity_B: the prior air velocity at t = 0, m/s in B.
    """

    def __init__(self, imu, airspeed, config: EstimatorConfig, gravity_W, initial_rpy, initial_air_velocity_B):
        super().__init__()
        config.validate("estimator")
        self.set_name("inertial_estimator")
        self._dt = imu.period
        self._g = np.asarray(gravity_W, dtype=float)
        self._decay = math.exp(-self._dt / airspeed.time_constant)
        self._gyro_white_var = imu.gyro_noise_density**2 * imu.rate
        # Continuous white-noise densities (squared) of [gyro, accel, velocity, gyro bias walk, accel bias walk].
        self._densities = np.repeat([imu.gyro_noise_density**2, imu.accel_noise_density**2,
                                     config.velocity_process_noise**2, imu.gyro_bias_random_walk**2,
                                     imu.accel_bias_random_walk**2], 3)
        self._measurement_var = max(airspeed.noise_std**2, 1e-12)
        self._gyro = self.DeclareVectorInputPort("gyro", 3)
        self._accel = self.DeclareVectorInputPort("accel", 3)
        self._airspeed = self.DeclareVectorInputPort("airspeed", 3)
        q = RollPitchYaw(initial_rpy).ToQuaternion().wxyz()
        v = np.asarray(initial_air_velocity_B, dtype=float)
        P = np.diag(np.concatenate([np.square(config.initial_attitude_std), np.full(6, config.initial_velocity_std**2),
                                    np.full(3, max(imu.gyro_bias_std, 1e-6)**2),
                                    np.full(3, max(imu.accel_bias_std, 1e-6)**2)]))
        self._state = self.DeclareDiscreteState(np.concatenate([q, v, v, np.zeros(12), [-1.0, 0.0], P.ravel()]))
        ticket = {self.discrete_state_ticket(self._state)}
        self.DeclareVectorOutputPort("body_state", 6, self._calc_body_state, ticket)
        self.DeclareVectorOutputPort("air_velocity_B", 3, lambda c, o: o.SetFromVector(self._unpack(c)[1]), ticket)
        self.DeclareVectorOutputPort("estimate", len(ESTIMATE_NAMES), self._calc_estimate, ticket)
        self.DeclareVectorOutputPort("cycle_state", 8, lambda c, o: o.SetFromVector(self.cycle_state(c)[0]), ticket)
        self.DeclareVectorOutputPort("cycle_state_covariance", 64,
                                     lambda c, o: o.SetFromVector(self.cycle_state(c)[1].ravel()), ticket)
        self.DeclareVectorOutputPort("attitude_covariance", 9, self._calc_attitude_covariance, ticket)
        self.DeclarePeriodicDiscreteUpdateEvent(self._dt, self._dt, self._update)

    @property
    def period(self) -> float:
        return self._dt

    def _unpack(self, context: Context):
        """(R̂_WB (3, 3), v, m, b_g, b_a, last samples (6), time, started, P (15, 15))."""
        x = context.get_discrete_state(self._state).get_value()
        q = x[:4] / np.linalg.norm(x[:4])
        R = RotationMatrix(Quaternion(q)).matrix()
        return R, x[4:7], x[7:10], x[10:13], x[13:16], x[16:22], x[22], x[23], x[24:].reshape(NUM_ERRORS, NUM_ERRORS)

    def _calc_body_state(self, context: Context, output: BasicVector) -> None:
        R, _, _, b_g, _, last, *_ = self._unpack(context)
        output.SetFromVector(np.concatenate([RollPitchYaw(RotationMatrix(R)).vector(), last[:3] - b_g]))

    def _calc_estimate(self, context: Context, output: BasicVector) -> None:
        R, v, _, b_g, b_a, last, time, *_ = self._unpack(context)
        output.SetFromVector(np.concatenate([RollPitchYaw(RotationMatrix(R)).vector(), last[:3] - b_g, v, b_g, b_a,
                                             [time]]))

    def _calc_attitude_covariance(self, context: Context, output: BasicVector) -> None:
        R, *_, P = self._unpack(context)
        J = rpy_jacobian(RollPitchYaw(RotationMatrix(R)).vector())
        output.SetFromVector((J @ P[_THETA, _THETA] @ J.T).ravel())

    def cycle_state(self, context: Context) -> tuple[np.ndarray, np.ndarray]:
        """(x (8) = [roll, pitch, ω_B, v_H], its covariance (8, 8)) from the estimate (class docstring)."""
        R, v, _, b_g, _, last, _, _, P = self._unpack(context)
        rpy = RollPitchYaw(RotationMatrix(R)).vector()
        R_HB = heading_rotation(rpy[0], rpy[1])
        v_H = R_HB @ v
        J = rpy_jacobian(rpy)
        # x's errors in terms of the filter's: δrpy = J δθ, δω = −δb_g, δv_H = R_HB (δv − [v]× δθ) − δψ e_z × v_H.
        S = np.zeros((8, NUM_ERRORS))
        S[:2, _THETA] = J[:2]
        S[2:5, _BG] = -np.eye(3)
        S[5:8, _THETA] = -R_HB @ _skew(v) - np.outer(np.cross([0.0, 0.0, 1.0], v_H), J[2])
        S[5:8, _V] = R_HB
        return np.concatenate([rpy[:2], last[:3] - b_g, v_H]), S @ P @ S.T

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        R, v, m, b_g, b_a, last, time, started, P = self._unpack(context)
        gyro, accel = self._gyro.Eval(context), self._accel.Eval(context)
        if started:
            R, v, m, P = self._propagate(R, v, m, b_g, b_a, last, gyro, accel, P)
            time += self._dt
        else:
            time = context.get_time() - self._dt
        # The probe's reading y = m + noise: H picks δm.
        S = P[_M, _M] + self._measurement_var * np.eye(3)
        K = np.linalg.solve(S, P[_M, :]).T
        dx = K @ (self._airspeed.Eval(context) - m)
        I_KH = np.eye(NUM_ERRORS)
        I_KH[:, _M] -= K
        P = I_KH @ P @ I_KH.T + self._measurement_var * K @ K.T
        R = R @ _exp(dx[_THETA])
        v, m, b_g, b_a = v + dx[_V], m + dx[_M], b_g + dx[_BG], b_a + dx[_BA]
        q = RotationMatrix(R).ToQuaternion().wxyz()
        discrete_state.get_mutable_vector(self._state).SetFromVector(np.concatenate(
            [q, v, m, b_g, b_a, gyro, accel, [time, 1.0], (0.5 * (P + P.T)).ravel()]))

    def _propagate(self, R, v, m, b_g, b_a, last, gyro, accel, P):
        """The nominal state and P one period on, over the samples `last` (then) and `gyro`, `accel` (now)."""
        dt, g = self._dt, self._g
        w0, w1 = last[:3] - b_g, gyro - b_g
        f0, f1 = last[3:] - b_a, accel - b_a
        R1 = R @ _exp(0.5 * dt * (w0 + w1))
        a0 = f0 + R.T @ g - np.cross(w0, v)
        v_predicted = v + dt * a0
        v1 = v + 0.5 * dt * (a0 + f1 + R1.T @ g - np.cross(w1, v_predicted))
        m1 = self._decay * m + (1 - self._decay) * v1
        w = 0.5 * (w0 + w1)
        A = np.zeros((NUM_ERRORS, NUM_ERRORS))
        A[_THETA, _THETA] = -_skew(w)
        A[_THETA, _BG] = -np.eye(3)
        A[_V, _THETA] = _skew(R1.T @ g)
        A[_V, _V] = -_skew(w)
        A[_V, _BG] = -_skew(v1)
        A[_V, _BA] = -np.eye(3)
        F = np.eye(NUM_ERRORS) + dt * A
        F[_M] = (1 - self._decay) * F[_V]
        F[_M, _M] += self._decay * np.eye(3)
        # Noise inputs [gyro, accel, velocity, gyro bias walk, accel bias walk], each 3.
        G = np.zeros((NUM_ERRORS, 15))
        G[_THETA, 0:3] = -np.eye(3)
        G[_V, 0:3] = -_skew(v1)
        G[_V, 3:6] = -np.eye(3)
        G[_V, 6:9] = np.eye(3)
        G[_BG, 9:12] = np.eye(3)
        G[_BA, 12:15] = np.eye(3)
        G[_M] = (1 - self._decay) * G[_V]
        P = F @ P @ F.T + dt * (G * self._densities) @ G.T
        return R1, v1, m1, P


class CycleStateEstimator(LeafSystem):
    """The Kalman filter on the flap-cycle map of the module docstring.

    Input ports ``cycle_state`` (8) and ``cycle_state_covariance`` (64) and ``estimate`` (16) of an
    InertialEstimator, and ``regulator_state`` (12: L, L̇; the servos' own position sensors). The command Ω_k
    of the map's prediction is taken as the lengths the servos reached at the next cycle's start, ℓ_{k+1}, as
    the map itself assumes (they settle within a cycle).
    Output ports, the posterior at the latest cycle start (at a cycle's start t = kT, computed from the state
    before the update there, which is what a controller sampled then reads):

    - ``body_state`` (6): [roll, pitch] of the posterior, the inertial filter's yaw, ω_B;
    - ``air_velocity_B`` (3): the posterior's v_H turned into B;
    - ``cycle_state`` (8) and ``cycle_state_std`` (8): the posterior x_k and √diag of its covariance.

    Discrete state: [k (cycle of the posterior), δx⁺ (8), P⁺ (64), ℓ_k (6), the fit's sums (n, Σs, Σs², Σr, Σs·r,
    Σr²: 3 + 3·8)].
    It reads its inputs every `sample_period` (the inertial filter's), from t = 0.

    Args:
        model: the controller's FlapCycleModel (A, B_held, B_step, x*, L*, T).
        history: x*(φ) (flight.periodic_orbit) at φ = j·sample_period (T/sample_period + 1 rows).
        config: EstimatorConfig (Q_map; the prior covariance from its initial standard deviations).
    """

    _FIT = 1 + 2 + 3 * 8  # n, Σs, Σs², Σr, Σs·r, Σr²

    def __init__(self, model, history: np.ndarray, sample_period: float, config: EstimatorConfig):
        super().__init__()
        config.validate("estimator")
        self.set_name("cycle_state_estimator")
        self._model, self._history, self._dt = model, np.asarray(history, dtype=float), sample_period
        self._samples = len(self._history) - 1
        if abs(self._samples * sample_period - model.period) > 1e-9:
            raise ValueError(f"CycleStateEstimator: the history has {self._samples} samples of {sample_period} s, "
                             f"not one cycle of {model.period} s")
        self._Q = np.diag(np.square(config.map_process_noise_std))
        self._window, self._map_prediction = config.cycle_fit_window, config.cycle_map_prediction
        P0 = np.diag(np.concatenate([np.square(config.initial_attitude_std[:2]), np.square(config.map_process_noise_std[2:5]),
                                     np.full(3, config.initial_velocity_std**2)]))
        self._inputs = {name: self.DeclareVectorInputPort(name, size) for name, size in (
            ("cycle_state", 8), ("cycle_state_covariance", 64), ("estimate", len(ESTIMATE_NAMES)),
            ("regulator_state", 12))}
        self._state = self.DeclareDiscreteState(np.concatenate([[0.0], np.zeros(8), P0.ravel(), model.lengths,
                                                                np.zeros(self._FIT)]))
        dependencies = {self.discrete_state_ticket(self._state), self.time_ticket(), self.all_input_ports_ticket()}
        self.DeclareVectorOutputPort("body_state", 6, self._calc_body_state, dependencies)
        self.DeclareVectorOutputPort("air_velocity_B", 3, self._calc_air_velocity, dependencies)
        self.DeclareVectorOutputPort("cycle_state", 8, lambda c, o: o.SetFromVector(model.state + self.posterior(c)[1]),
                                     dependencies)
        self.DeclareVectorOutputPort("cycle_state_std", 8,
                                     lambda c, o: o.SetFromVector(np.sqrt(np.diag(self.posterior(c)[2]))), dependencies)
        self.DeclarePeriodicDiscreteUpdateEvent(sample_period, 0.0, self._update)

    def _unpack(self, context: Context):
        x = context.get_discrete_state(self._state).get_value()
        return int(round(x[0])), x[1:9], x[9:73].reshape(8, 8), x[73:79], x[79:]

    def _cycle(self, context: Context) -> int:
        """The index of the latest cycle start at the context's time."""
        return int(math.floor(context.get_time() / self._model.period + 1e-9))

    def posterior(self, context: Context) -> tuple[int, np.ndarray, np.ndarray]:
        """(k, δx⁺_k (8), P⁺_k (8, 8)) at the latest cycle start k; at t = kT computed from the state before
        the update there (the map's prediction from cycle k − 1 and the fit over that cycle)."""
        k_posterior, dx, P, lengths, fit = self._unpack(context)
        k = self._cycle(context)
        if k == k_posterior:
            return k, dx, P
        m = self._model
        command = self._inputs["regulator_state"].Eval(context)[:6]
        dx = m.A @ dx + (m.B_held - m.B_step) @ (lengths - m.lengths) + m.B_step @ (command - m.lengths)
        P = m.A @ P @ m.A.T + self._Q
        measured = self._fit(context, self._with_current(context, fit, k * m.period))
        if measured is not None and not self._map_prediction:
            dx, P = measured
        elif measured is not None:
            z, R_z = measured
            K = np.linalg.solve(P + R_z, P).T
            dx = dx + K @ (z - dx)
            P = (np.eye(8) - K) @ P
        return k, dx, 0.5 * (P + P.T)

    def _with_current(self, context: Context, fit: np.ndarray, t_end: float) -> np.ndarray:
        """The fit's sums with the inertial filter's current estimate added, if it lies in the window before
        t_end (and it has one: its time is −1 before its first step)."""
        s, r = self._residual(context, t_end)
        if s < -self._window - 1e-9:
            return fit
        return fit + np.concatenate([[1.0, s, s * s], r, s * r, r * r])

    def _fit(self, context: Context, fit: np.ndarray):
        """(z, R_z): the line through the cycle's residuals x̂ − x*(φ) at t_end, with its covariance (the inertial
        filter's reported covariance at its last estimate plus the fit's), or None with fewer than 3 samples."""
        n, s1, s2 = fit[:3]
        if n < 3:
            return None
        sr, ssr, srr = fit[3:11], fit[11:19], fit[19:27]
        determinant = n * s2 - s1**2
        a = (s2 * sr - s1 * ssr) / determinant
        b = (n * ssr - s1 * sr) / determinant
        scatter = np.maximum(srr - a * sr - b * ssr, 0.0) / max(n - 2, 1)
        covariance = self._inputs["cycle_state_covariance"].Eval(context).reshape(8, 8)
        return a, covariance + np.diag(scatter * s2 / determinant)

    def _residual(self, context: Context, t_end: float) -> tuple[float, np.ndarray]:
        """(s, r): the inertial filter's estimate's time relative to t_end, and its residual from x*(φ)."""
        t = self._inputs["estimate"].Eval(context)[-1]
        if t < 0:
            return -np.inf, np.zeros(8)
        j = int(round((t % self._model.period) / self._dt)) % self._samples
        return t - t_end, self._inputs["cycle_state"].Eval(context) - self._history[j]

    def _calc_body_state(self, context: Context, output: BasicVector) -> None:
        _, dx, _ = self.posterior(context)
        x = self._model.state + dx
        output.SetFromVector(np.concatenate([x[:2], [self._inputs["estimate"].Eval(context)[2]], x[2:5]]))

    def _calc_air_velocity(self, context: Context, output: BasicVector) -> None:
        _, dx, _ = self.posterior(context)
        x = self._model.state + dx
        output.SetFromVector(heading_rotation(x[0], x[1]).T @ x[5:8])

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        k_posterior, dx, P, lengths, fit = self._unpack(context)
        k = self._cycle(context)
        if k != k_posterior:  # a cycle starts: commit the posterior (the current estimate in the ending cycle's
            k_posterior, dx, P = self.posterior(context)  # fit), hold ℓ_k, start a new fit
            lengths = self._inputs["regulator_state"].Eval(context)[:6]
            fit = np.zeros(self._FIT)
        else:
            fit = self._with_current(context, fit, (k_posterior + 1) * self._model.period)
        discrete_state.get_mutable_vector(self._state).SetFromVector(
            np.concatenate([[k_posterior], dx, P.ravel(), lengths, fit]))
