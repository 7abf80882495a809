"""The two-rate cascade: the cycle MPC sets the gait once per wing beat, the paper's collocation controller
corrects it within the beat at 200 Hz.

    reference ──┬──────────────────────────────> cycle_mpc (once per turn of the crank) ──gait Ω_g (6)──┬──> (+) ──> Ω
                │                                   └──flap_frequency_command                          │     ^
                └──> collocation (200 Hz): the periodic flight's own attitude z*(φ) + the reference's  │     │
                     offsets, the commands within Ω_g ± the authority ────────────── offset δ (6) ─────┴─────┘

Outer loop (`CycleMPCController`, control/cycle_mpc.py, as it flies alone): the slow, unstable pitch–climb and
lateral modes, the altitude and the gait, on the full model's flap-cycle map. Inner loop
(`OrbitTrackingCollocation`, the shared collocation program of control/collocation.py, solved by SQP with
SNOPT): every 5 ms, from the measured state and the crank's angle, it solves for commands Ω_i inside
[Ω_g − a_eff, Ω_g + a_eff] (a_eff: `authority` reduced so that each regulator and its mirror image can both
move by it inside the strokes, `OrbitTrackingCollocation.offset_limits`), with the command cost anchored at
the gait ((Ω_i − Ω_g)ᵀR(Ω_i − Ω_g), the offsets that move both wings alike weighed far more), tracking at
each knot the periodic flight's own within-cycle attitude and rates at that knot's crank phase, z*(φ_k),
shifted by the roll and pitch the reference asks for beyond the flight's own cycle means, and the roll by
an integral of its error (`Cascade.roll_integral_gain`). Tracking the orbit instead of a constant is what
keeps a within-cycle controller from chasing the flapping's own swing (docs/does_it_fly.md); the bound
keeps the two loops from fighting over the gait. Its offset δ = Ω_1 − Ω_g is held until its next tick, and
the cascade commands Ω_g(t) + δ: a gait change at a cycle's start reaches the regulators at once. The
outer loop reads the regulators' state less [δ, 0] (the lengths its own gait gives), so that it does not
take the inner loop's offsets into its next gait (docs/cascade.md).

z*(φ) is recorded once per process from the scenario's trimmed start (a periodic flight) flown for one
cycle with the regulators held at the flap-cycle model's lengths (flight.periodic_orbit): the same
within-cycle history the cycle-start estimator subtracts.
"""

import dataclasses
import math
from pathlib import Path

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import Adder, MatrixGain

from aerobat_drake.config import ConfigError, check_length, check_nonnegative
from aerobat_drake.control.collocation import knot_times
from aerobat_drake.control.controller import CollocationController
from aerobat_drake.control.controller_config import NUM_TRACKED, Collocation
from aerobat_drake.control.cycle_mpc import CycleMPC, CycleMPCController
from aerobat_drake.control.prediction import PredictionModel
from aerobat_drake.control.state import NUM_REGULATORS
from aerobat_drake.flight.flap_cycle_model import FlapCycleModel
from aerobat_drake.flight.periodic_orbit import periodic_history
from aerobat_drake.sensing.estimator import heading_rotation

DEFAULT_CASCADE_MODEL_FILE = Path(__file__).parents[1] / "models" / "free_flight_prediction_model.json"
"""The inner loop's prediction model, identified about the free flight (scripts/identify_prediction_model.py
--free-flight)."""


def _inner_default() -> Collocation:
    return Collocation(weights=[100.0, 0.0, 0.01, 0.0, 0.01], command_weight=1e6)


@dataclasses.dataclass
class Cascade:
    """The two-rate cascade as a scenario's controller (``controller: !Cascade {...}``; module docstring):
    the outer cycle MPC's and the inner collocation controller's settings and the inner loop's authority
    (SI units, radians)."""

    cycle_mpc: CycleMPC = dataclasses.field(default_factory=CycleMPC)
    """The outer loop, once per wing beat (its model file: the free flight's flap-cycle map)."""
    collocation: Collocation = dataclasses.field(default_factory=_inner_default)
    """The inner loop at 200 Hz: its prediction model (`model_file`; empty: DEFAULT_CASCADE_MODEL_FILE,
    identified about the free flight) and weights. By default it tracks the roll and the roll and yaw rates
    of the orbit (the pitch is the outer loop's), with r = 1e6/m² on the offsets (±1 mm on one pair of regulators costs
    as much as an 8° roll error at one knot). Measured in the default free flight: with the paper's r = 1000/m²
    the offsets switch between ±authority within each wing beat, the within-cycle roll and pitch rates
    they drive (−1.7 and −0.8 rad/s off the orbit at a cycle's start, 0.13 s into the bank) are what the
    outer loop samples, and its response tumbles the robot within 0.5 s; with r = 1e6/m² the offsets stay
    a fraction of a millimetre and the two loops fly the bank together (docs/cascade.md)."""
    authority: list[float] = dataclasses.field(default_factory=lambda: [1e-3] * NUM_REGULATORS)
    """a (6), m: the inner loop's commands stay within the gait ± a (and the strokes), per regulator
    [left L3b, L5a, L5b, right L3b, L5a, L5b]."""
    symmetric_offset_weight: float = 1e9
    """r_s, 1/m²: the command cost weighs the inner loop's offsets δ = Ω − Ω_g as r|δ_a|² + r_s|δ_s|² times 2,
    δ_a = (δ_left − δ_right)/2 the part that moves the wings oppositely (r: `collocation.command_weight`) and
    δ_s = (δ_left + δ_right)/2 the part that moves them alike. The symmetric part acts on pitch and climb,
    the outer loop's slow modes, which the inner loop's horizon of a fraction of a wing beat does not see;
    r_s = r weighs both alike (the paper's r|δ|²)."""
    roll_integral_gain: float = 3.0
    """k_i, 1/s: the inner loop's roll reference is shifted by k_i ∫ e dt, e the roll error against the
    reference on the orbit (z_ref's roll at the tick's crank angle less the measured roll), integrated over
    the ticks (0: no integral action): the offset-free roll. Measured on the default banking turn, the mean
    roll error over 2.0–3.8 s is −0.59° without it and −0.27° with 3/s (docs/cascade.md)."""
    roll_integral_limit: float = math.radians(5.0)
    """The largest shift k_i ∫ e dt, rad (the integral is clipped to it: no wind-up at a stroke's end)."""
    roll_integral_band: float = math.radians(2.0)
    """The integral grows only while |e| ≤ this, rad (conditional integration: not over a step's transient,
    whose error the proportional action removes)."""
    orbit_samples: int = 200
    """Samples of the periodic flight's within-cycle attitude z*(φ) over one cycle (linearly interpolated in
    the crank's phase)."""

    def validate(self, path: str) -> None:
        self.cycle_mpc.validate(f"{path}.cycle_mpc")
        self.collocation.validate(f"{path}.collocation")
        check_length(f"{path}.authority", self.authority, NUM_REGULATORS)
        for i, value in enumerate(self.authority):
            check_nonnegative(f"{path}.authority[{i}]", value)
        check_nonnegative(f"{path}.symmetric_offset_weight", self.symmetric_offset_weight)
        check_nonnegative(f"{path}.roll_integral_gain", self.roll_integral_gain)
        check_nonnegative(f"{path}.roll_integral_limit", self.roll_integral_limit)
        check_nonnegative(f"{path}.roll_integral_band", self.roll_integral_band)
        if not (isinstance(self.orbit_samples, int) and 10 <= self.orbit_samples <= 10000):
            raise ConfigError(f"{path}.orbit_samples = {self.orbit_samples!r} is invalid: must be an integer in "
                              f"[10, 10000]")
        if self.collocation.cycle_mean_measurement:
            raise ConfigError(f"{path}.collocation.cycle_mean_measurement is invalid in a cascade: the inner loop "
                              f"tracks the within-cycle orbit, which a cycle mean does not have")

    def offset_weights(self) -> np.ndarray:
        """R (6, 6), 1/m²: r P_a + r_s P_s, P_a and P_s the projections on the offsets that move the wings
        oppositely and alike (`symmetric_offset_weight`)."""
        half = 0.5 * np.eye(NUM_REGULATORS // 2)
        alike = np.block([[half, half], [half, half]])
        return self.collocation.command_weight * (np.eye(NUM_REGULATORS) - alike) + self.symmetric_offset_weight * alike

    def load_model(self) -> FlapCycleModel:
        """The outer loop's flap-cycle model (what a cycle-keyed consumer of the scenario's controller reads)."""
        return self.cycle_mpc.load_model()


def orbit_air_velocity(history) -> np.ndarray:
    """v*_B (J, 3), m/s: the body's velocity expressed in B along a within-cycle history x*(φ) (J, 8) of
    [roll, pitch, ω_B, v_H] (flight.periodic_orbit; v_H in the heading frame): its air velocity in still
    air."""
    return np.array([heading_rotation(x[0], x[1]).T @ x[5:8] for x in np.asarray(history, dtype=float)])


class OrbitTrackingCollocation(CollocationController):
    """The inner loop (module docstring): the collocation controller on deviations from the periodic flight.

    Ports: those of :class:`CollocationController` (with ``crank_angle``), and input ``gait`` (6, m: the
    outer loop's command), output ``regulator_offset`` (6, m: δ = Ω_1 − Ω_g of the last good solve, from
    discrete state; 0 before the first). Its ``regulator_command`` is Ω_1 itself.

    Its model is a deviation model about the orbit (identification.orbit_deviation_model): its air-velocity
    input is v_B0 plus the measured air velocity's deviation from the orbit's v*_B at the tick's crank
    angle, held over the horizon.

    Args:
        model: the prediction model (its crank phase is the measured crank angle's).
        config: the collocation settings.
        orbit: x*(φ) = [roll, pitch, ω_B, v_H] (rad, rad/s, m/s) at the crank angles φ_j = φ_init + 2πj/(J − 1),
            j = 0 … J − 1 (J, 8; flight.periodic_orbit): one cycle of the periodic flight, its last row
            the cycle's end.
        authority: a (6), m.
        command_weights: R (6, 6) of the offsets' cost, 1/m² (default `config.command_weight`·I).
        roll_integral_gain: k_i of the integral action (:class:`Cascade`), 1/s; its state, the shift
            k_i ∫ e dt of the roll reference (rad), is discrete state.
        roll_integral_limit: the largest shift of the roll reference, rad.
        roll_integral_band: the roll error band the integral action integrates in, rad.
    """

    def __init__(self, model: PredictionModel, config: Collocation, orbit, authority, command_weights=None,
                 roll_integral_gain: float = 0.0, roll_integral_limit: float = 0.0, roll_integral_band: float = 0.0):
        super().__init__(model, config, command_weights)
        orbit = np.asarray(orbit, dtype=float)
        if orbit.ndim != 2 or orbit.shape[1] != 8 or orbit.shape[0] < 3:
            raise ValueError(f"the orbit must be x* at J ≥ 3 crank angles over a cycle (J, 8), got shape "
                             f"{orbit.shape}")
        self._orbit = np.column_stack([orbit[:, :NUM_TRACKED], orbit_air_velocity(orbit)])
        self._orbit_phases = np.linspace(0.0, 2 * math.pi, orbit.shape[0])
        self._orbit_mean = orbit[:-1, :2].mean(axis=0)
        self._authority = np.asarray(authority, dtype=float)
        self.gait_input = self.DeclareVectorInputPort("gait", NUM_REGULATORS)
        self._offset_index = self.DeclareDiscreteState(np.zeros(NUM_REGULATORS))
        self.offset_output = self.DeclareStateOutputPort("regulator_offset", self._offset_index)
        self._integral_gain, self._integral_limit = float(roll_integral_gain), float(roll_integral_limit)
        self._integral_band = float(roll_integral_band)
        self._shift_index = self.DeclareDiscreteState(np.zeros(1))

    @property
    def orbit_mean(self) -> np.ndarray:
        """The periodic flight's cycle-mean [roll, pitch], rad (Drake's RollPitchYaw of R_WB)."""
        return self._orbit_mean.copy()

    def along_orbit(self, phases) -> np.ndarray:
        """[z*, v*_B] (len(phases), 8) at crank angles `phases` (rad), interpolated linearly: the periodic
        flight's [roll, pitch] (rad), ω_B (rad/s) and air velocity in B (m/s)."""
        along = np.mod(np.asarray(phases, dtype=float) - self.model.crank_angle_initial, 2 * math.pi)
        return np.column_stack([np.interp(along, self._orbit_phases, column) for column in self._orbit.T])

    def orbit_reference(self, phases, reference) -> np.ndarray:
        """z_ref at crank angles `phases` (rad): z*(φ) plus the reference's [roll, pitch] (rad, the pitch a
        cycle mean) beyond the orbit's own cycle means: (len(phases), 5)."""
        z = self.along_orbit(np.atleast_1d(phases))[:, :NUM_TRACKED]
        z[:, :2] += np.asarray(reference, dtype=float)[:2] - self._orbit_mean
        return z

    def _air_velocity(self, context, phase0: float):
        return (self.model.air_velocity_nominal + self.air_velocity_input.Eval(context)
                - self.along_orbit([phase0])[0, NUM_TRACKED:])

    def offset_limits(self, gait) -> np.ndarray:
        """a_eff (6), m: the offsets' bound about `gait` (6, m), the authority reduced so that each regulator
        and its mirror image on the other wing can both move by it either way inside the strokes (≥ 0).

        Clipped at a stroke's end alone, an offset that moves the wings oppositely would move them alike:
        with the level trim's L5b 0.21 mm below its maximum, the inner loop's ±1 mm roll offsets on L5b
        lowered both wings' L5b (measured), a pitch input that the inner loop does not weigh and the outer
        loop does not expect."""
        gait = np.asarray(gait, dtype=float)
        room = np.minimum.reduce([self._authority, gait - self.model.lengths_min, self.model.lengths_max - gait])
        half = NUM_REGULATORS // 2
        return np.maximum(np.tile(np.minimum(room[:half], room[half:]), 2), 0.0)

    def _tick_problem(self, context, phase0: float, horizon: float):
        gait = self.gait_input.Eval(context)
        phases = phase0 + self.model.phase_rate * knot_times(horizon, self.config.knots)
        limits = self.offset_limits(gait)
        reference = self.reference_input.Eval(context).copy()
        reference[0] += context.get_discrete_state(self._shift_index).get_value()[0]
        return self.orbit_reference(phases, reference), gait, (gait - limits, gait + limits)

    def _update(self, context, discrete_state):
        solution, gait, ok = self._solve(context, discrete_state)
        if ok:
            discrete_state.get_mutable_vector(self._offset_index).SetFromVector(solution.commands[0] - gait)
        if self._integral_gain > 0:
            roll = self.body_state_input.Eval(context)[0]
            error = self.orbit_reference([self._crank_angle(context)], self.reference_input.Eval(context))[0, 0] - roll
            shift = context.get_discrete_state(self._shift_index).get_value()[0]
            if abs(error) <= self._integral_band:  # (False for a non-finite error)
                shift = float(np.clip(shift + self._integral_gain * self.config.period * error,
                                      -self._integral_limit, self._integral_limit))
            discrete_state.get_mutable_vector(self._shift_index).SetFromVector([shift])


class CascadeController(Diagram):
    """The cascade (module docstring) as one Diagram with the controllers' port contract (control/ports.py):
    inputs body_state, regulator_state, reference, air_velocity_B, crank_angle (and position_W with the
    throttle); outputs regulator_command (Ω_g + δ), solve_statistics (the inner loop's: the paper's
    controller, 200 Hz), flap_frequency_command (with the throttle) and each loop's statistics apart,
    cycle_mpc_statistics and collocation_statistics. Its subsystems: "cycle_mpc", "collocation", the adder
    "command" (Ω_g + δ), and "less_offset" and "outer_regulator_state" (the regulators' state less [δ, 0],
    the outer loop's input)."""

    def __init__(self, outer: CycleMPCController, inner: OrbitTrackingCollocation):
        super().__init__()
        builder = DiagramBuilder()
        outer.set_name("cycle_mpc")
        inner.set_name("collocation")
        builder.AddSystem(outer)
        builder.AddSystem(inner)
        adder = builder.AddNamedSystem("command", Adder(2, NUM_REGULATORS))
        # The outer loop sees the regulators as its own gait moves them: the measured state less the inner
        # loop's held offset (the lengths; the rates as measured). It plans from the lengths at a cycle's
        # start and weighs the change of the gait from them: given the inner loop's offsets in those
        # lengths, it would take each cycle's offset into the next cycle's gait, and the two loops would
        # ratchet the gait to the strokes' ends (measured: the asymmetric L3b at −6.4 mm within 0.2 s of
        # the bank's start, and a tumble).
        own = builder.AddNamedSystem("outer_regulator_state", Adder(2, 2 * NUM_REGULATORS))
        unoffset = builder.AddNamedSystem("less_offset", MatrixGain(
            np.vstack([-np.eye(NUM_REGULATORS), np.zeros((NUM_REGULATORS, NUM_REGULATORS))])))
        builder.Connect(inner.offset_output, unoffset.get_input_port())
        builder.Connect(unoffset.get_output_port(), own.get_input_port(1))
        builder.Connect(own.get_output_port(), outer.GetInputPort("regulator_state"))
        for name in ("body_state", "regulator_state", "reference", "air_velocity_B", "crank_angle", "position_W"):
            users = [system for system in (outer, inner) if system.HasInputPort(name)]
            if not users:  # position_W: only a throttled outer loop holds the altitude
                continue
            if name == "regulator_state":
                users = [own, inner]
                index = builder.ExportInput(own.get_input_port(0), name)
            else:
                index = builder.ExportInput(users[0].GetInputPort(name), name)
            for system in users[1:]:
                builder.ConnectInput(index, system.GetInputPort(name))
        builder.Connect(outer.GetOutputPort("regulator_command"), inner.gait_input)
        builder.Connect(outer.GetOutputPort("regulator_command"), adder.get_input_port(0))
        builder.Connect(inner.offset_output, adder.get_input_port(1))
        builder.ExportOutput(adder.get_output_port(), "regulator_command")
        builder.ExportOutput(inner.statistics_output, "solve_statistics")
        builder.ExportOutput(outer.statistics_output, "cycle_mpc_statistics")
        builder.ExportOutput(inner.statistics_output, "collocation_statistics")
        if outer.HasOutputPort("flap_frequency_command"):
            builder.ExportOutput(outer.GetOutputPort("flap_frequency_command"), "flap_frequency_command")
        builder.BuildInto(self)
        self.outer, self.inner = outer, inner

    @property
    def sample_period(self) -> float:
        """The inner loop's period, s (the commands also change at each wing beat's start)."""
        return self.inner.sample_period


def make_cascade(config: Cascade, scenario) -> CascadeController:
    """The cascade of `config` for the robot of `scenario` (its regulators, generator and trimmed start: the
    periodic flight whose within-cycle attitude the inner loop tracks)."""
    outer = CycleMPCController(config.load_model(), config.cycle_mpc, scenario.generator, scenario.plant.time_step)
    model = PredictionModel.load(config.collocation.model_file or DEFAULT_CASCADE_MODEL_FILE, scenario.regulators,
                                 scenario.generator)
    orbit = periodic_history(scenario, config.orbit_samples, field="scenario.controller")
    return CascadeController(outer, OrbitTrackingCollocation(model, config.collocation, orbit, config.authority,
                                                             config.offset_weights(), config.roll_integral_gain,
                                                             config.roll_integral_limit, config.roll_integral_band))
