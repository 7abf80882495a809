"""Metrics and histories computed from a run's logs (SI units and radians; `*_deg` names are degrees)."""

import numpy as np

from aerobat_drake.diagram import AerobatDiagram
from aerobat_drake.model_file import SIDES


def wing_angle_history(handles: AerobatDiagram, plant_state: np.ndarray) -> np.ndarray:
    """[left shoulder, left elbow, right shoulder, right elbow] per logged sample (rows), rad.

    `plant_state` is the plant's logged state, one column per sample.
    """
    names = [f"{side}_{joint}" for side, _ in SIDES for joint in ("shoulder", "elbow")]
    return plant_state[handles.aerobat.position_indices(names)].T


def max_loop_closure_gap(handles: AerobatDiagram, plant_state: np.ndarray) -> float:
    """Largest distance between the two points of any loop closure over the logged samples, m."""
    plant = handles.aerobat.plant
    context = plant.CreateDefaultContext()
    n_q = plant.num_positions()
    worst = 0.0
    for x in plant_state.T:
        plant.SetPositions(context, x[:n_q])
        worst = max(worst, float(handles.aerobat.loop_closure_gaps(context).max()))
    return worst
