"""The collocation controller of the paper (Section IV) and its prediction model, one file per part:

- ``state.py``: the state Y and input Ω of the prediction model; the regulators' nominal lengths and strokes.
- ``moment_map.py``: the moment map M(φ, x): Fourier basis, length splines, wing interactions, ``MomentMap``
  and its least-squares fits.
- ``prediction.py``: the prediction model F(Y, Ω, φ) (``PredictionModel``), its batched evaluation with
  derivatives, and its JSON data file.
- ``prediction_system.py``: F as a Drake system (``PredictionSystem_``), for DirectCollocation.
- ``identification.py``: the identification of the moment map from the full model (plant + aerodynamics).
- ``controller_config.py``: ``ControllerConfig``, and z, the part of Y that the cost tracks.
- ``collocation.py``: knots, the Hermite interpolant, the Hermite–Simpson defects and their linearisation,
  ``CollocationSolution``, and what the two formulations share.
- ``nlp.py``: ``CollocationProgram``, the program as one nonlinear program.
- ``sqp.py``: ``CollocationSQP``, sequential quadratic programming (whitened QPs, a time budget).
- ``direct_collocation.py``: ``solve_direct_collocation``, the Drake DirectCollocation baseline.
- ``controller.py``: ``CollocationController``, the LeafSystem with its 200 Hz update.

The public names of the files are importable from here. Those of ``identification.py`` are loaded on first
use, so that the controller's runtime path does not import it.
"""

from aerobat_drake.control.collocation import (
    CollocationSolution,
    HermiteSimpsonLinearization,
    hermite_interpolate,
    hermite_simpson_defects,
    hermite_simpson_linearization,
    knot_times,
)
from aerobat_drake.control.controller import STATISTICS, CollocationController
from aerobat_drake.control.controller_config import NUM_TRACKED, TRACKED, ControllerConfig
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
