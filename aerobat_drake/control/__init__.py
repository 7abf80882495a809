"""The controllers of the regulators, one file per part: the paper's collocation controller (Section IV)
with its prediction model, and the cycle MPC on the full model's flap-cycle map (flight.flap_cycle_model).

- ``ports.py``: the port contract every controller keeps (``RegulatorController``, ``check_controller_ports``)
  and the layout of the solve statistics (``STATISTICS``).
- ``choice.py``: a scenario's controller chosen by type (``ControllerChoice``: ``CycleMPC``, ``Collocation``
  or ``Cascade``) and ``make_controller``.
- ``state.py``: the state Y and input Ω of the prediction model; the regulators' nominal lengths and strokes.
- ``moment_map.py``: the moment map M(φ, x): Fourier basis, length splines, wing interactions, ``MomentMap``
  and its least-squares fits.
- ``prediction.py``: the prediction model F(Y, Ω, φ) (``PredictionModel``), its batched evaluation with
  derivatives, and its JSON data file.
- ``prediction_system.py``: F as a Drake system (``PredictionSystem_``), for DirectCollocation.
- ``identification.py``: the identification of the moment map from the full model (plant + aerodynamics).
- ``controller_config.py``: ``Collocation`` (the collocation controller's settings and model file), and z,
  the part of Y that the cost tracks.
- ``collocation.py``: knots, the Hermite interpolant, the Hermite–Simpson defects and their linearisation,
  ``CollocationSolution``, and what the two formulations share.
- ``nlp.py``: ``CollocationProgram``, the program as one nonlinear program.
- ``sqp.py``: ``CollocationSQP``, sequential quadratic programming (whitened QPs, a time budget).
- ``direct_collocation.py``: ``solve_direct_collocation``, the Drake DirectCollocation baseline.
- ``controller.py``: ``CollocationController``, the LeafSystem with its 200 Hz update.
- ``cycle_mpc.py``: ``CycleMPC`` (its settings and model file), ``CycleMPCProgram`` (one QP per flap cycle)
  and ``CycleMPCController``, the LeafSystem with one update per wing beat.
- ``cascade.py``: ``Cascade`` (its settings), ``OrbitTrackingCollocation`` (the collocation controller on
  deviations from the periodic flight, within bounds of the gait) and ``CascadeController``, the Diagram of
  the two loops: the cycle MPC's gait once per wing beat, the collocation controller's offsets at 200 Hz.

The public names of the files are importable from here. Those of ``identification.py`` are loaded on first
use, so that the controller's runtime path does not import it.
"""

from aerobat_drake.control.cascade import Cascade, CascadeController, OrbitTrackingCollocation
from aerobat_drake.control.choice import ControllerChoice, make_controller
from aerobat_drake.control.collocation import (
    CollocationSolution,
    HermiteSimpsonLinearization,
    hermite_interpolate,
    hermite_simpson_defects,
    hermite_simpson_linearization,
    knot_times,
)
from aerobat_drake.control.controller import CollocationController
from aerobat_drake.control.controller_config import NUM_TRACKED, TRACKED, Collocation
from aerobat_drake.control.cycle_mpc import CycleMPC, CycleMPCController, CycleMPCProgram
from aerobat_drake.control.direct_collocation import solve_direct_collocation
from aerobat_drake.control.moment_map import (
    INTERACTION_SCALE,
    NUM_INTERACTIONS,
    NUM_MOMENT_INPUTS,
    WING_MONOMIALS,
    LengthSplines,
    MomentMap,
    fit_moment_map,
    fit_moment_map_on_grid,
    fourier_bases,
    fourier_basis,
    interactions,
)
from aerobat_drake.control.nlp import CollocationProgram
from aerobat_drake.control.ports import (
    CONTROLLER_INPUTS,
    CONTROLLER_OUTPUTS,
    LOOP_STATISTICS,
    OPTIONAL_INPUTS,
    OPTIONAL_OUTPUTS,
    STATISTICS,
    RegulatorController,
    check_controller_ports,
)
from aerobat_drake.control.prediction import (
    DEFAULT_MODEL_FILE,
    FORMAT_VERSION,
    LengthAndPhaseTerms,
    ModelEvaluation,
    PredictionModel,
)
from aerobat_drake.control.prediction_system import PredictionSystem, PredictionSystem_
from aerobat_drake.control.sqp import CollocationSQP
from aerobat_drake.control.state import (
    LENGTHS,
    LENGTHS_MAX,
    LENGTHS_MIN,
    LENGTHS_NOMINAL,
    NUM_REGULATORS,
    NUM_STATES,
    OMEGA,
    PITCH,
    RATES,
    ROLL,
    STATE_NAMES,
)

_IDENTIFICATION = ("VALIDATION_POINT", "FullModelMoments", "IdentificationConfig", "identify", "interaction_limits",
                   "length_levels", "sample_points", "validation_error")


def __getattr__(name):
    if name in _IDENTIFICATION:
        from aerobat_drake.control import identification

        return getattr(identification, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
