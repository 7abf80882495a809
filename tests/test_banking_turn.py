"""The banking turn end to end: a short closed loop in the suite, the paper's full 5 s run marked slow."""

import numpy as np
import pytest

from aerobat_drake.analysis import banking_turn_metrics, body_history
from aerobat_drake.control import STATISTICS
from aerobat_drake.diagram import build_diagram, simulate
from aerobat_drake.scenario import Scenario, load_scenario


def run(duration):
    scenario = Scenario(duration=duration)
    handles = build_diagram(scenario)
    result = simulate(handles)
    context = result.simulator.get_context()
    logs = {name: logger.FindLog(context) for name, logger in handles.loggers.items()}
    clamps = handles.regulators.get_clamp_count_output_port().Eval(handles.regulators.GetMyContextFromRoot(context))[0]
    return handles, logs, banking_turn_metrics(handles, logs, result.wall_time, clamps)


@pytest.fixture(scope="module")
def short_run():
    return run(0.3)


def test_controller_runs_at_200_hz_and_acts(short_run):
    handles, logs, metrics = short_run
    statistics = logs["solve_statistics"].data()
    solves = statistics[STATISTICS.index("solves"), -1]
    # Updates at t = 0, 5 ms, ..., 295 ms (and 300 ms if the last event lands inside the run).
    assert solves in (60, 61)
    assert metrics["mpc"]["failures"] <= 0.01 * solves
    commands = logs["regulator_command"].data().T
    initial = np.asarray(handles.scenario.initial.regulator_lengths)
    assert np.max(np.abs(commands - initial)) > 1e-4  # the controller moves the regulators (0.1 mm)
    regulators = logs["regulator_state"].data().T[:, :6]
    lower, upper = handles.scenario.regulators.stroke_limits()
    assert np.all(regulators >= lower - 1e-9) and np.all(regulators <= upper + 1e-9)


def test_short_closed_loop_stays_assembled_and_finite(short_run):
    handles, logs, metrics = short_run
    assert metrics["loop_closure_max_gap_m"] < 1e-4
    assert np.all(np.isfinite(logs["plant_state"].data()))
    body = body_history(handles, logs["plant_state"].data())
    assert np.all(np.abs(body.w_WB) < 200.0)  # rad/s: no blow-up


@pytest.mark.slow
def test_full_banking_turn_runs_with_a_working_controller():
    handles, logs, metrics = run(load_scenario().duration)
    assert metrics["duration_s"] == pytest.approx(5.0, abs=2e-3)
    assert metrics["mpc"]["failures"] < 0.01 * metrics["mpc"]["solves"]
    assert metrics["loop_closure_max_gap_m"] < 1e-4
    pytest.full_run_metrics = metrics


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason=(
    "physics: the modelled Aerobat cannot fly level — the trim routine's best point has lift 25 % short of "
    "the weight and a nose-down pitch moment of 0.42·W·c_ref (15 mN·m) that the regulators cannot cancel; "
    "see README 'Does it fly?'"))
def test_full_banking_turn_meets_the_papers_flight():
    metrics = getattr(pytest, "full_run_metrics", None) or run(load_scenario().duration)[2]
    assert metrics["roll_rms_error_deg"] <= 3 and metrics["roll_max_abs_error_deg"] <= 8
    assert abs(metrics["pitch_mean_deg"] - (-10.0)) <= 3
    # A positive roll (Drake RollPitchYaw about the forward axis) lowers the right wing: the bank side is
    # the right, a turn toward it is clockwise seen from above, i.e. a negative change of course and yaw.
    assert -metrics["course_change_deg"] >= 45 and metrics["yaw_change_deg"] < 0
    assert -0.5 <= metrics["displacement_m"][2] <= 2.5


@pytest.fixture(scope="module")
def roll_stand_run():
    from pathlib import Path

    scenario = load_scenario(Path(__file__).resolve().parents[1] / "scenarios" / "roll_gimbal.yaml")
    scenario.duration = 2.0
    handles = build_diagram(scenario)
    result = simulate(handles)
    context = result.simulator.get_context()
    logs = {name: logger.FindLog(context) for name, logger in handles.loggers.items()}
    return handles, logs, banking_turn_metrics(handles, logs, result.wall_time, 0)


def test_roll_stand_tracks_the_bank_with_an_asymmetric_gait(roll_stand_run):
    """On the roll test stand (pitch held, 2 m/s stream) the controller tracks the 15° roll step within the
    paper's accuracy, with a symmetric gait before the bank and an asymmetric one during it."""
    handles, logs, metrics = roll_stand_run
    assert metrics["roll_rms_error_deg"] <= 3.0
    assert metrics["roll_max_abs_error_deg"] <= 8.0
    assert metrics["mpc"]["failures"] == 0
    t = logs["regulator_state"].sample_times()
    lengths = logs["regulator_state"].data().T[:, :6]
    before, during = t < 1.0, (t >= 1.3) & (t < 2.0)
    np.testing.assert_allclose(lengths[before, :3], lengths[before, 3:], atol=1e-6)
    assert np.max(np.abs(lengths[during, :3] - lengths[during, 3:])) > 0.5e-3


def test_roll_stand_holds_everything_but_roll(roll_stand_run):
    handles, logs, _ = roll_stand_run
    body = body_history(handles, logs["plant_state"].data())
    np.testing.assert_allclose(body.p_WB, 0.0, atol=1e-12)
    np.testing.assert_allclose(body.roll_pitch_yaw[:, 1], handles.scenario.plant.gimbal_pitch, atol=1e-9)
    np.testing.assert_allclose(body.roll_pitch_yaw[:, 2], 0.0, atol=1e-9)
    assert np.ptp(body.roll_pitch_yaw[:, 0]) > np.radians(10)
