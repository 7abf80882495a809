"""The six regulators: small length actuators inside the armwing links (L3b, L5a, L5b of each wing).

Each regulator is a critically damped second-order servo (the reference's model),

    L̈ = ωn²·(Ω_clamped − L) − 2ζωn·L̇,

with Ω the commanded length clamped to the regulator's stroke, and a rate limit |L̇| <= v_max: once the rate
reaches the limit, the acceleration that would exceed it is cut to zero (so the rate overshoots the limit
by at most one integration step of acceleration). The reference gives no rate limit;
the default v_max = 0.3 m/s is our assumption, chosen so that only steps of more than about 8 mm (over half
the L3b stroke) reach it at ωn = 100 rad/s. Because the servo neither overshoots (ζ >= 1) nor is ever
commanded outside the stroke, the lengths stay inside their strokes.

The output [L, L̇] drives the plant's prismatic regulator joints (their PD set point). A command outside its
stroke is clamped and counted: a bookkeeping update counts each new command sample once per clamped channel
(the clamp itself is applied directly in the dynamics, so there is no delay). It checks the command after
every step, or, for a command that is a sample-and-hold at a known period (the controller's output), half
a period after each sample time, which spares the simulator a discrete update at every step.

Integration (`RegulatorConfig.servo_integration`): "plant_step" (default) makes [L, L̇] discrete state,
advanced with each step h of the discrete plant; the command is constant over a step, so the servo is a
linear system with a constant input there and the step is its exact solution x ← Φx + Ψf (Φ = e^(Sh),
Ψ = ∫₀ʰ e^(Sτ)dτ, precomputed), except when a rate is at or reaches its limit, where the step is one
classical RK4 step of the rate-limited equations. "continuous": [L, L̇] is continuous state, integrated by
the simulator's integrator.
"""


import dataclasses

import numba
import numpy as np
import scipy.linalg
from pydrake.common.value import Value
from pydrake.systems.framework import (BasicVector, Context, ContinuousState, ContinuousStateIndex, DiscreteStateIndex,
                                       DiscreteValues, LeafSystem, ValueProducer)

from aerobat_drake.config import ConfigError, check_choice, check_interval, check_positive, check_range
from aerobat_drake.kinematics import NOMINAL_REGULATOR_LENGTHS, REGULATOR_STROKES

_REFERENCE_STROKES = {s.name: (s.minimum, s.maximum) for s in REGULATOR_STROKES}
CLAMP_COUNT_TOLERANCE = 1e-9
"""How far outside its stroke a command must be to be counted as clamped, m: an optimiser's command that
sits on a stroke end differs from it by round-off (~1e-16 m), which is clamped but not counted."""


@dataclasses.dataclass
class RegulatorConfig:
    """Servo dynamics and strokes of the regulators (the same for both wings)."""

    natural_frequency: float = 100.0
    """ωn of each servo, rad/s (the reference's model)."""
    damping_ratio: float = 1.0
    """ζ of each servo (critically damped in the reference's model); >= 1 so that it never overshoots."""
    max_rate: float = 0.3
    """Rate limit v_max, m/s [A]."""
    l3b_stroke: list[float] = dataclasses.field(default_factory=lambda: list(_REFERENCE_STROKES["l3b"]))
    """[min, max] of L3b, m (the linkage assembles over a full crank turn everywhere in the reference's range)."""
    l5a_stroke: list[float] = dataclasses.field(default_factory=lambda: list(_REFERENCE_STROKES["l5a"]))
    """[min, max] of L5a, m."""
    l5b_stroke: list[float] = dataclasses.field(default_factory=lambda: list(_REFERENCE_STROKES["l5b"]))
    """[min, max] of L5b, m."""
    servo_integration: str = "plant_step"
    """"plant_step": [L, L̇] is discrete state stepped exactly with the plant's step (module docstring);
    "continuous": continuous state for the simulator's integrator."""

    def validate(self, path: str) -> None:
        check_positive(f"{path}.natural_frequency", self.natural_frequency)
        check_range(f"{path}.damping_ratio", self.damping_ratio, 1.0, 10.0)
        check_positive(f"{path}.max_rate", self.max_rate)
        check_choice(f"{path}.servo_integration", self.servo_integration, ("plant_step", "continuous"))
        for name, reference in _REFERENCE_STROKES.items():
            stroke = getattr(self, f"{name}_stroke")
            if len(stroke) != 2:
                raise ConfigError(f"{path}.{name}_stroke = {stroke!r} is invalid: must be [min, max] in metres")
            check_interval(f"{path}.{name}_stroke", stroke[0], stroke[1], within=reference)

    def stroke_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) bounds of the six regulators [left L3b, L5a, L5b, right L3b, L5a, L5b], m."""
        strokes = [self.l3b_stroke, self.l5a_stroke, self.l5b_stroke]
        lower = np.array([s[0] for s in strokes] * 2)
        upper = np.array([s[1] for s in strokes] * 2)
        return lower, upper

    def state_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """(A, B) of one servo with state [L, L̇] and input Ω: the paper's eq. (3) for one regulator."""
        wn, zeta = self.natural_frequency, self.damping_ratio
        return np.array([[0.0, 1.0], [-wn**2, -2 * zeta * wn]]), np.array([[0.0], [wn**2]])


@numba.njit(cache=True)
def servo_derivatives(x, forcing, servo_matrix, max_rate):
    """ẋ = S x + forcing of the servos' state x = [L (6), L̇ (6)] under `forcing` [0; ωn² Ω_clamped], with the
    rate limit: an acceleration that would push a rate beyond ±max_rate (m/s) once it is there is cut."""
    xdot = servo_matrix @ x + forcing
    for a in range(6, 12):
        if (x[a] >= max_rate and xdot[a] > 0.0) or (x[a] <= -max_rate and xdot[a] < 0.0):
            xdot[a] = 0.0
    return xdot


@numba.njit(cache=True)
def servo_step(x, forcing, step_response, step_matrix, servo_matrix, max_rate, h):
    """One step h (s) of the servos from x under a constant `forcing`: exactly Φx + Ψ·forcing
    (`step_response` = Ψ·forcing), or, if a rate is at or reaches ±max_rate, one classical RK4 step of
    `servo_derivatives`."""
    stepped = step_matrix @ x + step_response
    for a in range(6, 12):
        if abs(x[a]) >= max_rate or abs(stepped[a]) >= max_rate:
            k1 = servo_derivatives(x, forcing, servo_matrix, max_rate)
            k2 = servo_derivatives(x + 0.5 * h * k1, forcing, servo_matrix, max_rate)
            k3 = servo_derivatives(x + 0.5 * h * k2, forcing, servo_matrix, max_rate)
            k4 = servo_derivatives(x + h * k3, forcing, servo_matrix, max_rate)
            return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return stepped


class RegulatorActuators(LeafSystem):
    """Six second-order regulator servos with stroke clamping and a rate limit.

    Input port ``commanded_lengths`` (6, m). Output ports ``state`` ([L (6), L̇ (6)], m and m/s; the plant's
    regulator set point), ``lengths`` (6, m) and ``clamp_count`` (1: channels clamped so far, counted once per
    new command sample). State [L, L̇]: continuous (`time_step` None), or discrete, stepped every `time_step`
    seconds (module docstring); discrete state [last command (6), clamp count (1)].

    `command_period` (s): None if the command may change at any step (the bookkeeping then checks it after
    every step); else the command is held between multiples of this period (e.g. the controller's), and is
    checked half a period after each of them.
    """

    def __init__(self, config: RegulatorConfig = RegulatorConfig(), command_period: float | None = None,
                 time_step: float | None = None):
        super().__init__()
        config.validate("regulators")
        if command_period is not None:
            check_positive("command_period", command_period)
        if time_step is not None:
            check_positive("time_step", time_step)
        self._config = config
        self._lower, self._upper = config.stroke_limits()
        self._wn2 = config.natural_frequency**2
        self._two_zeta_wn = 2 * config.damping_ratio * config.natural_frequency
        self.set_name("regulators")
        nominal = np.tile(NOMINAL_REGULATOR_LENGTHS, 2)
        self._command = self.DeclareVectorInputPort("commanded_lengths", 6)
        # ẋ = S x + [0; ωn² Ω_clamped] for x = [L, L̇] (before the rate limit); the forcing term is cached, so
        # the clamp runs once per new command, not at every integrator stage or step (with discrete steps the
        # entry also holds the step's response to the forcing, Ψ·forcing, after it).
        self._servo_matrix = np.block([[np.zeros((6, 6)), np.eye(6)],
                                       [-self._wn2 * np.eye(6), -self._two_zeta_wn * np.eye(6)]])
        self._forcing = self.DeclareCacheEntry(
            "servo forcing", ValueProducer(allocate=Value[object](np.zeros(12)).Clone, calc=self._calc_forcing),
            {self._command.ticket()})
        self.time_step = time_step
        """The period of the discrete servo steps, s; None: [L, L̇] is continuous state."""
        initial = np.concatenate([nominal, np.zeros(6)])
        if time_step is None:
            self.DeclareContinuousState(BasicVector(initial), 6, 6, 0)
            servo_ticket = self.xc_ticket()
        else:
            # [Φ Ψ] from the exponential of [[S, I], [0, 0]]·h
            exponential = scipy.linalg.expm(np.block([[self._servo_matrix, np.eye(12)],
                                                      [np.zeros((12, 24))]]) * time_step)
            self._step_matrix, self._forcing_matrix = exponential[:12, :12], exponential[:12, 12:]
            self._servo = self.DeclareDiscreteState(initial)
            self.DeclarePeriodicDiscreteUpdateEvent(time_step, 0.0, self._step_servos)
            servo_ticket = self.discrete_state_ticket(self._servo)
        self._bookkeeping = self.DeclareDiscreteState(np.concatenate([nominal, [0.0]]))
        if command_period is None:
            self.DeclarePerStepDiscreteUpdateEvent(self._count_clamps)
        else:
            self.DeclarePeriodicDiscreteUpdateEvent(command_period, 0.5 * command_period, self._count_clamps)
        self._state_output = self.DeclareStateOutputPort(
            "state", ContinuousStateIndex(0) if time_step is None else DiscreteStateIndex(self._servo))
        self._lengths_output = self.DeclareVectorOutputPort(
            "lengths", 6, self._calc_lengths, prerequisites_of_calc={servo_ticket})
        self._clamp_output = self.DeclareVectorOutputPort(
            "clamp_count", 1, self._calc_clamp_count,
            prerequisites_of_calc={self.discrete_state_ticket(self._bookkeeping)})

    @property
    def config(self) -> RegulatorConfig:
        return self._config

    def get_commanded_lengths_input_port(self):
        return self._command

    def get_state_output_port(self):
        return self._state_output

    def get_lengths_output_port(self):
        return self._lengths_output

    def get_clamp_count_output_port(self):
        return self._clamp_output

    def set_state(self, context: Context, lengths, rates=np.zeros(6)) -> None:
        """Sets the servo lengths (m) and rates (m/s) in this system's context; lengths must lie inside the
        strokes. The last command is set to the lengths, so holding them is not counted as a new command."""
        lengths = np.asarray(lengths, dtype=float)
        if np.any(lengths < self._lower - 1e-12) or np.any(lengths > self._upper + 1e-12):
            raise ValueError(f"regulator lengths {lengths.tolist()} m lie outside the strokes "
                             f"[{self._lower.tolist()}, {self._upper.tolist()}]")
        servo_state = np.concatenate([lengths, np.asarray(rates, dtype=float)])
        if self.time_step is None:
            context.SetContinuousState(servo_state)
        else:
            context.SetDiscreteState(self._servo, servo_state)
        context.SetDiscreteState(self._bookkeeping, np.concatenate([lengths, [0.0]]))

    def servo_state(self, context: Context) -> np.ndarray:
        """[L (6), L̇ (6)] in this system's context (a copy), m and m/s."""
        if self.time_step is None:
            return context.get_continuous_state_vector().CopyToVector()
        return np.array(context.get_discrete_state(self._servo).value())

    def clamp(self, command: np.ndarray) -> np.ndarray:
        """The command limited to the strokes, m."""
        return np.clip(command, self._lower, self._upper)

    def _calc_forcing(self, context: Context, value) -> None:
        forcing = np.concatenate([np.zeros(6), self._wn2 * self.clamp(self._command.Eval(context))])
        if self.time_step is not None:  # and the step's response to it, Ψ·forcing
            forcing = np.concatenate([forcing, self._forcing_matrix @ forcing])
        value.set_value(forcing)

    def DoCalcTimeDerivatives(self, context: Context, derivatives: ContinuousState) -> None:
        if self.time_step is None:  # (the simulator asks every system, continuous state or not)
            derivatives.SetFromVector(servo_derivatives(context.get_continuous_state().CopyToVector(),
                                                        self._forcing.Eval(context)[:12], self._servo_matrix,
                                                        self._config.max_rate))

    def _step_servos(self, context: Context, discrete_state: DiscreteValues) -> None:
        forcing = self._forcing.Eval(context)
        discrete_state.set_value(self._servo, servo_step(
            context.get_discrete_state(self._servo).value(), forcing[:12], forcing[12:], self._step_matrix,
            self._servo_matrix, self._config.max_rate, self.time_step))

    def _count_clamps(self, context: Context, discrete_state: DiscreteValues) -> None:
        command = self._command.Eval(context)
        previous = context.get_discrete_state(self._bookkeeping).value()
        if np.array_equal(command, previous[:6]):
            return
        clamped = int(np.count_nonzero((command < self._lower - CLAMP_COUNT_TOLERANCE)
                                       | (command > self._upper + CLAMP_COUNT_TOLERANCE)))
        discrete_state.set_value(self._bookkeeping, np.concatenate([command, [previous[6] + clamped]]))

    def _calc_lengths(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self.servo_state(context)[:6])

    def _calc_clamp_count(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector([context.get_discrete_state(self._bookkeeping).value()[6]])
