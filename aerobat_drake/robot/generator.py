"""The generator: one motor that flaps both wings by turning their cranks, at a commanded frequency.

The motor is the plant's PD-controlled crank actuators (plant.py); this system is its set point, the
desired crank state [θ1, θ̇1], the same for both cranks (the right crank is the mirror of the left one, so
the same planar angle turns both wings together). The flapping frequency is the robot's throttle.

The crank's phase is state, integrated exactly from the frequency: every `command_period` the generator
reads its frequency command (Hz; clamped to `frequency_range`) and plans the next period's crank rate as a
ramp towards it at most `max_frequency_rate` steep (the motor's acceleration), so that between two reads

    θ1(t) = θ_k + ω_k τ + ½ α_k τ²,   θ̇1(t) = ω_k + α_k τ,   τ = t − t_k,

with [t_k, θ_k, ω_k, α_k] its discrete state (ω = 2πf). With no command connected, or a command equal to
the frequency it runs at, nothing changes: θ1(t) = θ1(0) + 2πf·t, the paper's constant 10 Hz.
"""


import dataclasses
import math

import numpy as np
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

from aerobat_drake.config import check_interval, check_length, check_positive, check_range


@dataclasses.dataclass
class GeneratorConfig:
    """The flapping motor."""

    frequency: float = 10.0
    """Flapping (crank) frequency at t = 0, Hz (the paper's constant 10 Hz); without a frequency command,
    the frequency throughout."""
    initial_crank_angle: float = math.radians(-90.0)
    """θ1 at t = 0, rad (the reference's start, −90°)."""
    frequency_range: list[float] = dataclasses.field(default_factory=lambda: [6.0, 15.0])
    """[min, max] of the commanded frequency, Hz [A]: a flapper of the robot's size reaches about 11 Hz
    (Liu et al. 2019); the upper end leaves room to ask what a faster motor would buy (docs/throttle.md)."""
    max_frequency_rate: float = 20.0
    """The largest rate of change of the frequency, Hz/s [A]: the motor's acceleration (2 Hz within a wing
    beat at 10 Hz)."""
    command_period: float = 1e-3
    """How often the frequency command is read and the next ramp planned, s."""

    def validate(self, path: str) -> None:
        check_positive(f"{path}.frequency", self.frequency)
        check_range(f"{path}.frequency", self.frequency, 0.0, 100.0)
        check_range(f"{path}.initial_crank_angle", self.initial_crank_angle, -2 * math.pi, 2 * math.pi)
        check_length(f"{path}.frequency_range", self.frequency_range, 2)
        check_interval(f"{path}.frequency_range", self.frequency_range, within=(1e-3, 100.0))
        check_range(f"{path}.frequency", self.frequency, *self.frequency_range)
        check_positive(f"{path}.max_frequency_rate", self.max_frequency_rate)
        check_positive(f"{path}.command_period", self.command_period)

    @property
    def period(self) -> float:
        """One flap cycle 1/f at the initial frequency, s."""
        return 1.0 / self.frequency

    @property
    def crank_rate(self) -> float:
        """θ̇1 at the initial frequency, rad/s."""
        return 2 * math.pi * self.frequency

    def crank_angle(self, time: float) -> float:
        """θ1(t) at the constant initial frequency, rad (not wrapped)."""
        return self.initial_crank_angle + self.crank_rate * time


_T, _ANGLE, _RATE, _ACCELERATION = range(4)
"""Entries of the generator's discrete state: the last plan's start t_k (s), θ_k (rad), ω_k (rad/s),
α_k (rad/s²)."""


class Generator(LeafSystem):
    """The crank set point at the commanded frequency (module docstring).

    Input port ``frequency_command`` (1, Hz; optional: unconnected, the configured frequency throughout).
    Output ports ``crank_desired_state`` ([θ1 left, θ1 right, θ̇1 left, θ̇1 right], rad and rad/s) and
    ``flap_frequency`` (1, Hz: θ̇1/2π now), both from the discrete state and the time.
    """

    def __init__(self, config: GeneratorConfig = GeneratorConfig()):
        super().__init__()
        config.validate("generator")
        self._config = config
        self.set_name("generator")
        self._command = self.DeclareVectorInputPort("frequency_command", 1)
        self._plan = self.DeclareDiscreteState(self.initial_plan(config.frequency))
        prerequisites = {self.time_ticket(), self.discrete_state_ticket(self._plan)}
        self._output = self.DeclareVectorOutputPort("crank_desired_state", 4, self._calc_desired_state,
                                                    prerequisites_of_calc=prerequisites)
        self._frequency_output = self.DeclareVectorOutputPort("flap_frequency", 1, self._calc_frequency,
                                                              prerequisites_of_calc=prerequisites)
        self.DeclarePeriodicDiscreteUpdateEvent(config.command_period, 0.0, self._read_command)
        self._range = np.array(config.frequency_range, dtype=float)
        self._max_acceleration = 2 * math.pi * config.max_frequency_rate

    @property
    def config(self) -> GeneratorConfig:
        return self._config

    def initial_plan(self, frequency: float) -> np.ndarray:
        """The discrete state of a start at t = 0 from the configured crank angle at `frequency` (Hz)."""
        return np.array([0.0, self._config.initial_crank_angle, 2 * math.pi * frequency, 0.0])

    def set_frequency(self, context: Context, frequency: float) -> None:
        """Sets this system's `context` to a start at t = 0 at `frequency` (Hz)."""
        context.SetDiscreteState(self._plan, self.initial_plan(frequency))

    def get_frequency_command_input_port(self):
        return self._command

    def get_crank_desired_state_output_port(self):
        return self._output

    def get_flap_frequency_output_port(self):
        return self._frequency_output

    def _phase(self, context: Context) -> tuple[float, float]:
        """(θ1, θ̇1) now, rad and rad/s."""
        t_k, angle, rate, acceleration = context.get_discrete_state(self._plan).get_value()
        tau = context.get_time() - t_k
        return angle + rate * tau + 0.5 * acceleration * tau * tau, rate + acceleration * tau

    def _calc_desired_state(self, context: Context, output: BasicVector) -> None:
        angle, rate = self._phase(context)
        output.SetFromVector([angle, angle, rate, rate])

    def _calc_frequency(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector([self._phase(context)[1] / (2 * math.pi)])

    def next_plan(self, time: float, plan, command: float) -> np.ndarray | None:
        """The plan [t_k, θ_k, ω_k, α_k] from `time` (s) on, reading the frequency `command` (Hz) with the
        plan `plan` running: a ramp of the crank rate towards the command (clamped to the range), at most
        the motor's acceleration steep, to be reached by the next read. None if the plan stands (it runs at
        the command already)."""
        t_k, angle, rate, acceleration = plan
        target = 2 * math.pi * float(np.clip(command, *self._range))
        tau = time - t_k
        angle, rate = angle + rate * tau + 0.5 * acceleration * tau * tau, rate + acceleration * tau
        if target == rate and acceleration == 0.0:
            return None  # (so a constant flight stays bit for bit)
        period = self._config.command_period
        change = float(np.clip(target - rate, -self._max_acceleration * period, self._max_acceleration * period))
        if abs(target - rate - change) <= 1e-12 * target and abs(change) <= 1e-12 * target:
            change, rate = 0.0, target  # there, to round-off: run at the command from now on
        return np.array([time, angle, rate, change / period])

    def cycle_duration(self, frequency: float, command: float) -> float:
        """The time the crank takes to turn once from t = 0, starting at `frequency` and commanded to
        `command` (Hz) from then on: the plans of the reads at 0, p, 2p, ... integrated exactly, s.

        Raises:
            ValueError: if the crank does not turn once within 100 s.
        """
        plan, period = self.initial_plan(frequency), self._config.command_period
        turn = plan[_ANGLE] + 2 * math.pi
        for k in range(int(100.0 / period)):
            start = k * period
            new = self.next_plan(start, plan, command)
            plan = plan if new is None else new
            t_k, angle, rate, acceleration = plan
            tau = start + period - t_k
            if angle + rate * tau + 0.5 * acceleration * tau * tau >= turn:
                left = turn - angle  # ½ α τ² + ω τ = left, for τ ≥ 0 (the stable root)
                return t_k + 2 * left / (rate + math.sqrt(rate * rate + 2 * acceleration * left))
        raise ValueError(f"the crank does not turn once within 100 s from {frequency} Hz, commanded {command} Hz")

    def _read_command(self, context: Context, discrete_state: DiscreteValues) -> None:
        if not self._command.HasValue(context):
            return
        plan = self.next_plan(context.get_time(), context.get_discrete_state(self._plan).get_value(),
                              self._command.Eval(context)[0])
        if plan is not None:
            discrete_state.set_value(self._plan, plan)


class MotorWork(LeafSystem):
    """The crank motor's mechanical work W = ∫ Σ τ_i θ̇_i dt over both cranks, J.

    Input ports ``crank_torque`` (2, N·m: the plant's PD effort on the cranks, from its net actuation) and
    ``crank_rate`` (2, rad/s: the cranks' joint rates). Output port ``motor_work`` (1, J) from its discrete
    state, which adds τ·θ̇·h at every plant step h: its update runs in the same context as the plant's own
    step, so the torque is that step's, from the plant's cached solve (no solve of its own); the rate is
    the step's start's (first order in h). The motor's mean power over a window is the work's change
    over it divided by its length.
    """

    def __init__(self, time_step: float):
        super().__init__()
        self.set_name("motor_work")
        self._torque = self.DeclareVectorInputPort("crank_torque", 2)
        self._rate = self.DeclareVectorInputPort("crank_rate", 2)
        self._work = self.DeclareDiscreteState(1)
        self.DeclareStateOutputPort("motor_work", self._work)
        self._time_step = time_step
        self.DeclarePeriodicDiscreteUpdateEvent(time_step, 0.0, self._add_step)

    def _add_step(self, context: Context, discrete_state: DiscreteValues) -> None:
        work = context.get_discrete_state(self._work).get_value()[0]
        power = float(self._torque.Eval(context) @ self._rate.Eval(context))
        discrete_state.get_mutable_vector(self._work).SetFromVector([work + power * self._time_step])
