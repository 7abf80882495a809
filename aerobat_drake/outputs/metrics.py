"""Metrics and histories computed from a run's logs (SI units and radians; `*_deg` names are degrees), and
the paper's flight criteria on those metrics."""

import dataclasses
import typing

import numpy as np

from aerobat_drake.control.ports import LOOP_STATISTICS
from aerobat_drake.robot.plant import BodyHistory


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


def motor_power(logs: dict) -> tuple[np.ndarray, np.ndarray]:
    """(times, power) of the crank motor from its work log (generator.MotorWork): the mean power Σ τ θ̇ over
    both cranks over each log interval (W), at the intervals' ends."""
    work = logs["motor_work"]
    t = work.sample_times()
    return t[1:], np.diff(work.data()[0]) / np.diff(t)


def solve_times(statistics: np.ndarray) -> np.ndarray:
    """Wall time of each controller solve (s), one per solve, from the logged `solve_statistics` rows
    (the log samples faster than the controller; a solve is counted when the solve counter advances)."""
    from aerobat_drake.control import STATISTICS

    wall, solves = statistics[:, STATISTICS.index("wall_time")], statistics[:, STATISTICS.index("solves")]
    new = np.flatnonzero(np.diff(np.concatenate([[0.0], solves])) > 0)
    return wall[new]


def solve_summary(statistics: np.ndarray) -> dict:
    """A controller's solves, failures and solve times (ms: p50, p99, max; None without a solve) from its
    logged `solve_statistics` rows."""
    from aerobat_drake.control import STATISTICS

    times_ms = 1e3 * solve_times(statistics)
    last = statistics[-1]
    return {
        "solves": int(last[STATISTICS.index("solves")]),
        "failures": int(last[STATISTICS.index("failures")]),
        "solve_ms_p50": float(np.percentile(times_ms, 50)) if times_ms.size else None,
        "solve_ms_p99": float(np.percentile(times_ms, 99)) if times_ms.size else None,
        "solve_ms_max": float(np.max(times_ms)) if times_ms.size else None,
    }


def banking_turn_metrics(handles, logs: dict, wall_time: float, clamps: int) -> dict:
    """The banking turn's metrics (angles in degrees), from the run's logs (VectorLogs by logger name) and the
    run's `diagram.AerobatDiagram` handles.

    Any scenario works: without a controller (``control: false``, so no `reference` or `solve_statistics`
    log) the roll errors and every ``mpc`` entry are None (null in JSON), as are the roll errors of a run
    that ends before the tracking window ROLL_WINDOW_S and the statistics that need a complete flap cycle.
    `altitude_rms_error_m` is against the reference's altitude from ALTITUDE_SETTLING_S on (only a
    throttled controller holds it; the others' flights report it all the same). With a path, also its
    `path_metrics` under "path". With a controller of two loops (the cascade) `controllers` holds each
    loop's `solve_summary` apart, by the loop's name (control/ports.py LOOP_STATISTICS); `mpc` is the
    controller's own `solve_statistics` (the cascade's: its inner loop's).
    """
    scenario = handles.scenario
    plant_log = logs["plant_state"]
    t = plant_log.sample_times()
    body = handles.aerobat.body_history(plant_log.data())
    roll, pitch, yaw = body.roll_pitch_yaw.T
    roll_error = altitude_error = np.zeros(0)
    if "reference" in logs:
        reference = logs["reference"].data().T
        tracking = (t >= ROLL_WINDOW_S[0] - 1e-9) & (t < ROLL_WINDOW_S[1] - 1e-9)
        roll_error = roll[tracking] - reference[tracking, 0]
        settled = t >= ALTITUDE_SETTLING_S - 1e-9
        altitude_error = body.p_WB[settled, 2] - reference[settled, 2]
    period = 1.0 / scenario.generator.frequency
    cycles = int(np.floor(t[-1] / period + 1e-9))
    amplitudes = [0.5 * np.ptp(pitch[(t >= k * period - 1e-9) & (t < (k + 1) * period - 1e-9)]) for k in range(cycles)]
    _, mean_velocity = cycle_means(t, body.v_WB[:, :2], period)
    heading = np.unwrap(np.arctan2(mean_velocity[:, 1], mean_velocity[:, 0])) if len(mean_velocity) else []
    mpc = (solve_summary(logs["solve_statistics"].data().T) if "solve_statistics" in logs
           else dict.fromkeys(("solves", "failures", "solve_ms_p50", "solve_ms_p99", "solve_ms_max")))
    loops = {loop: solve_summary(logs[name].data().T) for loop, name in LOOP_STATISTICS.items() if name in logs}
    frequency = logs["flap_frequency"].data()[0] if "flap_frequency" in logs else np.zeros(0)
    power = motor_power(logs)[1] if "motor_work" in logs else np.zeros(0)
    metrics = {
        "duration_s": float(t[-1]),
        "roll_rms_error_deg": float(np.degrees(np.sqrt(np.mean(roll_error**2)))) if roll_error.size else None,
        "roll_max_abs_error_deg": float(np.degrees(np.max(np.abs(roll_error)))) if roll_error.size else None,
        "altitude_rms_error_m": float(np.sqrt(np.mean(altitude_error**2))) if altitude_error.size else None,
        "max_abs_roll_deg": float(np.degrees(np.max(np.abs(roll)))),
        "max_abs_pitch_deg": float(np.degrees(np.max(np.abs(pitch)))),
        "pitch_mean_deg": float(np.degrees(np.mean(pitch))),
        "pitch_osc_amplitude_deg": float(np.degrees(np.mean(amplitudes))) if amplitudes else None,
        "yaw_change_deg": float(np.degrees(yaw[-1] - yaw[0])),
        "course_change_deg": float(np.degrees(heading[-1] - heading[0])) if len(heading) > 1 else None,
        "displacement_m": [float(v) for v in body.p_WB[-1] - body.p_WB[0]],
        "mpc": mpc,
        **({"controllers": loops} if loops else {}),
        "flap_frequency_hz": ({"min": float(frequency.min()), "mean": float(frequency.mean()),
                               "max": float(frequency.max())} if frequency.size else None),
        "motor_power_w": ({"mean": float((logs["motor_work"].data()[0, -1] - logs["motor_work"].data()[0, 0])
                                         / (t[-1] - t[0])), "max": float(power.max())} if power.size else None),
        "regulator_clamps": int(clamps),
        "loop_closure_max_gap_m": handles.aerobat.max_loop_closure_gap(plant_log.data()),
        "wall_s": float(wall_time),
        "realtime_factor": float(t[-1] / wall_time),
        **({"estimation": estimation_metrics(logs, period)} if "estimator_estimate" in logs else {}),
    }
    if scenario.path is not None:
        metrics["path"] = path_metrics(handles, logs, body)
    return metrics


CAPTURE_DISTANCE_M = 0.1
"""A path is captured at the first sample at which the body lies within this of it, m (`path_metrics`)."""


def path_metrics(handles, logs: dict, body: BodyHistory) -> dict:
    """How the flight followed its scenario's path (the body's centre of mass at every logged sample):

    - `captured`, `capture_time_s`: the first sample within CAPTURE_DISTANCE_M of the path (t = 0 for a
      start on it);
    - `path_completed`, `completion_time_s`: whether the closest point, followed along the path from the
      start (`PathGeometry.track`), reached the path's end, and when (the time to fly it);
    - from capture to completion (or to the flight's end): `cross_track_rms_m`, `cross_track_max_m` (the
      horizontal distance to the path's closest point, signed positive left of it) and
      `altitude_rms_error_m` (z against the path's altitude at the closest point);
    - `roll_command_rms_error_deg` (the roll against the guidance's command) and `bank_limit_share` (the
      share of the time the command is at the bank limit) over the same samples; `length_m`, the path's
      length; `progress_m`, how far along it the flight got; `controller_failure_share` (failures / solves).
    Entries of a path never captured are None.
    """
    from aerobat_drake.control import STATISTICS

    scenario = handles.scenario
    geometry = scenario.path.geometry()
    t = logs["plant_state"].sample_times()
    s, e = geometry.track(body.p_WB)
    near = np.flatnonzero(np.abs(e) <= CAPTURE_DISTANCE_M)
    done = np.flatnonzero(s >= geometry.length - 1e-9)
    metrics = {"length_m": float(geometry.length), "progress_m": float(s.max()), "captured": bool(near.size),
               "capture_time_s": float(t[near[0]]) if near.size else None, "path_completed": bool(done.size),
               "completion_time_s": float(t[done[0]]) if done.size else None}
    statistics = logs["solve_statistics"].data()[:, -1]
    solves = statistics[STATISTICS.index("solves")]
    metrics["controller_failure_share"] = float(statistics[STATISTICS.index("failures")] / solves) if solves else None
    keys = ("cross_track_rms_m", "cross_track_max_m", "altitude_rms_error_m", "roll_command_rms_error_deg",
            "bank_limit_share")
    if not near.size:
        return {**metrics, **dict.fromkeys(keys)}
    window = slice(near[0], done[0] + 1 if done.size else len(t))
    altitude_error = body.p_WB[window, 2] - geometry.altitude(s[window])
    roll_command = logs["reference"].data()[0, window]
    roll_error = body.roll_pitch_yaw[window, 0] - roll_command
    limit = scenario.path.guidance.bank_limit
    return {**metrics,
            "cross_track_rms_m": float(np.sqrt(np.mean(e[window]**2))),
            "cross_track_max_m": float(np.max(np.abs(e[window]))),
            "altitude_rms_error_m": float(np.sqrt(np.mean(altitude_error**2))),
            "roll_command_rms_error_deg": float(np.degrees(np.sqrt(np.mean(roll_error**2)))),
            "bank_limit_share": float(np.mean(np.abs(roll_command) >= limit * (1 - 1e-9)))}


def estimation_metrics(logs: dict, period: float) -> dict:
    """The estimator's errors against the truth logged beside it (a flight on sensors: imu.ESTIMATION_SIGNALS),
    degrees and m/s. The inertial filter's: each logged estimate against the truth at the time it estimates
    (its `time` entry: the samples' chain makes it 2 ms old), over every estimate; attitude = roll and pitch
    together (the yaw, which has no reference, apart). With the cycle filter, ``cycle_start``: its posterior at
    each cycle start kT > 0 in the logs against the truth then (what the cycle MPC reads)."""
    from aerobat_drake.sensing.estimator import ESTIMATE_NAMES, heading_rotation

    estimate = logs["estimator_estimate"].data()
    truth, truth_v = logs["true_body_state"], logs["true_air_velocity_B"]
    t_truth = truth.sample_times()
    stamp = estimate[ESTIMATE_NAMES.index("time")]
    known = stamp >= 0
    true_at = np.array([np.interp(stamp[known], t_truth, row) for row in np.vstack([truth.data(), truth_v.data()])])
    error = estimate[:9, known] - true_at
    error[:3] = (error[:3] + np.pi) % (2 * np.pi) - np.pi

    def rms(rows) -> float:
        return float(np.sqrt(np.mean(np.sum(rows**2, axis=0))))

    metrics = {"attitude_rms_error_deg": float(np.degrees(rms(error[:2]))),
               "roll_rms_error_deg": float(np.degrees(rms(error[:1]))),
               "pitch_rms_error_deg": float(np.degrees(rms(error[1:2]))),
               "yaw_rms_error_deg": float(np.degrees(rms(error[2:3]))),
               "rate_rms_error_deg_s": float(np.degrees(rms(error[3:6]))),
               "air_velocity_rms_error_m_s": rms(error[6:9])}
    if "cycle_state_estimate" in logs:
        log = logs["cycle_state_estimate"]
        times = log.sample_times()
        starts = np.flatnonzero((np.abs(times - period * np.round(times / period)) < 1e-9) & (times > 0))
        errors = []
        for i in starts:
            rpy = truth.data()[:3, i]
            true_state = np.concatenate([rpy[:2], truth.data()[3:6, i], heading_rotation(rpy[0], rpy[1]) @ truth_v.data()[:, i]])
            errors.append(log.data()[:, i] - true_state)
        errors = np.array(errors).T
        metrics["cycle_start"] = {"cycles": len(starts),
                                  "attitude_rms_error_deg": float(np.degrees(rms(errors[:2]))),
                                  "roll_rms_error_deg": float(np.degrees(rms(errors[:1]))),
                                  "pitch_rms_error_deg": float(np.degrees(rms(errors[1:2]))),
                                  "rate_rms_error_deg_s": float(np.degrees(rms(errors[2:5]))),
                                  "velocity_rms_error_m_s": rms(errors[5:8])}
    return metrics


def run_metrics(handles, result) -> tuple[dict, dict]:
    """(logs, metrics) of a finished run (`diagram.AerobatDiagram` handles, `diagram.RunResult`): its VectorLogs
    by logger name and its `banking_turn_metrics`."""
    context = result.simulator.get_context()
    logs = {name: logger.FindLog(context) for name, logger in handles.loggers.items()}
    clamps = handles.regulators.get_clamp_count_output_port().Eval(handles.regulators.GetMyContextFromRoot(context))[0]
    return logs, banking_turn_metrics(handles, logs, result.wall_time, clamps)


@dataclasses.dataclass(frozen=True)
class Criterion:
    """One of the paper's flight criteria on a run's metrics (banking_turn_metrics)."""

    description: str
    """What it asks, with its threshold."""
    test: typing.Callable[[dict], bool]
    """Whether the metrics meet it (a metric that is None, e.g. a roll error of a run without controller,
    does not)."""


def _known(*values) -> bool:
    return all(v is not None for v in values)


ALTITUDE_SETTLING_S = 1.0
"""The altitude error is measured from this time on, s (`altitude_rms_error_m`)."""
ROLL_WINDOW_S = (1.3, 3.8)
"""The window of the roll criteria, s: from 0.3 s after the bank's step to the roll back."""
TUMBLE_LIMIT_DEG = 60.0
"""|roll| or |pitch| beyond this is a tumble, deg."""
ROLL_RMS_ERROR_LIMIT_DEG = 3.0
ROLL_MAX_ERROR_LIMIT_DEG = 8.0

FLIGHT_CRITERIA = {
    "no_tumble": Criterion(
        f"no tumble: |roll| and |pitch| < {TUMBLE_LIMIT_DEG:g}° throughout",
        lambda m: max(m["max_abs_roll_deg"], m["max_abs_pitch_deg"]) < TUMBLE_LIMIT_DEG),
    "roll_rms_error": Criterion(
        f"roll RMS error ≤ {ROLL_RMS_ERROR_LIMIT_DEG:g}° over {ROLL_WINDOW_S[0]:g}–{ROLL_WINDOW_S[1]:g} s",
        lambda m: _known(m["roll_rms_error_deg"]) and m["roll_rms_error_deg"] <= ROLL_RMS_ERROR_LIMIT_DEG),
    "roll_max_error": Criterion(
        f"roll error ≤ {ROLL_MAX_ERROR_LIMIT_DEG:g}° throughout {ROLL_WINDOW_S[0]:g}–{ROLL_WINDOW_S[1]:g} s",
        lambda m: _known(m["roll_max_abs_error_deg"]) and m["roll_max_abs_error_deg"] <= ROLL_MAX_ERROR_LIMIT_DEG),
    # A positive roll (Drake RollPitchYaw about the forward axis) lowers the right wing: the bank side is the
    # right, a turn toward it is clockwise seen from above, i.e. a negative change of course and yaw.
    "turn_towards_bank": Criterion(
        "course change ≥ 45° towards the bank (negative course and yaw change)",
        lambda m: _known(m["course_change_deg"]) and -m["course_change_deg"] >= 45 and m["yaw_change_deg"] < 0),
    "controller_failures": Criterion(
        "controller failures < 1 % of solves",
        lambda m: _known(m["mpc"]["failures"]) and m["mpc"]["failures"] < 0.01 * m["mpc"]["solves"]),
    "loop_closure": Criterion(
        "loop-closure gap < 1e-4 m", lambda m: m["loop_closure_max_gap_m"] < 1e-4),
    "pitch_mean": Criterion(
        "mean pitch within ±3° of the paper's −10° (10° nose up)",
        lambda m: abs(m["pitch_mean_deg"] - (-10.0)) <= 3),
    "pitch_swing": Criterion(
        "per-cycle pitch swing 4–12°",
        lambda m: _known(m["pitch_osc_amplitude_deg"]) and 4 <= m["pitch_osc_amplitude_deg"] <= 12),
    "altitude_change": Criterion(
        "altitude change −0.5…+2.5 m over the flight", lambda m: -0.5 <= m["displacement_m"][2] <= 2.5),
}
"""The paper's flight criteria of the banking turn (docs/results.md), by name."""

ROLL_CRITERIA = ("no_tumble", "roll_rms_error", "roll_max_error")
"""The criteria of the bank itself: no tumble, the roll tracked within the paper's accuracy."""


def flight_criteria(metrics: dict) -> dict[str, bool]:
    """Whether `metrics` (banking_turn_metrics) meet each of FLIGHT_CRITERIA, by name."""
    return {name: bool(criterion.test(metrics)) for name, criterion in FLIGHT_CRITERIA.items()}


def meets_roll_criteria(metrics: dict) -> bool:
    """Whether `metrics` meet every one of ROLL_CRITERIA: no tumble, roll RMS error ≤ 3° and max ≤ 8° over
    1.3–3.8 s."""
    criteria = flight_criteria(metrics)
    return all(criteria[name] for name in ROLL_CRITERIA)
