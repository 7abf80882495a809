"""The cycle-scale controller: model-predictive control on the full model's flap-cycle map, once per wing beat.

Why a second controller. The paper's collocation controller (controller.py) predicts the attitude within
a flap cycle from a moment map of the aerodynamics alone, over a horizon of a few hundredths of a second.
In free flight that is not enough to hold pitch: the pitch of the flapping robot is unstable through its
coupling with speed and climb (one mode grows by about 1.2–1.3 per cycle), the flapping swings the body
by several degrees within every cycle, and the regulators' effect on pitch builds up over a cycle through
that coupling and the servos' lag. This controller predicts instead with the full model's own cycle-to-cycle
dynamics (`FlapCycleModel`: the cascade's flap-cycle map linearised at a periodic flight), measures the
body at the same crank phase every cycle, and sets each regulator once per cycle: the gait shifts cycle by
cycle, as the regulators' purpose (small, slow actuators that make the gait asymmetric) suggests.

Each cycle k, from the measured z_k = [x_k − x*, ℓ_k − L*] (module flap_cycle_model), the program over the
next N cycles

    minimise   Σ_{i=1..N} (x_i − x_ref)ᵀ Q (x_i − x_ref) + (z_N − z_ref)ᵀ P (z_N − z_ref)
               + Σ_{i=0..N−1} r |Ω_i − L*|² + s |Ω_i − Ω_{i−1}|²          (Ω_{−1} = ℓ_k)
    subject to z_{i+1} = F z_i + G (Ω_i − L*),   L_min ≤ Ω_i ≤ L_max

(Q diagonal, P the infinite-horizon cost of the same weights from the discrete Riccati equation) is
condensed to a quadratic program in the commands alone and solved by OSQP through Drake's
MathematicalProgram (built once; each cycle updates its linear term). Ω_0 is held for the cycle. The
reference x_ref is the periodic flight with the roll and the cycle-mean pitch of the reference (the pitch
at the cycle's start is offset from the mean by the flight's own swing). Failure policy as in
controller.py: a failed solve holds the last command and is counted.
"""


import dataclasses
import logging
import math
import time

import numpy as np
import scipy.linalg
from pydrake.math import RollPitchYaw
from pydrake.solvers import ClarabelSolver, MathematicalProgram, OsqpSolver, SolverOptions

from aerobat_drake.config import ConfigError, check_choice, check_length, check_nonnegative, check_positive
from aerobat_drake.control.ports import RegulatorController
from aerobat_drake.flight.flap_cycle_model import DEFAULT_FLAP_CYCLE_MODEL_FILE, NUM_CYCLE_STATES, FlapCycleModel

_log = logging.getLogger(__name__)

FREQUENCY_UNIT = 1e3
"""Hz per unit of the QP's frequency variables (kHz): a frequency change of 1 Hz is then as large a number
as a length change of 1 mm."""


@dataclasses.dataclass
class CycleMPC:
    """The cycle MPC as a scenario's controller (``controller: !CycleMPC {...}``): its model and the settings
    of :class:`CycleMPCController` (SI units, radians)."""

    model_file: str = ""
    """Its flap-cycle model (JSON, written by aerobat-trim); empty: the free flight's, shipped in
    aerobat_drake/models (flap_cycle_model.json)."""
    horizon: int = 10
    """N, flap cycles predicted (1 s): the terminal cost covers the rest, but the robot's slow pitch–climb
    coupling needs a horizon of several cycles to be seen in the cost's running part."""
    state_weights: list[float] = dataclasses.field(default_factory=lambda: [
        1.0 / math.radians(6.0)**2, 1.0 / math.radians(1.0)**2, 0.25, 4.0, 0.0, 4.0, 4.0, 25.0])
    """Diagonal of Q for x = [roll, pitch, ωx, ωy, ωz, vx, vy, vz]: a 6° roll error costs 1, as do a 1°
    pitch error, a 2 rad/s roll rate, a 0.5 rad/s pitch rate, a 0.5 m/s change of speed or sideslip and a
    0.2 m/s change of climb rate; the yaw rate is free (a bank turns the robot). Pitch and climb weigh
    most because the free robot departs nose-up once its climb rate or pitch run away and its
    regulators saturate (docs/does_it_fly.md); a stiffer roll weight banks faster and departs."""
    command_weight: float = 1.0 / (1e-3)**2
    """r, per m² of Ω − L* (a 1 mm offset from the periodic flight's lengths costs 1): keeps the gait near
    the flight the model was linearised at, where the linear map holds."""
    command_change_weight: float = 1.0 / (1.5e-3)**2
    """s, per m² of change between cycles (a 1.5 mm step costs 1): keeps the gait's changes gradual."""
    solver: str = "osqp"
    """"osqp" or "clarabel"."""
    altitude_weight: float = 1.0 / 0.2**2
    """Weight of the altitude above its reference, per m² (a 0.2 m error costs 1), with a model that has the
    altitude (the throttle's)."""
    frequency_weight: float = 1.0 / 5.0**2
    """Weight of the commanded frequency's offset from the periodic flight's, per Hz² (5 Hz costs 1): the
    throttle is cheap, so that the altitude is held with it rather than with the pitch."""
    frequency_change_weight: float = 1.0 / 1.0**2
    """Weight of its change between cycles, per Hz² (1 Hz costs 1)."""
    max_frequency_change: float = 0.3
    """The largest change of the commanded frequency from one cycle to the next, Hz (at most what the
    generator can ramp in a cycle): the map is linearised for small changes, and a change of 1 Hz or more
    within a wing beat was seen to throw the robot nose-up past recovery."""
    max_frequency_offset: float = 1.0
    """The commanded frequency stays within the periodic flight's ± this, Hz (and inside the generator's
    range): the region where the map, linearised at that flight, holds. Asked for a +1 m step without it
    (and with a 0.3 m `altitude_error_limit`), the program raised the frequency from 12.4 to 14.2 Hz in
    0.5 s, and the robot pitched 70° nose down within the next 0.5 s and tumbled (the mean pitch moves
    about 0.85° nose down per Hz at the level trim's lengths: aerobat-trim's table)."""
    altitude_error_limit: float = 0.1
    """The altitude error the program is asked to correct is clipped to ± this, m, so that the climb it asks
    for is one the frequency alone gives inside `max_frequency_offset`: towards a far reference the robot
    climbs at what the clipped error asks (0.06 m/s at 12.9 Hz). With 0.3 m the frequency ran into its
    bound within 0.3 s of a +1 m step, the program took the rest of the climb from the lengths (L5a from
    10.7 to 18.4 mm in 0.2 s) and the robot pitched 54° nose up and tumbled."""

    def validate(self, path: str) -> None:
        if not (isinstance(self.horizon, int) and 1 <= self.horizon <= 50):
            raise ConfigError(f"{path}.horizon = {self.horizon!r} is invalid: must be an integer in [1, 50]")
        check_length(f"{path}.state_weights", self.state_weights, NUM_CYCLE_STATES)
        for k, weight in enumerate(self.state_weights):
            check_nonnegative(f"{path}.state_weights[{k}]", weight)
        for name in ("command_weight", "command_change_weight", "altitude_weight", "frequency_weight",
                     "frequency_change_weight"):
            check_nonnegative(f"{path}.{name}", getattr(self, name))
        check_positive(f"{path}.altitude_error_limit", self.altitude_error_limit)
        check_positive(f"{path}.max_frequency_change", self.max_frequency_change)
        check_positive(f"{path}.max_frequency_offset", self.max_frequency_offset)
        check_choice(f"{path}.solver", self.solver, ("osqp", "clarabel"))

    def load_model(self) -> FlapCycleModel:
        """The flap-cycle model of `model_file` (or the shipped one)."""
        return FlapCycleModel.load(self.model_file or DEFAULT_FLAP_CYCLE_MODEL_FILE)


class CycleMPCProgram:
    """The condensed program of the module docstring: min ½ UᵀHU + gᵀU over the N commands U (m·N: the six
    lengths and, with the throttle, the frequency), boxed (and, with the throttle, the frequency's change
    per cycle bounded by what the generator can ramp in a cycle)."""

    def __init__(self, model: FlapCycleModel, config: CycleMPC = CycleMPC(), generator=None):
        config.validate("cycle_mpc")
        self.model, self.config = model, config
        n, m = config.horizon, model.inputs
        F, G, e = model.augmented
        nz = F.shape[0]
        self._nz, self._m = nz, m
        Q = np.zeros((nz, nz))
        Q[:8, :8] = np.diag(config.state_weights)
        if model.has_altitude:
            Q[8, 8] = config.altitude_weight
        r = np.full(m, config.command_weight)
        s = np.full(m, config.command_change_weight)
        if model.frequency is not None:
            r[6], s[6] = config.frequency_weight, config.frequency_change_weight
        P = scipy.linalg.solve_discrete_are(F, G, Q, np.diag(r) + 1e-12 * np.eye(m))
        # Z = Φ z0 + Γ U + E for the stacked z_1 … z_N (E: the periodic flight's climb, accumulated).
        powers = [np.linalg.matrix_power(F, i) for i in range(n + 1)]
        self._phi = np.vstack(powers[1:])
        gamma = np.zeros((nz * n, m * n))
        for i in range(n):
            for j in range(i + 1):
                gamma[nz * i:nz * (i + 1), m * j:m * (j + 1)] = powers[i - j] @ G
        self._gamma = gamma
        self._affine = np.concatenate([sum(powers[j] @ e for j in range(i + 1)) for i in range(n)]) if e.any() \
            else np.zeros(nz * n)
        self._weights = scipy.linalg.block_diag(*([Q] * (n - 1) + [Q + P]))
        # Differences u_i − u_{i−1} = D U − (the actuators at the cycle's start, in the first block).
        D = np.eye(m * n) - np.eye(m * n, k=-m)
        self._difference = D
        self._change_weights = np.tile(s, n)
        # The QP's variables are the commands in units of their typical sizes' ratio, the frequency in kHz so
        # that 1 Hz weighs like 1 mm (OSQP converges in tens of iterations instead of thousands): U = S W.
        self._scale = np.tile(np.where(np.arange(m) < 6, 1.0, FREQUENCY_UNIT), n)
        hessian = 2 * (gamma.T @ self._weights @ gamma + np.diag(np.tile(r, n)) + D.T @ np.diag(self._change_weights) @ D)
        self._hessian = self._scale[:, None] * hessian * self._scale[None, :]
        self.prog = MathematicalProgram()
        self.commands = self.prog.NewContinuousVariables(m * n, "u")
        self._cost = self.prog.AddQuadraticCost(self._hessian, np.zeros(m * n), self.commands, is_convex=True)
        self._lower, self._upper = model.lengths_min, model.lengths_max
        self._frequency_change = None
        if model.frequency is not None:
            self._lower = np.append(self._lower, max(generator.frequency_range[0],
                                                     model.frequency - config.max_frequency_offset))
            self._upper = np.append(self._upper, min(generator.frequency_range[1],
                                                     model.frequency + config.max_frequency_offset))
            self._max_frequency_change = min(config.max_frequency_change,  # Hz in one cycle
                                             generator.max_frequency_rate / model.frequency)
            rows = D[6::m] * self._scale[None, :]  # the frequency's change per cycle, Hz
            self._frequency_change = self.prog.AddLinearConstraint(
                rows, np.full(n, -self._max_frequency_change), np.full(n, self._max_frequency_change), self.commands)
        actuators = model.actuators
        self.prog.AddBoundingBoxConstraint(np.tile(self._lower - actuators, n) / self._scale,
                                           np.tile(self._upper - actuators, n) / self._scale, self.commands)
        self.solver = OsqpSolver() if config.solver == "osqp" else ClarabelSolver()
        if not self.solver.available():
            raise RuntimeError(f"the {config.solver} solver is not available in this Drake build")
        self._options = SolverOptions()
        self._options.SetOption(OsqpSolver.id(), "verbose", 0)
        self._options.SetOption(OsqpSolver.id(), "polishing", 0)
        for name in ("eps_abs", "eps_rel"):  # the default 1e-3 leaves strokes violated by ~20 µm
            self._options.SetOption(OsqpSolver.id(), name, 1e-8)
        self._options.SetOption(ClarabelSolver.id(), "verbose", False)

    def reference_state(self, roll: float, pitch: float) -> np.ndarray:
        """x_ref (8): the periodic flight at the given roll and cycle-mean pitch (rad)."""
        x = self.model.state.copy()
        x[0] = roll
        x[1] = pitch + (self.model.state[1] - self.model.mean_pitch)
        return x

    def solve(self, x, actuators, roll: float, pitch: float, altitude_error: float = 0.0, guess=None):
        """Commands (N, m) for the measured state x (8), the actuators at the cycle's start (m: the lengths,
        m, and with the throttle the frequency, Hz), the reference roll and mean pitch (rad) and the
        altitude above its reference (m; with the altitude); with the solver's result."""
        model, n, m = self.model, self.config.horizon, self._m
        offsets = np.asarray(actuators, dtype=float) - model.actuators
        z0 = np.concatenate([np.asarray(x, dtype=float) - model.state, [altitude_error] * model.has_altitude, offsets])
        z_ref = np.zeros(self._nz)
        z_ref[:8] = self.reference_state(roll, pitch) - model.state
        residual = self._phi @ z0 + self._affine - np.tile(z_ref, n)
        first = np.zeros(m * n)
        first[:m] = offsets
        gradient = 2 * (self._gamma.T @ self._weights @ residual - self._difference.T @ (self._change_weights * first))
        self._cost.evaluator().UpdateCoefficients(self._hessian, self._scale * gradient)
        if self._frequency_change is not None:
            lower = np.full(n, -self._max_frequency_change)
            upper = np.full(n, self._max_frequency_change)
            lower[0] += offsets[6]
            upper[0] += offsets[6]
            self._frequency_change.evaluator().UpdateLowerBound(lower)
            self._frequency_change.evaluator().UpdateUpperBound(upper)
        result = self.solver.Solve(self.prog, guess, self._options)
        u = (self._scale * result.GetSolution(self.commands)).reshape(n, m) + model.actuators
        return np.clip(u, self._lower, self._upper), result  # the solver's round-off at a bound


class CycleMPCController(RegulatorController):
    """The cycle-scale controller (module docstring): one solve at the start of every flap cycle.

    Ports: those of the controllers' contract (control/ports.py). With a model whose frequency is an input
    (the throttle), also ``crank_angle`` and ``position_W`` in and ``flap_frequency_command`` out (Hz, from
    discrete state), and the altitude reference is held.

    Each solve sees the body at the crank phase the map was sampled at. Without the throttle the frequency
    is constant, and the update is periodic with the flap cycle from t = 0 (the generator's initial crank
    angle). With it the cycle's length changes with the frequency, so the update is keyed to the crank's
    phase: every `check_period` (s; the plant's step) the controller looks at the crank angle and solves
    when it has turned a whole turn since the last solve, to within one and a half checks of its turning
    (the plant's crank follows its set point a step behind), so that a crank at a constant frequency is
    solved for on the same steps as the periodic update. Its
    frequency state is its last command (the generator reaches it within a cycle: the program keeps each
    cycle's change to what the generator can ramp).
    """

    def __init__(self, model: FlapCycleModel, config: CycleMPC = CycleMPC(), generator=None,
                 check_period: float = 1e-4):
        throttle = model.frequency is not None
        if throttle and generator is None:
            raise ValueError("the cycle MPC on a model with the throttle needs the generator's config")
        super().__init__(model.lengths, crank_angle=throttle, position=throttle)
        self.model, self.config = model, config
        self.program = CycleMPCProgram(model, config, generator)
        if throttle:
            self._frequency_index = self.DeclareDiscreteState([model.frequency])
            self.frequency_command_output = self.DeclareStateOutputPort("flap_frequency_command",
                                                                        self._frequency_index)
            # The crank angle at which the next cycle starts, rad (the first at t = 0).
            self._next_cycle_index = self.DeclareDiscreteState([generator.initial_crank_angle])
            self._check_period = check_period
            self.DeclarePeriodicDiscreteUpdateEvent(check_period, 0.0, self._check_phase)
        else:
            self.DeclarePeriodicDiscreteUpdateEvent(model.period, 0.0, self._update)

    @property
    def sample_period(self) -> float:
        """The flap cycle at the periodic flight's frequency, s."""
        return self.model.period

    def measured_state(self, context) -> np.ndarray:
        """x (8) from the inputs: the velocity is the air velocity turned into the heading frame."""
        body = self.body_state_input.Eval(context)
        rpy = RollPitchYaw(body[:3])
        v_W = rpy.ToRotationMatrix().matrix() @ self.air_velocity_input.Eval(context)
        heading = RollPitchYaw(0.0, 0.0, rpy.yaw_angle()).ToRotationMatrix().inverse().matrix()
        return np.concatenate([body[:2], body[3:6], heading @ v_W])

    def _check_phase(self, context, discrete_state) -> None:
        start = context.get_discrete_state(self._next_cycle_index).get_value()[0]
        frequency = context.get_discrete_state(self._frequency_index).get_value()[0]
        if self.crank_angle_input.Eval(context)[0] < start - 3 * math.pi * frequency * self._check_period:
            return
        discrete_state.get_mutable_vector(self._next_cycle_index).SetFromVector([start + 2 * math.pi])
        self._update(context, discrete_state)

    def _update(self, context, discrete_state) -> None:
        x = self.measured_state(context)
        actuators = self.regulator_state_input.Eval(context)[:6]
        reference = self.reference_input.Eval(context)
        altitude_error = 0.0
        if self.model.frequency is not None:
            actuators = np.append(actuators, context.get_discrete_state(self._frequency_index).get_value())
            limit = self.config.altitude_error_limit
            altitude_error = float(np.clip(self.position_input.Eval(context)[2] - reference[2], -limit, limit))
        start = time.perf_counter()
        commands, result = None, None
        if np.all(np.isfinite(x)) and np.all(np.isfinite(actuators)) and np.isfinite(altitude_error):
            commands, result = self.program.solve(x, actuators, reference[0], reference[1], altitude_error)
        wall = time.perf_counter() - start
        ok = result is not None and result.is_success() and bool(np.all(np.isfinite(commands)))
        if not ok:
            _log.warning("cycle MPC: solve failed at t = %.4f s; holding the last command", context.get_time())
        elif self.model.frequency is not None:
            discrete_state.get_mutable_vector(self._frequency_index).SetFromVector(commands[0, 6:])
        self._record(context, discrete_state, None if commands is None else commands[0, :6], ok, {
            "wall_time": wall, "iterations": 1.0, "horizon": self.config.horizon * self.model.period,
            "converged": float(ok), "defect": 0.0, "status": 0.0 if ok else 1.0,
            "cost": float(result.get_optimal_cost()) if ok else 0.0})
