"""The banking turn end to end: the trimmed start, short closed loops of both controllers in the suite, the
roll test stand, and the paper's full 5 s flight marked slow with its criteria."""

import inspect
import json
import math
from pathlib import Path

import numpy as np
import pytest

from aerobat_drake.control import STATISTICS
from aerobat_drake.diagram import build_diagram, simulate
from aerobat_drake.flight.flap_cycle import _SCALES, LONGITUDINAL, FlapCycleMap, periodic_orbit
from aerobat_drake.flight.trim_file import TRIM_FILE
from aerobat_drake.outputs.metrics import FLIGHT_CRITERIA, flight_criteria, run_metrics
from aerobat_drake.scenario import Scenario, load_scenario

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"

NEWTON_TOLERANCE = inspect.signature(periodic_orbit).parameters["tolerance"].default * _SCALES[:4]
"""The stopping rule of the Newton search that found the committed free flight (flap_cycle.periodic_orbit:
|P(x) − x| within 1e-2 of the typical sizes): 1e-4 rad, 1e-3 rad/s, 1e-4 m/s, 1e-4 m/s for [pitch, ωy, vx,
vz]."""


MET_CRITERIA = ("no_tumble", "roll_rms_error", "roll_max_error", "turn_towards_bank", "controller_failures",
                "loop_closure", "altitude_change")
"""The paper's criteria (analysis.FLIGHT_CRITERIA) that the free flight meets (the altitude with the
throttle)."""
MISSED_CRITERIA = ("pitch_mean", "pitch_swing")
"""Those it misses (docs/does_it_fly.md)."""


def run(scenario):
    handles = build_diagram(scenario)
    logs, metrics = run_metrics(handles, simulate(handles))
    return handles, logs, metrics


def assert_meets(metrics, names):
    criteria = flight_criteria(metrics)
    assert all(criteria[name] for name in names), {FLIGHT_CRITERIA[name].description: criteria[name] for name in names}


def test_the_trimmed_start_is_a_periodic_flight_of_the_full_model():
    """One wing beat of the whole cascade (regulators held) from the default initial state returns to it,
    at the committed flight's mean pitch and climb rate: the trim file is a periodic flight of the model."""
    flight = json.loads(TRIM_FILE.read_text())["free_flight"]
    # It was one when aerobat-trim wrote it: its Newton search stopped within its stopping rule.
    assert np.all(np.abs(flight["periodicity_residuals"]) <= NEWTON_TOLERANCE)
    scenario = Scenario(control=False)
    cycle_map = FlapCycleMap(build_diagram(scenario))
    x = np.asarray(flight["state"])
    cycle = cycle_map.run(x, np.tile(flight["regulator_lengths"], 2), flight["wagner_states"])
    rows = list(LONGITUDINAL)
    # And it still is, to twice that stopping rule: the rule itself, and as much again for the map's change
    # since the file was written (Σ_Aero's lag states are now stepped with the plant, by RK4 per step):
    # measured, the residuals moved by up to 16 % of the rule, vz to 1.06 of it. Round-off moves them by
    # about 1e-9 of the rule (measured across BLAS kernels).
    residuals = cycle.state[rows] - x[rows]  # rad, rad/s, m/s, m/s
    assert np.all(np.abs(residuals) <= 2 * NEWTON_TOLERANCE), residuals
    # The file's description of that flight (measured: within 1e-5 rad and 1e-5 m/s; the file's mean pitch
    # is over 50 samples, this one over 100).
    assert cycle.mean_roll_pitch[1] == pytest.approx(flight["mean_pitch"], abs=math.radians(0.2))
    np.testing.assert_allclose(cycle.mean_velocity_W, flight["mean_velocity"], atol=5e-3)


@pytest.fixture(scope="module")
def short_run():
    return run(Scenario(duration=0.35))


def test_cycle_controller_acts_once_per_wing_beat_inside_the_strokes(short_run):
    """One solve per turn of the crank begun (the update is keyed to its phase, the frequency being the
    throttle), and the commands — lengths and frequency — held between solves."""
    handles, logs, metrics = short_run
    statistics = logs["solve_statistics"].data()
    crank = logs["plant_state"].data()[handles.aerobat.position_indices(["left_crank_joint"])[0]]
    turns = np.floor((crank - handles.scenario.generator.initial_crank_angle) / (2 * np.pi) + 1e-3)
    assert statistics[STATISTICS.index("solves"), -1] == turns[-1] + 1
    assert metrics["mpc"]["failures"] == 0
    solved = np.diff(statistics[STATISTICS.index("solves")]) > 0
    commands = logs["regulator_command"].data()
    # (a command changes at most at a solve; the log samples the command after the solve of its step)
    assert not np.any(np.abs(np.diff(commands, axis=1)).max(axis=0)[~solved] > 0)
    regulators = logs["regulator_state"].data().T[:, :6]
    lower, upper = handles.scenario.regulators.stroke_limits()
    # The servos clamp their commands to the strokes and are critically damped (no overshoot): round-off.
    assert np.all(regulators >= lower - 1e-9) and np.all(regulators <= upper + 1e-9)


def test_short_closed_loop_stays_assembled_and_finite(short_run):
    handles, logs, metrics = short_run
    assert metrics["loop_closure_max_gap_m"] < 1e-4
    assert np.all(np.isfinite(logs["plant_state"].data()))
    body = handles.aerobat.body_history(logs["plant_state"].data())
    assert np.all(np.abs(body.w_WB) < 200.0)  # rad/s: no blow-up


def test_collocation_controller_runs_at_200_hz_and_acts():
    scenario = load_scenario(SCENARIOS / "roll_gimbal.yaml")
    scenario.duration = 0.3
    scenario.reference.roll_steps = [[0.0, math.radians(15.0)]]
    handles, logs, metrics = run(scenario)
    solves = logs["solve_statistics"].data()[STATISTICS.index("solves"), -1]
    assert solves in (60, 61)  # t = 0, 5 ms, ..., 295 ms (and 300 ms if the last event lands inside)
    assert metrics["mpc"]["failures"] <= 0.01 * solves
    commands = logs["regulator_command"].data().T
    assert np.max(np.abs(commands - np.asarray(scenario.initial.regulator_lengths))) > 1e-4


def test_every_flight_criterion_is_asserted_met_or_missed():
    assert sorted(MET_CRITERIA + MISSED_CRITERIA) == sorted(FLIGHT_CRITERIA)


@pytest.fixture(scope="module")
def full_run():
    return run(load_scenario())


@pytest.mark.slow
def test_full_banking_turn_flies_the_bank(full_run):
    """The paper's criteria that this model meets: no tumble, the roll tracked within the paper's accuracy,
    the turn toward the bank, a working controller and a closed linkage (analysis.FLIGHT_CRITERIA)."""
    handles, logs, metrics = full_run
    assert metrics["duration_s"] == pytest.approx(5.0, abs=2e-3)
    body = handles.aerobat.body_history(logs["plant_state"].data())
    assert metrics["max_abs_roll_deg"] == pytest.approx(np.degrees(np.max(np.abs(body.roll_pitch_yaw[:, 0]))))
    assert_meets(metrics, MET_CRITERIA)


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason=(
    "physics: the free robot's periodic flights inside the regulator strokes trim at most about 5–6° nose "
    "up (its level flight on the throttle 4.2°); holding the paper's −10° departs nose-up once the regulators saturate, and the flapping "
    "swings the pitch by 2.5–3°, not 4–12° (docs/does_it_fly.md)"))
def test_full_banking_turn_meets_the_papers_pitch(full_run):
    _, _, metrics = full_run
    assert_meets(metrics, MISSED_CRITERIA)


@pytest.fixture(scope="module")
def roll_stand_run():
    scenario = load_scenario(SCENARIOS / "roll_gimbal.yaml")
    scenario.duration = 2.0
    return run(scenario)


def test_roll_stand_tracks_the_bank_with_an_asymmetric_gait(roll_stand_run):
    """On the roll test stand (pitch held, in the trim's stream) the controller tracks the 15° roll step
    within the paper's accuracy, with a symmetric gait before the bank and an asymmetric one during it."""
    handles, logs, metrics = roll_stand_run
    assert_meets(metrics, ("roll_rms_error", "roll_max_error", "controller_failures"))
    t = logs["regulator_state"].sample_times()
    lengths = logs["regulator_state"].data().T[:, :6]
    before, during = t < 1.0, (t >= 1.3) & (t < 2.0)
    # Before the bank the stand, the stream and the reference are mirror symmetric and the roll stays at
    # round-off (1e-12°): the two wings' lengths differ by round-off alone (measured: 0). During it they
    # differ by 1.3 mm (measured), a tenth of a stroke.
    np.testing.assert_allclose(lengths[before, :3], lengths[before, 3:], atol=1e-6)
    assert np.max(np.abs(lengths[during, :3] - lengths[during, 3:])) > 0.5e-3


def test_roll_stand_holds_everything_but_roll(roll_stand_run):
    """The gimbal's pivot (the robot's mean centre of mass, a fixed point of B) stays at the world origin;
    pitch and yaw stay at the stand's."""
    from pydrake.math import RollPitchYaw

    from aerobat_drake.robot.plant import mean_center_of_mass_B

    handles, logs, _ = roll_stand_run
    body = handles.aerobat.body_history(logs["plant_state"].data())
    pivot_B = np.asarray(mean_center_of_mass_B(handles.scenario.plant.model))
    pivot_W = np.array([p + RollPitchYaw(rpy).ToRotationMatrix().matrix() @ pivot_B
                        for p, rpy in zip(body.p_WB, body.roll_pitch_yaw)])
    # Held by the gimbal's joints (kinematics, not integrated): round-off of one pose evaluation per sample.
    np.testing.assert_allclose(pivot_W, 0.0, atol=1e-9)
    np.testing.assert_allclose(body.roll_pitch_yaw[:, 1], handles.scenario.plant.gimbal_pitch, atol=1e-9)
    np.testing.assert_allclose(body.roll_pitch_yaw[:, 2], 0.0, atol=1e-9)
    assert np.ptp(body.roll_pitch_yaw[:, 0]) > np.radians(10)


def test_pitch_stand_holds_ten_degrees_nose_up_and_tracks_five_degree_steps():
    """On the pitch stand (scenarios/pitch_gimbal.yaml: the cycle MPC on the stand's flap-cycle map, in the
    trim's stream) the mean pitch holds the paper's −10° within ±3° and follows steps to −5°, −10°, −15° and
    back, each cycle-mean within 2.5° once settled; the flapping swings it by about ±2° per cycle.
    (Measured: the hold's mean −9.2°, the settled means 0.6–1.6° off their steps, the largest at −15°; the
    cycle MPC's flight is deterministic, so only round-off differs between machines.)"""
    handles, logs, metrics = run(load_scenario(SCENARIOS / "pitch_gimbal.yaml"))
    assert metrics["mpc"]["failures"] == 0
    t = logs["plant_state"].sample_times()
    pitch = np.degrees(handles.aerobat.body_history(logs["plant_state"].data()).roll_pitch_yaw[:, 1])
    assert np.all(np.abs(pitch) < 60.0)
    hold = (t >= 0.3) & (t < 1.0)
    assert abs(pitch[hold].mean() - (-10.0)) <= 3.0
    for start, reference in ((1.5, -5.0), (2.5, -10.0), (3.5, -15.0), (4.5, -10.0)):
        settled = (t >= start) & (t < start + 0.5)
        assert abs(pitch[settled].mean() - reference) <= 2.5, (start, pitch[settled].mean())


def test_two_axis_stand_tracks_the_bank_and_holds_the_pitch():
    """On the two-axis stand (scenarios/two_axis_gimbal.yaml: roll and pitch free at the centre of mass, the
    cycle MPC on the stand's own map) the paper's roll reference is tracked within the paper's accuracy
    while the pitch stays within ±3° of −10°, with no departure. (Measured: roll RMS error 0.9°, largest
    3.4°; mean pitch −11.6°.)"""
    handles, logs, metrics = run(load_scenario(SCENARIOS / "two_axis_gimbal.yaml"))
    assert_meets(metrics, ("no_tumble", "roll_rms_error", "roll_max_error", "pitch_mean"))
    assert metrics["mpc"]["failures"] == 0
