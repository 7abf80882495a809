"""The full model's flap-cycle map: the body's state at the start of a flap cycle → at the start of the next.

The whole cascade without a controller (plant, generator, regulator servos, Σ_Aero; diagram.py) is run
over one flap cycle T = 1/f from the generator's initial crank angle, the regulators holding their lengths
(or following a new command from the cycle's start). Sampled once per cycle at the same crank phase, the
flight is a discrete map x_{k+1} = P(x_k, Ω_k) (the stroboscopic or Poincaré map of the flapping flight):
its fixed points are the robot's periodic flights, its Jacobians at a fixed point say which modes of the
flight are unstable and how fast (eigenvalues per cycle) and what each regulator can do per cycle.

The state of the map is the free body's, at the cycle's start (the wings' joints are set assembled at the
crank angle; their motion is the linkage's):

    x = [roll, pitch, ωx, ωy, ωz, vx, vy, vz]

roll, pitch: Drake RollPitchYaw of R_WB (rad; positive pitch is nose down), ω_B the body's angular velocity
expressed in B (rad/s), v the velocity of the body's origin (its centre of mass) in the heading frame
(W turned by the body's yaw about z), m/s. The map does not depend on the yaw or the position, so they are
not carried: each cycle starts at yaw 0 and the result is expressed in the heading frame at its end.

The Wagner lag states are not part of x: each cycle starts from the *periodic* lag response of the given
`xi`; a run also returns the periodic lag response along the motion it produced (solved from the
system's own state-space form sampled along the cycle, aero.periodic_lag_response), so that iterating a
fixed-point search converges the flow together with the body's motion.

The periodic flights: `periodic_orbit` (Newton's method, the regulators held at given lengths),
`free_flight_trim` (that orbit for the free robot, and the map's Jacobians there: what aerobat-trim writes
for the cycle MPC), `stand_flight_trim` (on a stand, the lengths nearest mid-stroke that hold a mean pitch)
and `periodic_flight` (least squares over the state and all three lengths for a prescribed mean pitch and
climb rate; an analysis tool). `linearize` returns the map's Jacobians at a periodic flight.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import scipy.optimize
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.math import SpatialVelocity
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator

from aerobat_drake.aero.indicial_aero import periodic_lag_response

STATE_NAMES = ("roll", "pitch", "wx_B", "wy_B", "wz_B", "vx", "vy", "vz")
"""Entries of the map's state x."""
LONGITUDINAL = (1, 3, 5, 7)
"""Indices of [pitch, ωy, vx, vz] in x: the longitudinal flight of a symmetric gait."""
LATERAL = (0, 2, 4, 6)
"""Indices of [roll, ωx, ωz, vy] in x."""


@dataclasses.dataclass
class CycleResult:
    """One flap cycle of the full model."""

    state: np.ndarray
    """x at the end of the cycle (STATE_NAMES), in the heading frame at the end."""
    mean_roll_pitch: np.ndarray
    """Cycle-mean [roll, pitch] over the cycle's samples, rad."""
    mean_velocity_W: np.ndarray
    """Mean velocity of the body's origin over the cycle (its displacement / T) in the starting heading
    frame, m/s."""
    pitch_range: tuple[float, float]
    """Smallest and largest pitch over the cycle's samples, rad."""
    xi_periodic: np.ndarray
    """The periodic Wagner lag response along this cycle's motion, at its start."""
    duration: float
    """The cycle's length (one turn of the crank), s."""
    altitude_change: float
    """The rise of the body's origin over the cycle, m."""
    motor_work: float
    """The crank motor's mechanical work over the cycle, J (generator.MotorWork)."""


class FlapCycleMap:
    """Runs flap cycles of a scenario's diagram (built once; `scenario.control` must be False).

    Args:
        handles: from `diagram.build_diagram(scenario)`, with aerodynamics and without a controller.
        samples: samples per cycle for the cycle means and the periodic lag response.
    """

    def __init__(self, handles, samples: int = 100):
        if handles.controller is not None or handles.aero is None:
            raise ValueError("FlapCycleMap needs a diagram with aerodynamics and without a controller")
        self.handles = handles
        self.scenario = handles.scenario
        self.period = 1.0 / self.scenario.generator.frequency
        self.samples = samples
        self.simulator = Simulator(handles.diagram)
        ApplySimulatorConfig(self.scenario.simulator, self.simulator)
        self.context = self.simulator.get_mutable_context()
        self._plant = handles.aerobat.plant
        self._plant_context = self._plant.GetMyMutableContextFromRoot(self.context)
        self._aero_context = handles.aero.GetMyMutableContextFromRoot(self.context)
        self._commands = handles.diagram.GetInputPort("regulator_commands")
        self._frequency_command = handles.diagram.GetInputPort("flap_frequency_command")
        self._motor_work = handles.diagram.GetSubsystemByName("motor_work")

    def _body(self):
        """(X_WB, V_WB) of the body in W."""
        body = self.handles.aerobat.body
        return (self._plant.EvalBodyPoseInWorld(self._plant_context, body),
                self._plant.EvalBodySpatialVelocityInWorld(self._plant_context, body))

    def _start(self, x, lengths, xi, rates, wind, frequency: float) -> None:
        scenario, aerobat = self.scenario, self.handles.aerobat
        self.context.SetTime(0.0)
        rates = np.zeros(6) if rates is None else np.asarray(rates, dtype=float)
        aerobat.set_posture(self._plant_context, scenario.generator.initial_crank_angle, lengths,
                            2 * math.pi * frequency, rates)
        generator = self.handles.generator
        generator.set_frequency(generator.GetMyMutableContextFromRoot(self.context), frequency)
        self._motor_work.GetMyMutableContextFromRoot(self.context).SetDiscreteState([0.0])
        self.handles.regulators.set_state(self.handles.regulators.GetMyMutableContextFromRoot(self.context), lengths,
                                          rates)
        self.handles.diagram.GetInputPort("wind_velocity_W").FixValue(
            self.context, np.asarray(scenario.wind if wind is None else wind, dtype=float))
        R_WB = RollPitchYaw(x[0], x[1], 0.0).ToRotationMatrix()
        aerobat.set_body_state(self._plant_context, RigidTransform(R_WB, np.zeros(3)),
                               SpatialVelocity(R_WB @ np.asarray(x[2:5]), np.asarray(x[5:8])))
        self.handles.aero.set_lag_state(self._aero_context, xi)

    def run(self, x, lengths, xi, commands=None, rates=None, wind=None, frequency: float | None = None,
            frequency_command: float | None = None) -> CycleResult:
        """One cycle from state x (8) with the regulators at `lengths` (6, m) moving at `rates` (6, m/s;
        default at rest) and the Wagner states at `xi`; the regulators hold `lengths`, or follow `commands`
        (6, m) from the cycle's start. The crank turns at `frequency` (Hz; default the scenario's) at the
        start, commanded to `frequency_command` (Hz; default the same) from then on, and the cycle lasts
        one turn of it. `wind`: the wind in W for this cycle (default the scenario's), m/s."""
        lengths = np.asarray(lengths, dtype=float)
        frequency = self.scenario.generator.frequency if frequency is None else float(frequency)
        command = frequency if frequency_command is None else float(frequency_command)
        period = self.period if frequency == command == self.scenario.generator.frequency else \
            self.handles.generator.cycle_duration(frequency, command)
        self._start(x, lengths, xi, rates, wind, frequency)
        self._commands.FixValue(self.context, lengths if commands is None else np.asarray(commands, dtype=float))
        self._frequency_command.FixValue(self.context, [command])
        self.simulator.Initialize()
        aero = self.handles.aero
        n = self.samples
        A, forcing, angles = [], [], []
        for k in range(n):
            if k:
                self.simulator.AdvanceTo(period * k / n)
            ss = aero.state_space(self._aero_context)
            A.append(ss.A)
            forcing.append(ss.B @ ss.y1)
            angles.append(RollPitchYaw(self._body()[0].rotation()).vector())
        state, p_WB, work = self._end_of_cycle(period)
        angles = np.unwrap(np.array(angles), axis=0)
        xi_periodic = periodic_lag_response(np.array(A), np.array(forcing), period / n)[0]
        return CycleResult(state=state, mean_roll_pitch=angles[:, :2].mean(axis=0), mean_velocity_W=p_WB / period,
                           pitch_range=(float(angles[:, 1].min()), float(angles[:, 1].max())), xi_periodic=xi_periodic,
                           duration=period, altitude_change=float(p_WB[2]), motor_work=work)

    def _end_of_cycle(self, period: float) -> tuple[np.ndarray, np.ndarray, float]:
        """(x (8) in the heading frame at the end, p_WB (3), the motor's work) at t = `period`: the plant's
        state there if the cycle is a whole number of plant steps; else interpolated linearly in time between
        the plant's steps on either side, so that the map is smooth in the cycle's length (a turn of the
        crank at another frequency ends between two steps, and ω_B alone changes by ~1e-2 rad/s a step)."""
        h = self._plant.time_step()
        steps = period / h
        whole = abs(steps - round(steps)) <= 1e-9 * steps
        counts = [round(steps)] if whole else [math.floor(steps), math.floor(steps) + 1]
        samples = []
        for count in counts:
            # The state after `count` plant steps: it holds from the last step's event at (count − 1)·h to
            # the next one, so it is read half a step after it. (Advancing to count·h exactly would take
            # one step more or not, as the event's time rounds against the requested one.)
            self.simulator.AdvanceTo((count - 0.5) * h)
            X_WB, V_WB = self._body()
            rpy = RollPitchYaw(X_WB.rotation())
            heading = RollPitchYaw(0.0, 0.0, rpy.yaw_angle()).ToRotationMatrix().inverse()
            work = self._motor_work.GetOutputPort("motor_work").Eval(self._motor_work.GetMyContextFromRoot(self.context))
            samples.append(np.concatenate([[rpy.roll_angle(), rpy.pitch_angle()],
                                           X_WB.rotation().inverse() @ V_WB.rotational(),
                                           heading @ V_WB.translational(), X_WB.translation(), work]))
        end = samples[0] if whole else samples[0] + (steps - counts[0]) * (samples[1] - samples[0])
        return end[:8], end[8:11], float(end[11])


@dataclasses.dataclass
class PeriodicFlight:
    """A fixed point of the flap-cycle map: the full model's periodic (trimmed) flight."""

    state: np.ndarray
    """x at the start of each cycle (STATE_NAMES)."""
    regulator_lengths: np.ndarray
    """The three lengths [L3b, L5a, L5b] of both wings, m."""
    xi: np.ndarray
    """The periodic Wagner lag states at the cycle's start."""
    mean_pitch: float
    """Cycle-mean pitch, rad."""
    mean_velocity: np.ndarray
    """Cycle-mean velocity in the heading frame, m/s."""
    pitch_range: tuple[float, float]
    """Smallest and largest pitch over a cycle, rad."""
    residuals: np.ndarray
    """[x_{k+1} − x_k over the longitudinal entries (rad, rad/s, m/s, m/s), mean pitch − target (rad),
    mean climb rate − target (m/s)] at the returned point."""
    iterations: int
    frequency: float | None = None
    """The flapping frequency, Hz (None: the scenario's)."""


_SCALES = np.array([0.01, 0.1, 0.01, 0.01, 0.01, 0.01])
"""Typical sizes of the trim's residuals (rad, rad/s, m/s, m/s, rad, m/s), which scale them."""


def periodic_orbit(cycle_map: FlapCycleMap, lengths, x0, xi0, tolerance: float = 1e-2,
                   max_iterations: int = 20, frequency: float | None = None) -> tuple[np.ndarray, CycleResult]:
    """The periodic flight with the regulators held at `lengths` (3 symmetric or 6, m) and the crank at
    `frequency` (Hz; default the scenario's): Newton's method on
    x = P(x) over the longitudinal entries [pitch, ωy, vx, vz] (the lateral ones stay at x0's, zero for a
    symmetric gait), finite-difference Jacobians, until the residual is within `tolerance` of the typical
    sizes 0.01 rad, 0.1 rad/s, 0.01 m/s. Returns (x at the cycle's start, that cycle).

    Raises:
        RuntimeError: if Newton's method does not converge (naming the residual).
    """
    lengths = np.asarray(lengths, dtype=float)
    lengths = np.tile(lengths, 2) if lengths.size == 3 else lengths
    x, xi = np.array(x0, dtype=float), np.asarray(xi0, dtype=float)
    rows = list(LONGITUDINAL)
    steps = np.array([1e-3, 1e-2, 1e-3, 1e-3])
    for _ in range(max_iterations):
        result = cycle_map.run(x, lengths, xi, frequency=frequency)
        r = result.state[rows] - x[rows]
        if np.max(np.abs(r) / _SCALES[:4]) <= tolerance:
            return x, result
        J = np.zeros((4, 4))
        for j in range(4):
            dx = np.zeros(8)
            dx[rows[j]] = steps[j]
            J[:, j] = (cycle_map.run(x + dx, lengths, xi, frequency=frequency).state[rows] - result.state[rows]) / steps[j]
        step = np.linalg.solve(J - np.eye(4), -r)
        x[rows] += step / max(1.0, float(np.max(np.abs(step) / [0.05, 0.5, 0.3, 0.3])))
        xi = result.xi_periodic
    raise RuntimeError(f"periodic_orbit: no periodic flight with lengths {lengths.tolist()} m within "
                       f"{max_iterations} Newton iterations; residual {r.tolist()} (pitch, ωy, vx, vz)")


_UNKNOWN_SCALES = np.array([0.05, 0.5, 0.2, 0.2, 1e-3, 1e-3, 1e-3])
"""Typical sizes of the unknowns [pitch, ωy, vx, vz, L3b, L5a, L5b] (rad, rad/s, m/s, m, m)."""


def periodic_flight(cycle_map: FlapCycleMap, x0, lengths0, xi0, mean_pitch: float | None,
                    climb_rate: float | None = 0.0, preferred_lengths=None, preference_weight: float = 1e-3,
                    lower=None, upper=None, tolerance: float = 1e-3, outer_iterations: int = 4,
                    max_evaluations: int = 200, frequency0: float | None = None,
                    frequency_bounds: tuple[float, float] | None = None) -> PeriodicFlight:
    """The full model's trimmed flight: [pitch, ωy, vx, vz] at the cycle's start, the three symmetric
    regulator lengths and, with `frequency_bounds` (Hz), the flapping frequency, such that the flight is
    periodic with the given cycle-mean pitch (rad; None: whatever pitch it settles to) and climb rate (m/s;
    None: whatever climb or sink it settles to). The crank turns at `frequency0` (Hz; default the
    scenario's), the start of the frequency's search if it is an unknown.

    The unknowns outnumber the conditions, so the lengths are also drawn, with the small
    `preference_weight` (per half-stroke), towards `preferred_lengths` (default: mid-stroke): of the
    periodic flights the one with the most stroke left on every regulator. Solved by SciPy's bounded least
    squares (trust region, finite differences), the Wagner lag states held at a periodic response during
    each solve and updated from the solution's own cycle between solves (`outer_iterations` at most, until
    the residuals are within `tolerance` of their typical sizes).

    An analysis tool and aerobat-trim's level-flight search: each solve takes hundreds of wing beats (tens
    of minutes here). At 10 Hz, level flight at the paper's −10° mean pitch drives L5a to its minimum and
    stops there with residuals left (docs/does_it_fly.md).

    Raises:
        RuntimeError: if the residuals stay above the tolerance (naming them).
    """
    lower = np.full(3, -np.inf) if lower is None else np.asarray(lower, dtype=float)
    upper = np.full(3, np.inf) if upper is None else np.asarray(upper, dtype=float)
    preferred = (0.5 * (lower + upper) if preferred_lengths is None else np.asarray(preferred_lengths, dtype=float))
    half_stroke = 0.5 * (upper - lower)
    x = np.array(x0, dtype=float)
    frequency = cycle_map.scenario.generator.frequency if frequency0 is None else float(frequency0)
    # The conditions: periodicity (4), then the mean pitch and the climb rate where they are given.
    targets = [(4, mean_pitch), (5, climb_rate)]
    used = [0, 1, 2, 3] + [k for k, value in targets if value is not None]
    target = np.array([0.0 if value is None else value for _, value in targets])
    xi = np.asarray(xi0, dtype=float)
    free_frequency = frequency_bounds is not None

    def unpack(z):
        xs = x.copy()
        xs[list(LONGITUDINAL)] = z[:4]
        return xs, z[4:7], z[7] if free_frequency else frequency

    def conditions(z, xi):
        xs, lengths, f = unpack(z)
        result = cycle_map.run(xs, np.tile(lengths, 2), xi, frequency=f)
        r = np.concatenate([result.state[list(LONGITUDINAL)] - z[:4],
                            [result.mean_roll_pitch[1], result.mean_velocity_W[2]] - target])
        return r[used], result

    def residuals(z, xi):
        r, _ = conditions(z, xi)
        return np.concatenate([r / _SCALES[used], preference_weight * (z[4:7] - preferred) / half_stroke])

    z = np.concatenate([x[list(LONGITUDINAL)], np.clip(lengths0, lower, upper)] + [[frequency]] * free_frequency)
    bounds = (np.concatenate([np.full(4, -np.inf), lower] + [[frequency_bounds[0]]] * free_frequency),
              np.concatenate([np.full(4, np.inf), upper] + [[frequency_bounds[1]]] * free_frequency))
    scales = np.append(_UNKNOWN_SCALES, 0.5) if free_frequency else _UNKNOWN_SCALES
    evaluations = 0
    for _ in range(outer_iterations):
        solution = scipy.optimize.least_squares(residuals, z, args=(xi,), bounds=bounds, x_scale=scales,
                                                diff_step=1e-4, max_nfev=max_evaluations, xtol=1e-10, verbose=0)
        z, evaluations = solution.x, evaluations + solution.nfev
        r, result = conditions(z, xi)
        converged = bool(np.max(np.abs(r) / _SCALES[used]) <= tolerance)
        if converged and np.allclose(result.xi_periodic, xi, rtol=1e-3, atol=1e-6):
            break
        xi = result.xi_periodic
    if not np.max(np.abs(r) / _SCALES[used]) <= tolerance:
        names = np.array(["pitch", "ωy", "vx", "vz", "mean pitch", "climb rate"])[used]
        raise RuntimeError(f"periodic_flight: no periodic flight found at {z.tolist()}; residuals {r.tolist()} "
                           f"({', '.join(names)}) after {evaluations} cycles")
    xs, lengths, f = unpack(z)
    return PeriodicFlight(state=xs, regulator_lengths=lengths, xi=result.xi_periodic,
                          mean_pitch=float(result.mean_roll_pitch[1]), mean_velocity=result.mean_velocity_W,
                          pitch_range=result.pitch_range, residuals=r, iterations=evaluations, frequency=float(f))


@dataclasses.dataclass
class CycleJacobians:
    """The map's Jacobians at a periodic flight, of its outputs y = [x_{k+1} (8), Δz (1)]: the state at the
    next cycle's start and the cycle's altitude gain (m). The inputs are the actuators' [six lengths (m),
    and the flapping frequency (Hz) if it was linearised too]: held through the cycle from its start
    (`B_held`), or commanded at the cycle's start and followed from the flight's by the servos and the
    generator's ramp (`B_step`)."""

    A: np.ndarray
    """(9, 8) ∂y/∂x_k."""
    B_held: np.ndarray
    """(9, m) ∂y/∂(the actuators held)."""
    B_step: np.ndarray
    """(9, m) ∂y/∂(the commands followed from the cycle's start)."""


def linearize(cycle_map: FlapCycleMap, flight: PeriodicFlight, state_steps=None, length_step: float = 1e-4,
              frequency_step: float | None = None) -> CycleJacobians:
    """Central-difference Jacobians of the map at a periodic flight (CycleJacobians).

    A length near a stroke end is stepped by less (90 % of the room left). With `frequency_step` (Hz) the
    frequency is a seventh input, stepped by that much: held (the cycle at f ± δ) and commanded (from f).
    """
    steps = np.array(state_steps if state_steps is not None else [1e-3, 1e-3, 1e-2, 1e-2, 1e-2, 1e-3, 1e-3, 1e-3])
    lengths = np.tile(flight.regulator_lengths, 2)
    frequency = cycle_map.scenario.generator.frequency if flight.frequency is None else flight.frequency

    def outputs(**changes) -> np.ndarray:
        """y of one cycle from the flight with `changes` to its start (FlapCycleMap.run's arguments)."""
        cycle = cycle_map.run(**{"x": flight.state, "lengths": lengths, "xi": flight.xi, "frequency": frequency,
                                 **changes})
        return np.append(cycle.state, cycle.altitude_change)

    A = np.zeros((9, 8))
    for j in range(8):
        dx = np.zeros(8)
        dx[j] = steps[j]
        A[:, j] = (outputs(x=flight.state + dx) - outputs(x=flight.state - dx)) / (2 * steps[j])
    lower, upper = cycle_map.scenario.regulators.stroke_limits()
    inputs = 6 if frequency_step is None else 7
    B_held, B_step = np.zeros((9, inputs)), np.zeros((9, inputs))
    for j in range(6):
        step = min(length_step, 0.9 * min(lengths[j] - lower[j], upper[j] - lengths[j]))  # inside the stroke
        dl = np.zeros(6)
        dl[j] = step
        B_held[:, j] = (outputs(lengths=lengths + dl) - outputs(lengths=lengths - dl)) / (2 * step)
        B_step[:, j] = (outputs(commands=lengths + dl) - outputs(commands=lengths - dl)) / (2 * step)
    if frequency_step is not None:
        df = frequency_step
        B_held[:, 6] = (outputs(frequency=frequency + df) - outputs(frequency=frequency - df)) / (2 * df)
        B_step[:, 6] = (outputs(frequency_command=frequency + df) - outputs(frequency_command=frequency - df)) / (2 * df)
    return CycleJacobians(A, B_held, B_step)


def free_flight_trim(handles, lengths, speed: float, pitch: float, samples: int = 50
                     ) -> tuple[PeriodicFlight, CycleJacobians]:
    """The free robot's periodic flight with the regulators held at `lengths` (3, m), searched from level
    flight at `speed` (m/s) and `pitch` (rad), and the map's Jacobians there: (flight, (A, B_held,
    B_step)). `handles`: a diagram of the scenario without a controller."""
    cycle_map = FlapCycleMap(handles, samples)
    x0 = np.zeros(8)
    x0[1], x0[5] = pitch, speed
    xi0 = np.zeros(handles.aero.num_lag_states())
    xi0 = cycle_map.run(x0, np.tile(lengths, 2), xi0).xi_periodic
    x, cycle = periodic_orbit(cycle_map, lengths, x0, xi0)
    flight = PeriodicFlight(state=x, regulator_lengths=np.asarray(lengths, dtype=float), xi=cycle.xi_periodic,
                            mean_pitch=float(cycle.mean_roll_pitch[1]), mean_velocity=cycle.mean_velocity_W,
                            pitch_range=cycle.pitch_range, residuals=cycle.state[list(LONGITUDINAL)] - x[list(LONGITUDINAL)],
                            iterations=0)
    return flight, linearize(cycle_map, flight)


def widest_margin_level_flight(cycle_map: FlapCycleMap, flight: PeriodicFlight, lower, upper, frequency_bounds,
                               tolerance: float = 1e-3, max_iterations: int = 40) -> PeriodicFlight:
    """Of the free robot's level periodic flights near `flight` (itself level), the one whose regulators keep
    the most stroke: the largest m such that every length is at least m of its stroke from either end,
    with the flight periodic and its climb rate 0, over [pitch, ωy, vx, vz] at the cycle's start, the three
    symmetric lengths (inside [`lower`, `upper`], m) and the frequency (inside `frequency_bounds`, Hz).
    SciPy's SLSQP on the conditions' finite differences (one cycle per unknown per iteration), the Wagner
    lag states held at `flight`'s periodic response, then the flight at the solution's lengths and
    frequency made periodic again (Newton, `periodic_orbit`, the lag states updated).

    Raises:
        RuntimeError: if SLSQP fails or the conditions are left above `tolerance` of their typical sizes.
    """
    lower, upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    stroke = upper - lower
    x = np.array(flight.state, dtype=float)
    xi = np.asarray(flight.xi, dtype=float)
    scales = np.append(_UNKNOWN_SCALES, 0.5)  # and the frequency's, Hz
    cache = {}

    def conditions(y):
        """[periodicity (4), climb rate] scaled by their typical sizes, for unknowns y (scaled)."""
        key = y.tobytes()
        if key not in cache:
            z = y[:8] * scales
            xs = x.copy()
            xs[list(LONGITUDINAL)] = z[:4]
            cycle = cycle_map.run(xs, np.tile(z[4:7], 2), xi, frequency=z[7])
            cache[key] = np.append(cycle.state[list(LONGITUDINAL)] - z[:4], cycle.mean_velocity_W[2]) / _SCALES[[0, 1, 2, 3, 5]]
        return cache[key]

    def jacobian(y):
        base, J = conditions(y), np.zeros((5, 9))
        for j in range(8):
            dy = np.zeros(9)
            dy[j] = 1e-3
            J[:, j] = (conditions(y + dy) - base) / 1e-3
        return J

    def margins(y):
        lengths = y[4:7] * scales[4:7]
        return np.concatenate([(lengths - lower) / stroke - y[8], (upper - lengths) / stroke - y[8]])

    start_lengths = flight.regulator_lengths
    y0 = np.append(np.concatenate([x[list(LONGITUDINAL)], start_lengths, [flight.frequency]]) / scales,
                   np.min(np.minimum(start_lengths - lower, upper - start_lengths) / stroke))
    bounds = [(None, None)] * 4 + list(zip(lower / scales[4:7], upper / scales[4:7])) + \
        [(frequency_bounds[0] / scales[7], frequency_bounds[1] / scales[7]), (0.0, 0.5)]
    solution = scipy.optimize.minimize(
        lambda y: -y[8], y0, jac=lambda y: -np.eye(9)[8], method="SLSQP", bounds=bounds,
        constraints=[{"type": "eq", "fun": conditions, "jac": jacobian},
                     {"type": "ineq", "fun": margins, "jac": lambda y: np.vstack([
                         np.hstack([np.zeros((3, 4)), np.diag(scales[4:7] / stroke), np.zeros((3, 1)), -np.ones((3, 1))]),
                         np.hstack([np.zeros((3, 4)), -np.diag(scales[4:7] / stroke), np.zeros((3, 1)), -np.ones((3, 1))])])}],
        options={"maxiter": max_iterations, "ftol": 1e-4})
    z = solution.x[:8] * scales
    if not solution.success and np.max(np.abs(conditions(solution.x))) > tolerance:
        raise RuntimeError(f"widest_margin_level_flight: SLSQP stopped ({solution.message}) at {z.tolist()}, "
                           f"conditions {conditions(solution.x).tolist()}")
    x[list(LONGITUDINAL)] = z[:4]
    lengths, frequency = z[4:7], float(z[7])
    x, cycle = periodic_orbit(cycle_map, lengths, x, xi, tolerance=tolerance * 10, frequency=frequency)
    for _ in range(3):  # the lag states in step with the motion, the orbit again
        x, cycle = periodic_orbit(cycle_map, lengths, x, cycle.xi_periodic, tolerance=tolerance * 10,
                                  frequency=frequency)
    return PeriodicFlight(state=x, regulator_lengths=lengths, xi=cycle.xi_periodic,
                          mean_pitch=float(cycle.mean_roll_pitch[1]), mean_velocity=cycle.mean_velocity_W,
                          pitch_range=cycle.pitch_range,
                          residuals=cycle.state[list(LONGITUDINAL)] - x[list(LONGITUDINAL)],
                          iterations=len(cache), frequency=frequency)


def level_flight_trim(handles, lengths, speed: float, pitch: float, lower, upper, frequency_bounds,
                      samples: int = 50, frequency_step: float = 0.1,
                      frequency_tolerance: float = 0.01, climb_tolerance: float = 0.01, throttle_headroom: float = 0.0,
                      outer_iterations: int = 2) -> tuple[PeriodicFlight, CycleJacobians]:
    """The free robot's level periodic flight over the flapping frequency and the lengths with the most
    stroke left on every regulator (`widest_margin_level_flight`), and the map's Jacobians there with the
    frequency an input (`frequency_step`, Hz).

    Searched from the periodic flight with the regulators held at `lengths` (3, m) at the scenario's
    frequency (from level flight at `speed`, m/s, and `pitch`, rad): first the frequency at which that
    flight is level (Brent's method on its climb rate between the scenario's frequency and 4 Hz more, to
    `frequency_tolerance` Hz), then the widest margin from there with the lengths in [`lower`, `upper`]
    (3 each, m) and the frequency at least `throttle_headroom` Hz below the top of `frequency_bounds`,
    searched again (at most `outer_iterations` times) while the flight, its lag states made
    periodic, climbs more than `climb_tolerance` m/s. `handles`: a diagram of the scenario without a
    controller. Takes several hundred wing beats.

    Raises:
        RuntimeError: if no level flight is found inside the frequency bounds, or a search does not
            converge (naming the residuals).
    """
    cycle_map = FlapCycleMap(handles, samples)
    x = np.zeros(8)
    x[1], x[5] = pitch, speed
    xi = cycle_map.run(x, np.tile(lengths, 2), np.zeros(handles.aero.num_lag_states())).xi_periodic

    def climb(frequency):
        nonlocal x, xi
        x, cycle = periodic_orbit(cycle_map, lengths, x, xi, frequency=frequency)
        xi = cycle.xi_periodic
        return cycle.mean_velocity_W[2], cycle

    f0 = handles.scenario.generator.frequency
    c0, cycle = climb(f0)
    f1 = min(f0 + 4.0, frequency_bounds[1])
    c1, cycle = climb(f1)
    if c0 * c1 > 0:
        raise RuntimeError(f"level_flight_trim: no level flight with lengths {list(lengths)} m between {f0} and "
                           f"{f1} Hz: climb {c0:+.4f} and {c1:+.4f} m/s")
    # Brent's method on the climb rate; the orbits are warm-started from the last one (the climb rate is
    # smooth in the frequency to the orbit search's own tolerance, 1e-4 m/s).
    f1 = scipy.optimize.brentq(lambda f: climb(f)[0], f0, f1, xtol=frequency_tolerance)
    c1, cycle = climb(f1)
    level = PeriodicFlight(state=x, regulator_lengths=np.asarray(lengths, dtype=float), xi=xi,
                           mean_pitch=float(cycle.mean_roll_pitch[1]), mean_velocity=cycle.mean_velocity_W,
                           pitch_range=cycle.pitch_range, residuals=np.zeros(4), iterations=0, frequency=f1)
    trim_bounds = (frequency_bounds[0], frequency_bounds[1] - throttle_headroom)
    if trim_bounds[1] <= trim_bounds[0]:
        raise ValueError(f"level_flight_trim: throttle_headroom = {throttle_headroom} Hz leaves no frequency in "
                         f"{list(frequency_bounds)} Hz")
    flight = widest_margin_level_flight(cycle_map, level, lower, upper, trim_bounds)
    for _ in range(outer_iterations):  # the search held the lag states: again from their periodic response
        if abs(flight.mean_velocity[2]) <= climb_tolerance:
            break
        flight = widest_margin_level_flight(cycle_map, flight, lower, upper, trim_bounds)
    if abs(flight.mean_velocity[2]) > climb_tolerance:
        raise RuntimeError(f"level_flight_trim: the widest-margin flight climbs {flight.mean_velocity[2]:+.4f} m/s "
                           f"(more than {climb_tolerance} m/s) after {outer_iterations} searches from the lag "
                           f"states' periodic response, at {flight.frequency:.3f} Hz, lengths "
                           f"{flight.regulator_lengths.tolist()} m")
    return flight, linearize(cycle_map, flight, frequency_step=frequency_step)


def flights_over_frequency(cycle_map: FlapCycleMap, flight: PeriodicFlight, frequencies) -> list[dict]:
    """The periodic flights with `flight`'s lengths held at each of `frequencies` (Hz), each searched from the
    last: per frequency its mean pitch (rad), speed and climb rate (m/s) and the crank motor's cycle-mean
    mechanical power (W). (The motor's power against the frequency, docs/throttle.md.)"""
    x, xi, rows = np.array(flight.state, dtype=float), np.asarray(flight.xi, dtype=float), []
    lengths = flight.regulator_lengths
    for frequency in frequencies:
        xi = cycle_map.run(x, np.tile(lengths, 2), xi, frequency=frequency).xi_periodic
        x, cycle = periodic_orbit(cycle_map, lengths, x, xi, frequency=frequency)
        xi, v = cycle.xi_periodic, cycle.mean_velocity_W
        rows.append({"frequency_hz": float(frequency), "mean_pitch": float(cycle.mean_roll_pitch[1]),
                     "speed_mps": float(math.hypot(v[0], v[1])), "climb_rate_mps": float(v[2]),
                     "motor_power_w": cycle.motor_work / cycle.duration})
    return rows


def stand_flight_trim(handles, mean_pitch: float, lengths0, lower, upper, samples: int = 40,
                      preference_weight: float = 0.05, outer_iterations: int = 3
                      ) -> tuple[PeriodicFlight, CycleJacobians]:
    """The periodic flight on a pitch stand (the body turning about its pivot, in the scenario's stream) at
    the cycle-mean pitch `mean_pitch` (rad), and the map's Jacobians there.

    Unknowns: the pitch and pitch rate at the cycle's start and the three symmetric lengths (m, inside
    [lower, upper]); conditions: the pitch and its rate repeat and the mean pitch is the target. Of the
    lengths that meet them the search takes those nearest mid-stroke (SciPy's bounded least squares with a
    pull of `preference_weight` per half-stroke), the Wagner states updated from the solution's cycle
    between `outer_iterations` solves. Returns (flight, (A, B_held, B_step)) as `free_flight_trim`.

    Raises:
        RuntimeError: if the conditions are not met to 1e-3 of their typical sizes (naming them).
    """
    cycle_map = FlapCycleMap(handles, samples)
    lower, upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    mid, half = 0.5 * (lower + upper), 0.5 * (upper - lower)
    xi = np.zeros(handles.aero.num_lag_states())

    def unpack(z):
        x = np.zeros(8)
        x[1], x[3] = z[0], z[1]
        return x, mid + half * z[2:]

    def conditions(z, xi):
        x, lengths = unpack(z)
        cycle = cycle_map.run(x, np.tile(lengths, 2), xi)
        return np.array([(cycle.state[1] - z[0]) / 0.01, (cycle.state[3] - z[1]) / 0.1,
                         (cycle.mean_roll_pitch[1] - mean_pitch) / 0.01]), cycle

    z = np.concatenate([[mean_pitch, 0.0], np.clip((np.asarray(lengths0) - mid) / half, -0.97, 0.97)])
    bounds = ([-math.pi / 2, -50.0, -0.97, -0.97, -0.97], [math.pi / 2, 50.0, 0.97, 0.97, 0.97])
    for _ in range(outer_iterations):
        solution = scipy.optimize.least_squares(
            lambda z: np.concatenate([conditions(z, xi)[0], preference_weight * z[2:]]), z, bounds=bounds,
            x_scale=[0.05, 0.5, 0.2, 0.2, 0.2], diff_step=1e-4, max_nfev=150)
        z = solution.x
        r, cycle = conditions(z, xi)
        xi = cycle.xi_periodic
    if not np.max(np.abs(r)) <= 1e-2:
        raise RuntimeError(f"stand_flight_trim: no periodic flight at mean pitch {mean_pitch} rad; scaled residuals "
                           f"{r.tolist()} (pitch, pitch rate, mean pitch)")
    x, lengths = unpack(z)
    flight = PeriodicFlight(state=x, regulator_lengths=lengths, xi=xi, mean_pitch=float(cycle.mean_roll_pitch[1]),
                            mean_velocity=cycle.mean_velocity_W, pitch_range=cycle.pitch_range,
                            residuals=r, iterations=0)
    return flight, linearize(cycle_map, flight)
