"""The paper's collocation controller (Section IV) as a Drake LeafSystem with a 200 Hz discrete update.

Each tick the controller warm-starts from its previous solution shifted by one period and solves for
the measured state, crank angle φ0, air velocity and references. The output is Ω_1, the command at the
current knot, held until the next tick (L_nom before the first). **Failure policy:** if the solver does
not report success (infeasible, iteration or time limit, numerical trouble; SQP: any of its QPs) or
returns a non-finite command, the controller holds the last good command, counts the failure and logs
it; the simulation never stops because of the controller.

Solve times of the SQP, the NLP and the DirectCollocation baseline on one recorded closed-loop sequence:
aerobat_drake.studies.benchmark.controller_solve_times.
"""

import logging

import numpy as np

from aerobat_drake.control.controller_config import Collocation
from aerobat_drake.control.nlp import CollocationProgram
from aerobat_drake.control.ports import RegulatorController
from aerobat_drake.control.prediction import PredictionModel
from aerobat_drake.control.sqp import CollocationSQP
from aerobat_drake.control.state import NUM_REGULATORS, NUM_STATES

_log = logging.getLogger(__name__)


class CollocationController(RegulatorController):
    """The collocation controller: a periodic discrete update that solves the collocation program
    (:class:`CollocationSQP` by default, :class:`CollocationProgram` with `method: nlp`), its command cost
    weighted by `command_weights` (R, 6×6, 1/m²; default `config.command_weight`·I).

    Ports: those of the controllers' contract (control/ports.py), with ``crank_angle``. Two inputs are
    optional: ``crank_angle`` (if unconnected, φ0 + 2πf t from the config and the model) and
    ``air_velocity_B`` (if unconnected, the model's identification value v_B0).

    Discrete state groups: the command (6), the statistics and the warm start 𝒴 with its crank angle
    [𝒴, φ0, valid]. A Simulator can therefore be reset and a Context cloned.

    The warm start is the last solution (SQP: the last iterate, even one whose defects are not yet within
    tolerance, so that a cold start keeps converging over the next ticks; NLP: the last successful
    solution), shifted by one period.
    """

    def __init__(self, model: PredictionModel, config: Collocation = Collocation(), command_weights=None):
        config.validate("controller")
        super().__init__(model.lengths_nominal, crank_angle=True)
        self.model = model
        self.config = config
        self.program = (CollocationSQP if config.method == "sqp" else CollocationProgram)(model, config,
                                                                                       command_weights=command_weights)
        n = config.knots
        self._num_decisions = (NUM_STATES + NUM_REGULATORS) * n + 1
        self._warm_index = self.DeclareDiscreteState(np.zeros(self._num_decisions + 2))
        self.DeclarePeriodicDiscreteUpdateEvent(config.period, 0.0, self._update)

    @property
    def sample_period(self) -> float:
        """The update period, s."""
        return self.config.period

    def _crank_angle(self, context) -> float:
        if self.crank_angle_input.HasValue(context):
            return float(self.crank_angle_input.Eval(context)[0])
        return self.model.crank_angle_initial + self.model.phase_rate * context.get_time()

    def _update(self, context, discrete_state):
        self._solve(context, discrete_state)

    def _tick_problem(self, context, phase0: float, horizon: float):
        """What this tick's program asks besides its initial state: (the reference, the anchor of the command
        cost, the command bounds), for the knots of a horizon `horizon` (s) from the crank angle `phase0`
        (rad). The paper's controller: the reference input's [roll, pitch] at every knot, L_nom, the strokes."""
        return self.reference_input.Eval(context)[:2], None, None  # (the altitude is not its to hold)

    def _air_velocity(self, context, phase0: float):
        """v_B the model is evaluated at over this tick's horizon (held), m/s: the measured air velocity, or
        None (the model's v_B0) if the input is unconnected."""
        return self.air_velocity_input.Eval(context) if self.air_velocity_input.HasValue(context) else None

    def _solve(self, context, discrete_state):
        """One tick: solves from the measured state and the warm start (:meth:`_tick_problem` sets the rest),
        records the solve, and returns (the solution or None, its command anchor, whether it succeeded)."""
        body = self.body_state_input.Eval(context)
        regulators = self.regulator_state_input.Eval(context)
        phase0 = self._crank_angle(context)
        air = self._air_velocity(context, phase0)
        y0 = np.concatenate([regulators, body[:2], body[3:6]])

        warm = context.get_discrete_state(self._warm_index).get_value()
        program = self.program
        solution = anchor = None
        if np.all(np.isfinite(y0)):
            try:
                with program._realtime():
                    guess = None
                    horizon = 0.5 * sum(self.config.horizon_bounds)
                    if warm[-1] > 0.5:
                        horizon = float(np.clip(warm[self._num_decisions - 1], *self.config.horizon_bounds))
                    reference, anchor, bounds = self._tick_problem(context, phase0, horizon)
                    if warm[-1] > 0.5:
                        guess = program.shifted_guess(warm[:self._num_decisions], self.config.period, y0, warm[-2],
                                                      air, bounds)
                    solution = program.solve(y0, phase0, reference, air, guess, anchor=anchor, command_bounds=bounds)
            except (RuntimeError, ValueError) as e:  # a solver that throws is a failure, not a crash
                _log.warning("collocation controller: solve raised at t = %.4f s: %s", context.get_time(), e)
        finite = solution is not None and bool(np.all(np.isfinite(solution.decision_vector)))
        ok = finite and solution.success
        if not ok:
            _log.warning("collocation controller: solve failed at t = %.4f s (status %s, defect %s); holding the "
                         "last command", context.get_time(), None if solution is None else solution.status,
                         None if solution is None else f"{solution.defect:.3g}")
        if finite and (ok or self.config.method == "sqp"):
            discrete_state.get_mutable_vector(self._warm_index).SetFromVector(
                np.concatenate([solution.decision_vector, [phase0, 1.0]]))
        values = {} if solution is None else {
            "wall_time": solution.wall_time, "iterations": solution.iterations, "status": solution.status,
            "cost": solution.cost, "horizon": solution.horizon, "defect": solution.defect,
            "converged": float(solution.converged)}
        self._record(context, discrete_state, solution.commands[0] if ok else None, ok, values)
        return solution, anchor, ok
