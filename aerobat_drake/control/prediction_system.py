"""The prediction model F (:mod:`aerobat_drake.control.prediction`) as a Drake system for DirectCollocation:
the autonomous form, which carries the crank phase φ as an 18th state with φ̇ = 2πf.
"""

from __future__ import annotations

import numpy as np
from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, ExtractValue, InitializeAutoDiff
from pydrake.systems.framework import LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from aerobat_drake.control.prediction import PredictionModel
from aerobat_drake.control.state import NUM_REGULATORS, NUM_STATES


@TemplateSystem.define("PredictionSystem_")
def PredictionSystem_(T):
    """The prediction model as an autonomous continuous system (double and AutoDiffXd; the AutoDiffXd
    derivatives carry the analytic Jacobians of :meth:`PredictionModel.derivatives_and_jacobians`).

    State (18): [Y (17), φ (crank angle, rad)] with φ̇ = 2πf. Input port `regulator_command`: Ω (6), m.
    Output port `state`: the state (18). The air-relative velocity v_B is fixed at construction (m/s, B).
    """

    class Impl(LeafSystem_[T]):
        def _construct(self, model: PredictionModel, air_velocity_B=None, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.model = model
            self.air_velocity_B = (model.air_velocity_nominal if air_velocity_B is None
                                   else np.asarray(air_velocity_B, dtype=float))
            self.DeclareContinuousState(NUM_STATES + 1)
            self.command_input = self.DeclareVectorInputPort("regulator_command", NUM_REGULATORS)
            self.state_output = self.DeclareVectorOutputPort(
                "state", NUM_STATES + 1, self._copy_state, prerequisites_of_calc={self.all_state_ticket()})

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.model, other.air_velocity_B, converter=converter)

        def DoCalcTimeDerivatives(self, context, derivatives):
            x = context.get_continuous_state_vector().CopyToVector()
            command = self.command_input.Eval(context)
            if T == AutoDiffXd:
                f = self._autodiff_derivatives(x, command)
            else:
                f = self.model.derivatives_generic(x[:NUM_STATES], command, x[NUM_STATES], self.air_velocity_B)
            derivatives.get_mutable_vector().SetFromVector(np.concatenate([f, [self.model.phase_rate]]))

        def _autodiff_derivatives(self, x, command):
            """F with its gradient from the analytic Jacobians (chain rule through x's and Ω's derivatives)."""
            xv, uv = ExtractValue(x).ravel(), ExtractValue(command).ravel()
            gx, gu = ExtractGradient(x), ExtractGradient(command)
            f, fy, fu, fphi = self.model.derivatives_and_jacobians(xv[None, :NUM_STATES], uv[None], [xv[NUM_STATES]],
                                                                   self.air_velocity_B)
            gradient = np.column_stack([fy[0], fphi[0]]) @ gx if gx.size else np.zeros((NUM_STATES, 0))
            if gu.size:
                gradient = gradient + fu @ gu if gradient.size else fu @ gu
            return InitializeAutoDiff(f[0], gradient).ravel()

        def _copy_state(self, context, output):
            output.SetFromVector(context.get_continuous_state_vector().CopyToVector())

    return Impl


PredictionSystem = PredictionSystem_[None]
"""The prediction model as a double-valued system (see :func:`PredictionSystem_`)."""
