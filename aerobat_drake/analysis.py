"""Metrics and histories computed from a run's logs (SI units and radians; `*_deg` names are degrees)."""

import dataclasses

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RollPitchYaw

from aerobat_drake.diagram import AerobatDiagram
from aerobat_drake.model_file import SIDES


@dataclasses.dataclass
class BodyHistory:
    """The free body's logged motion; one row per sample."""

    p_WB: np.ndarray
    """(K, 3) position of the body origin (its centre of mass) in W, m."""
    roll_pitch_yaw: np.ndarray
    """(K, 3) Drake RollPitchYaw of R_WB, rad (positive pitch = nose down), unwrapped in time."""
    v_WB: np.ndarray
    """(K, 3) velocity of the body origin in W, m/s."""
    w_WB: np.ndarray
    """(K, 3) angular velocity of B in W, rad/s."""
    w_WB_B: np.ndarray
    """(K, 3) angular velocity of B expressed in B, rad/s."""


def body_history(handles: AerobatDiagram, plant_state: np.ndarray) -> BodyHistory:
    """The body's pose and velocity per logged sample, from the plant's logged state (columns)."""
    plant = handles.aerobat.plant
    body = handles.aerobat.body
    q0 = body.floating_positions_start()
    v0 = plant.num_positions() + body.floating_velocities_start_in_v()
    quaternions = plant_state[q0:q0 + 4].T
    rpy, w_B = [], []
    for quaternion, w_W in zip(quaternions, plant_state[v0:v0 + 3].T):
        rotation = RollPitchYaw(Quaternion(quaternion / np.linalg.norm(quaternion)))
        rpy.append(rotation.vector())
        w_B.append(rotation.ToRotationMatrix().matrix().T @ w_W)
    return BodyHistory(p_WB=plant_state[q0 + 4:q0 + 7].T, roll_pitch_yaw=np.unwrap(np.array(rpy), axis=0),
                       v_WB=plant_state[v0 + 3:v0 + 6].T, w_WB=plant_state[v0:v0 + 3].T, w_WB_B=np.array(w_B))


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
