"""The paper's collocation controller (Section IV) as a Drake LeafSystem with a 200 Hz discrete update.

Each tick the controller warm-starts from its previous solution shifted by one period and solves for
the measured state, crank angle φ0, air velocity and references. The output is Ω_1, the command at the
current knot, held until the next tick (L_nom before the first). **Failure policy:** if the solver does
not report success (infeasible, iteration or time limit, numerical trouble; SQP: any of its QPs) or
returns a non-finite command, the controller holds the last good command, counts the failure and logs
it; the simulation never stops because of the controller.

Solve times of the SQP, the NLP and the DirectCollocation baseline on one recorded closed-loop sequence:
aerobat_drake.benchmark.controller_solve_times.
"""

import logging

import numpy as np
from pydrake.systems.framework import LeafSystem

from aerobat_drake.control.controller_config import ControllerConfig
from aerobat_drake.control.nlp import CollocationProgram
from aerobat_drake.control.prediction import PredictionModel
from aerobat_drake.control.sqp import CollocationSQP
from aerobat_drake.control.state import NUM_REGULATORS, NUM_STATES

_log = logging.getLogger(__name__)

STATISTICS = ("wall_time", "iterations", "status", "cost", "solves", "failures", "horizon", "success", "defect",
              "converged")
"""Entries of the `solve_statistics` output: solve wall time (s); iterations (SQP: quadratic programs
solved; NLP: gradient evaluations of the defect constraint, Drake's solver details report no iteration
count); the (last) solver's status code (SNOPT `info`, IPOPT `status`); the cost J; cumulative solves;
cumulative failures; the optimal t_f (s); 1 if the last solve succeeded, else 0; the largest scaled defect
max_i |d_i|/s_i of its knots; 1 if it passed the optimality test, else 0."""


class CollocationController(LeafSystem):
    """The collocation controller: a periodic discrete update that solves the collocation program
    (:class:`CollocationSQP` by default, :class:`CollocationProgram` with `method: nlp`).

    Input ports:
        body_state (6): [roll, pitch, yaw] of R_WB (rad, Drake RollPitchYaw) and ω_B, the body's angular
            velocity expressed in B (rad/s).
        regulator_state (12): [L (6) m, L̇ (6) m/s] in the order [left L3b, L5a, L5b, right L3b, L5a, L5b].
        reference (2): [roll_ref, pitch_ref], rad.
        crank_angle (1), optional: θ1, rad; if unconnected, φ0 + 2πf t from the config and the model.
        air_velocity_B (3), optional: the body's velocity relative to the air in B, m/s; if unconnected,
            the model's identification value v_B0.

    Output ports (both from discrete state, so neither is direct-feedthrough):
        regulator_command (6): Ω, m.
        solve_statistics (10): see :data:`STATISTICS`.

    Discrete state groups: the command (6), the warm start 𝒴 with its crank angle [𝒴, φ0, valid] and the
    statistics. A Simulator can therefore be reset and a Context cloned.

    The warm start is the last solution (SQP: the last iterate, even one whose defects are not yet within
    tolerance, so that a cold start keeps converging over the next ticks; NLP: the last successful
    solution), shifted by one period.
    """

    def __init__(self, model: PredictionModel, config: ControllerConfig = ControllerConfig()):
        LeafSystem.__init__(self)
        config.validate("controller")
        self.model = model
        self.config = config
        self.program = (CollocationSQP if config.method == "sqp" else CollocationProgram)(model, config)
        n = config.knots
        self._num_decisions = (NUM_STATES + NUM_REGULATORS) * n + 1

        self.body_state_input = self.DeclareVectorInputPort("body_state", 6)
        self.regulator_state_input = self.DeclareVectorInputPort("regulator_state", 12)
        self.reference_input = self.DeclareVectorInputPort("reference", 2)
        self.crank_angle_input = self.DeclareVectorInputPort("crank_angle", 1)
        self.air_velocity_input = self.DeclareVectorInputPort("air_velocity_B", 3)

        self._command_index = self.DeclareDiscreteState(model.lengths_nominal)
        self._warm_index = self.DeclareDiscreteState(np.zeros(self._num_decisions + 2))
        self._stats_index = self.DeclareDiscreteState(np.zeros(len(STATISTICS)))
        self.command_output = self.DeclareStateOutputPort("regulator_command", self._command_index)
        self.statistics_output = self.DeclareStateOutputPort("solve_statistics", self._stats_index)
        self.DeclarePeriodicDiscreteUpdateEvent(config.period, 0.0, self._update)

    def _crank_angle(self, context) -> float:
        if self.crank_angle_input.HasValue(context):
            return float(self.crank_angle_input.Eval(context)[0])
        return self.model.crank_angle_initial + self.model.phase_rate * context.get_time()

    def _update(self, context, discrete_state):
        body = self.body_state_input.Eval(context)
        regulators = self.regulator_state_input.Eval(context)
        reference = self.reference_input.Eval(context)
        air = self.air_velocity_input.Eval(context) if self.air_velocity_input.HasValue(context) else None
        phase0 = self._crank_angle(context)
        y0 = np.concatenate([regulators, body[:2], body[3:6]])

        warm = context.get_discrete_state(self._warm_index).get_value()
        stats = context.get_discrete_state(self._stats_index).get_value().copy()
        program = self.program
        solution = None
        if np.all(np.isfinite(y0)):
            try:
                with program._realtime():
                    guess = None
                    if warm[-1] > 0.5:
                        guess = program.shifted_guess(warm[:self._num_decisions], self.config.period, y0, warm[-2],
                                                      air)
                    solution = program.solve(y0, phase0, reference, air, guess)
            except (RuntimeError, ValueError) as e:  # a solver that throws is a failure, not a crash
                _log.warning("collocation controller: solve raised at t = %.4f s: %s", context.get_time(), e)
        finite = solution is not None and bool(np.all(np.isfinite(solution.decision_vector)))
        ok = finite and solution.success
        stats[STATISTICS.index("solves")] += 1
        if ok:
            discrete_state.get_mutable_vector(self._command_index).SetFromVector(solution.commands[0])
        else:
            stats[STATISTICS.index("failures")] += 1
            _log.warning("collocation controller: solve failed at t = %.4f s (status %s, defect %s); holding the "
                         "last command", context.get_time(), None if solution is None else solution.status,
                         None if solution is None else f"{solution.defect:.3g}")
        if finite and (ok or self.config.method == "sqp"):
            discrete_state.get_mutable_vector(self._warm_index).SetFromVector(
                np.concatenate([solution.decision_vector, [phase0, 1.0]]))
        if solution is not None:
            for name, value in (("wall_time", solution.wall_time), ("iterations", solution.iterations),
                                ("status", solution.status), ("cost", solution.cost), ("horizon", solution.horizon),
                                ("defect", solution.defect), ("converged", float(solution.converged))):
                stats[STATISTICS.index(name)] = value
        stats[STATISTICS.index("success")] = 1.0 if ok else 0.0
        discrete_state.get_mutable_vector(self._stats_index).SetFromVector(stats)
