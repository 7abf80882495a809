"""The collocation controller's prediction model (paper Section IV), one file per part:

- ``state.py``: the state Y and input Ω of the prediction model; the regulators' nominal lengths and strokes.
- ``moment_map.py``: the moment map M(φ, x): Fourier basis, length splines, wing interactions, ``MomentMap``
  and its least-squares fits.
- ``prediction.py``: the prediction model F(Y, Ω, φ) (``PredictionModel``), its batched evaluation with
  derivatives, and its JSON data file.
- ``prediction_system.py``: F as a Drake system (``PredictionSystem_``), for DirectCollocation.
- ``identification.py``: the identification of the moment map from the full model (plant + aerodynamics).

The public names of the files are importable from here. Those of ``identification.py`` are loaded on first
use, so that the controller's runtime path does not import it.
"""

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
from aerobat_drake.control.prediction import (
    DEFAULT_MODEL_FILE,
    FORMAT_VERSION,
    LengthAndPhaseTerms,
    ModelEvaluation,
    PredictionModel,
)
from aerobat_drake.control.prediction_system import PredictionSystem, PredictionSystem_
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
