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

Faults (`RegulatorFaultConfig`, all off by default) change the plant's servos and not the controller's
model of them: one regulator can stick at a given time, either held where it is or driven to a stroke end
whatever it is commanded, and each servo can have its own natural frequency.
"""


import dataclasses
import math

import numba
import numpy as np
import scipy.linalg
from pydrake.common.value import Value
from pydrake.systems.framework import (
    BasicVector,
    Context,
    ContinuousState,
    ContinuousStateIndex,
    DiscreteStateIndex,
    DiscreteValues,
    LeafSystem,
    ValueProducer,
)

from aerobat_drake.config import (
    check_choice,
    check_interval,
    check_length,
    check_nonnegative,
    check_positive,
    check_range,
)
from aerobat_drake.robot.kinematics import NOMINAL_REGULATOR_LENGTHS, REGULATOR_STROKES
from aerobat_drake.robot.plant import REGULATOR_NAMES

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
            check_interval(f"{path}.{name}_stroke", getattr(self, f"{name}_stroke"), within=reference)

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


STUCK_MODES = ("hold", "min", "max")
"""Choices of `RegulatorFaultConfig.stuck_mode`."""


@dataclasses.dataclass
class RegulatorFaultConfig:
    """How the plant's regulator servos differ from those the controller's model assumes; all off by default.

    Only `RegulatorActuators` sees these: the controller keeps its model (the cycle MPC's flap-cycle map
    and the collocation controller's prediction model are built with the nominal `RegulatorConfig`).
    """

    stuck_regulator: str = ""
    """The regulator that sticks, one of REGULATOR_NAMES ("left_l3b", "left_l5a", "left_l5b", "right_l3b",
    "right_l5a", "right_l5b"); "": none."""
    stuck_time: float = 1.0
    """When it sticks, s."""
    stuck_mode: str = "hold"
    """"hold": it stops where it is at `stuck_time` (its rate cut to zero) and stays there; "min" or "max":
    its servo drives it to that end of its stroke, where it stays. Either way, whatever it is commanded."""
    natural_frequencies: list[float] = dataclasses.field(default_factory=list)
    """ωn of each of the six plant servos [left L3b, L5a, L5b, right L3b, L5a, L5b], rad/s; empty: every
    servo at `RegulatorConfig.natural_frequency`, the value the controller's model assumes."""

    def validate(self, path: str) -> None:
        check_choice(f"{path}.stuck_regulator", self.stuck_regulator, ("",) + REGULATOR_NAMES)
        check_nonnegative(f"{path}.stuck_time", self.stuck_time)
        check_choice(f"{path}.stuck_mode", self.stuck_mode, STUCK_MODES)
        if self.natural_frequencies:
            check_length(f"{path}.natural_frequencies", self.natural_frequencies, 6)
            for k, wn in enumerate(self.natural_frequencies):
                check_positive(f"{path}.natural_frequencies[{k}]", wn)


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
    seconds (module docstring); discrete state [last command (6), clamp count (1)] and, with a stuck
    regulator, [stuck (0 or 1)], set by an event at the stuck time.

    `command_period` (s): None if the command may change at any step (the bookkeeping then checks it after
    every step); else the command is held between multiples of this period (e.g. the controller's), and is
    checked half a period after each of them. `faults`: the plant's servo faults (RegulatorFaultConfig).
    """

    def __init__(self, config: RegulatorConfig = RegulatorConfig(), command_period: float | None = None,
                 time_step: float | None = None, faults: RegulatorFaultConfig = RegulatorFaultConfig()):
        super().__init__()
        config.validate("regulators")
        faults.validate("regulator_faults")
        if command_period is not None:
            check_positive("command_period", command_period)
        if time_step is not None:
            check_positive("time_step", time_step)
        self._config, self._faults = config, faults
        self._lower, self._upper = config.stroke_limits()
        wn = np.asarray(faults.natural_frequencies or [config.natural_frequency] * 6, dtype=float)
        self._wn2 = wn**2
        self.set_name("regulators")
        nominal = np.tile(NOMINAL_REGULATOR_LENGTHS, 2)
        self._command = self.DeclareVectorInputPort("commanded_lengths", 6)
        # ẋ = S x + [0; ωn² Ω_clamped] for x = [L, L̇] (before the rate limit); the forcing term is cached, so
        # the clamp runs once per new command, not at every integrator stage or step (with discrete steps the
        # entry also holds the step's response to the forcing, Ψ·forcing, after it).
        self._servo_matrix = np.block([[np.zeros((6, 6)), np.eye(6)],
                                       [-np.diag(self._wn2), -np.diag(2 * config.damping_ratio * wn)]])
        forcing_prerequisites = {self._command.ticket()}
        self._stuck_channel = None
        if faults.stuck_regulator:
            self._stuck_channel = REGULATOR_NAMES.index(faults.stuck_regulator)
            self._stuck = self.DeclareDiscreteState([0.0])
            forcing_prerequisites.add(self.discrete_state_ticket(self._stuck))
            # Once, at the stuck time (an infinite period: no second event).
            self.DeclarePeriodicUnrestrictedUpdateEvent(math.inf, faults.stuck_time, self._stick)
        self._forcing = self.DeclareCacheEntry(
            "servo forcing", ValueProducer(allocate=Value[object](np.zeros(12)).Clone, calc=self._calc_forcing),
            forcing_prerequisites)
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
            self._step_matrix, self._forcing_matrix = (np.ascontiguousarray(block) for block in
                                                        (exponential[:12, :12], exponential[:12, 12:]))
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
        strokes. The last command is set to the lengths, so holding them is not counted as a new command.
        (A stuck regulator's fault state is left as it is: unstuck in a new context.)"""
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

    def _is_stuck(self, context: Context) -> bool:
        return self._stuck_channel is not None and context.get_discrete_state(self._stuck).value()[0] > 0

    def _is_held(self, context: Context) -> bool:
        return self._faults.stuck_mode == "hold" and self._is_stuck(context)

    def _calc_forcing(self, context: Context, value) -> None:
        command = self.clamp(self._command.Eval(context))
        if self._faults.stuck_mode != "hold" and self._is_stuck(context):
            k = self._stuck_channel
            command[k] = (self._lower if self._faults.stuck_mode == "min" else self._upper)[k]
        forcing = np.concatenate([np.zeros(6), self._wn2 * command])
        if self.time_step is not None:  # and the step's response to it, Ψ·forcing
            forcing = np.concatenate([forcing, self._forcing_matrix @ forcing])
        value.set_value(forcing)

    def DoCalcTimeDerivatives(self, context: Context, derivatives: ContinuousState) -> None:
        if self.time_step is None:  # (the simulator asks every system, continuous state or not)
            xdot = servo_derivatives(context.get_continuous_state().CopyToVector(), self._forcing.Eval(context)[:12],
                                     self._servo_matrix, self._config.max_rate)
            if self._is_held(context):
                xdot[[self._stuck_channel, 6 + self._stuck_channel]] = 0.0
            derivatives.SetFromVector(xdot)

    def _step_servos(self, context: Context, discrete_state: DiscreteValues) -> None:
        forcing = self._forcing.Eval(context)
        x = context.get_discrete_state(self._servo).value()
        stepped = servo_step(x, forcing[:12], forcing[12:], self._step_matrix, self._servo_matrix,
                             self._config.max_rate, self.time_step)
        if self._is_held(context):
            stepped[[self._stuck_channel, 6 + self._stuck_channel]] = [x[self._stuck_channel], 0.0]
        discrete_state.set_value(self._servo, stepped)

    def _stick(self, context: Context, state) -> None:
        """The stuck regulator's event: it sticks (and, held, stops: its rate is cut to zero)."""
        if self._faults.stuck_mode == "hold":
            x = self.servo_state(context)
            x[6 + self._stuck_channel] = 0.0
            if self.time_step is None:
                state.get_mutable_continuous_state().SetFromVector(x)
            else:
                state.get_mutable_discrete_state().get_mutable_vector(self._servo).SetFromVector(x)
        state.get_mutable_discrete_state().get_mutable_vector(self._stuck).SetFromVector([1.0])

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
