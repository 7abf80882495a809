"""Metrics and histories computed from a run's logs (SI units and radians; `*_deg` names are degrees)."""

import dataclasses

import numpy as np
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
    """The body's pose and velocity per logged sample, from the plant's logged state (columns); any mount."""
    plant = handles.aerobat.plant
    body = handles.aerobat.body
    context = plant.CreateDefaultContext()
    p_WB, rpy, v_WB, w_WB, w_WB_B = [], [], [], [], []
    for x in plant_state.T:
        plant.SetPositionsAndVelocities(context, x)
        X_WB = plant.EvalBodyPoseInWorld(context, body)
        V_WB = plant.EvalBodySpatialVelocityInWorld(context, body)
        p_WB.append(X_WB.translation())
        rpy.append(RollPitchYaw(X_WB.rotation()).vector())
        v_WB.append(V_WB.translational())
        w_WB.append(V_WB.rotational())
        w_WB_B.append(X_WB.rotation().inverse() @ V_WB.rotational())
    return BodyHistory(p_WB=np.array(p_WB), roll_pitch_yaw=np.unwrap(np.array(rpy), axis=0), v_WB=np.array(v_WB),
                       w_WB=np.array(w_WB), w_WB_B=np.array(w_WB_B))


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


def cycle_means(times: np.ndarray, values: np.ndarray, period: float) -> tuple[np.ndarray, np.ndarray]:
    """Means of `values` (rows) over each complete flap cycle [k·T, (k+1)·T); returns (cycle starts, means)."""
    cycles = int(np.floor(times[-1] / period + 1e-9))
    starts, means = [], []
    for k in range(cycles):
        in_cycle = (times >= k * period - 1e-9) & (times < (k + 1) * period - 1e-9)
        if np.any(in_cycle):
            starts.append(k * period)
            means.append(values[in_cycle].mean(axis=0))
    return np.array(starts), np.array(means)


def solve_times(statistics: np.ndarray) -> np.ndarray:
    """Wall time of each controller solve (s), one per solve, from the logged `solve_statistics` rows
    (the log samples faster than the controller; a solve is counted when the solve counter advances)."""
    from aerobat_drake.control import STATISTICS

    wall, solves = statistics[:, STATISTICS.index("wall_time")], statistics[:, STATISTICS.index("solves")]
    new = np.flatnonzero(np.diff(np.concatenate([[0.0], solves])) > 0)
    return wall[new]


def banking_turn_metrics(handles: AerobatDiagram, logs: dict, wall_time: float, clamps: int) -> dict:
    """The banking turn's metrics (angles in degrees), from the run's logs (VectorLogs by logger name).

    Any scenario works: without a controller (``control: false``, so no `reference` or `solve_statistics`
    log) the roll errors and every ``mpc`` entry are None (null in JSON), as are the roll errors of a run
    that ends before the tracking window 1.3–3.8 s and the statistics that need a complete flap cycle.
    """
    from aerobat_drake.control import STATISTICS

    scenario = handles.scenario
    plant_log = logs["plant_state"]
    t = plant_log.sample_times()
    body = body_history(handles, plant_log.data())
    roll, pitch, yaw = body.roll_pitch_yaw.T
    roll_error = np.zeros(0)
    if "reference" in logs:
        reference = logs["reference"].data().T
        tracking = (t >= 1.3 - 1e-9) & (t < 3.8 - 1e-9)
        roll_error = roll[tracking] - reference[tracking, 0]
    period = 1.0 / scenario.generator.frequency
    cycles = int(np.floor(t[-1] / period + 1e-9))
    amplitudes = [0.5 * np.ptp(pitch[(t >= k * period - 1e-9) & (t < (k + 1) * period - 1e-9)]) for k in range(cycles)]
    _, mean_velocity = cycle_means(t, body.v_WB[:, :2], period)
    heading = np.unwrap(np.arctan2(mean_velocity[:, 1], mean_velocity[:, 0])) if len(mean_velocity) else []
    mpc = dict.fromkeys(("solves", "failures", "solve_ms_p50", "solve_ms_p99", "solve_ms_max"))
    if "solve_statistics" in logs:
        statistics = logs["solve_statistics"].data().T
        times_ms = 1e3 * solve_times(statistics)
        last = statistics[-1]
        mpc = {
            "solves": int(last[STATISTICS.index("solves")]),
            "failures": int(last[STATISTICS.index("failures")]),
            "solve_ms_p50": float(np.percentile(times_ms, 50)) if times_ms.size else None,
            "solve_ms_p99": float(np.percentile(times_ms, 99)) if times_ms.size else None,
            "solve_ms_max": float(np.max(times_ms)) if times_ms.size else None,
        }
    return {
        "duration_s": float(t[-1]),
        "roll_rms_error_deg": float(np.degrees(np.sqrt(np.mean(roll_error**2)))) if roll_error.size else None,
        "roll_max_abs_error_deg": float(np.degrees(np.max(np.abs(roll_error)))) if roll_error.size else None,
        "pitch_mean_deg": float(np.degrees(np.mean(pitch))),
        "pitch_osc_amplitude_deg": float(np.degrees(np.mean(amplitudes))) if amplitudes else None,
        "yaw_change_deg": float(np.degrees(yaw[-1] - yaw[0])),
        "course_change_deg": float(np.degrees(heading[-1] - heading[0])) if len(heading) > 1 else None,
        "displacement_m": [float(v) for v in body.p_WB[-1] - body.p_WB[0]],
        "mpc": mpc,
        "regulator_clamps": int(clamps),
        "loop_closure_max_gap_m": max_loop_closure_gap(handles, plant_log.data()),
        "wall_s": float(wall_time),
        "realtime_factor": float(t[-1] / wall_time),
    }
