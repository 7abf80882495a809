"""The two-rate cascade (control/cascade.py): the inner loop's offsets inside their authority, a symmetric
gait with no roll asked, and the cascade against the cycle MPC alone on a roll step in free flight."""

import dataclasses
import math

import numpy as np
import pytest

from aerobat_drake.config import ConfigError
from aerobat_drake.control import STATISTICS, Cascade, CycleMPC
from aerobat_drake.control.cascade import make_cascade
from aerobat_drake.scenario import Scenario, load_scenario

SCENARIO_FILE = "scenarios/banking_turn_cascade.yaml"


@pytest.fixture(scope="module")
def scenario():
    from pathlib import Path

    return load_scenario(Path(__file__).parents[1] / SCENARIO_FILE)


@pytest.fixture(scope="module")
def cascade(scenario):
    return make_cascade(scenario.controller, scenario)


def _inner_context(inner, roll: float, roll_rate: float, reference_roll: float):
    """The inner loop's context on the periodic flight at its first crank angle, its roll and roll rate
    changed by `roll` and `roll_rate` (rad, rad/s), the gait at the model's L_nom, asked for `reference_roll`
    (rad) at the flight's own mean pitch."""
    model = inner.model
    phase = model.crank_angle_initial
    z, air = np.split(inner.along_orbit([phase])[0], [5])
    context = inner.CreateDefaultContext()
    inner.body_state_input.FixValue(context, [z[0] + roll, z[1], 0.0, z[2] + roll_rate, z[3], z[4]])
    inner.regulator_state_input.FixValue(context, np.concatenate([model.lengths_nominal, np.zeros(6)]))
    inner.reference_input.FixValue(context, [reference_roll, inner.orbit_mean[1], 0.0])
    inner.air_velocity_input.FixValue(context, air)
    inner.crank_angle_input.FixValue(context, [phase])
    inner.gait_input.FixValue(context, model.lengths_nominal)
    return context


@pytest.mark.parametrize("authority", [None, 5e-5])
def test_the_inner_loops_offsets_stay_inside_the_authority_when_the_roll_error_asks_for_more(
        cascade, scenario, authority):
    """A 30° roll error asks for more than the offsets may give. With the default ±1 mm the bound that holds
    is the strokes' (L5b sits 0.21 mm below its maximum at L_nom: `offset_limits` bounds both wings' L5b
    by that); with ±0.05 mm it is the authority itself, on every regulator."""
    config = scenario.controller
    if authority is not None:
        config = dataclasses.replace(config, authority=[authority] * 6)
        cascade = make_cascade(config, scenario)
    inner = cascade.inner
    limits = inner.offset_limits(inner.model.lengths_nominal)
    assert np.all(limits <= np.asarray(config.authority))
    context = _inner_context(inner, roll=0.0, roll_rate=0.0, reference_roll=math.radians(30.0))
    for _ in range(4):  # the cold start, then warm-started ticks
        context.SetDiscreteState(inner.EvalUniquePeriodicDiscreteUpdate(context))
        offset = inner.offset_output.Eval(context)
        stats = dict(zip(STATISTICS, inner.statistics_output.Eval(context)))
        assert stats["success"] == 1.0
        # the commands are box-bounded variables of each QP, whose solver keeps bounds to its feasibility
        # tolerance (1e-6, of commands scaled by 1 mm: 1 nm), far below the bounds
        assert np.all(np.abs(offset) <= limits + 1e-9), offset
    # the error does drive an offset to its bound (the test is not vacuous)
    assert np.max(np.abs(offset) / limits) > 0.99
    if authority is not None:
        np.testing.assert_allclose(np.abs(offset), authority, rtol=0.01)


def test_with_no_roll_asked_the_gait_stays_symmetric(cascade):
    """A symmetric flight (no roll, roll or yaw rate, sideslip) asked for no roll: left = right. The program
    is mirror-symmetric only to the identified map's own symmetry; the solver stops within its step tolerance
    (`sqp_step_tolerance`, 1e-4 of 1 mm: 0.1 µm per iteration), so the two sides may differ by that."""
    inner = cascade.inner
    context = _inner_context(inner, roll=0.0, roll_rate=0.0, reference_roll=0.0)
    for _ in range(3):
        context.SetDiscreteState(inner.EvalUniquePeriodicDiscreteUpdate(context))
        command = inner.command_output.Eval(context)
        tolerance = inner.config.sqp_step_tolerance * 1e-3
        np.testing.assert_allclose(command[:3], command[3:], rtol=0, atol=tolerance)


def test_config_names_bad_fields():
    with pytest.raises(ConfigError, match=r"controller\.authority\[2\]"):
        Cascade(authority=[1e-3, 1e-3, -1e-3, 1e-3, 1e-3, 1e-3]).validate("controller")
    with pytest.raises(ConfigError, match=r"controller\.authority"):
        Cascade(authority=[1e-3] * 5).validate("controller")
    with pytest.raises(ConfigError, match=r"controller\.orbit_samples"):
        Cascade(orbit_samples=3).validate("controller")
    with pytest.raises(ConfigError, match=r"controller\.cycle_mpc\.horizon"):
        Cascade(cycle_mpc=CycleMPC(horizon=0)).validate("controller")


ROLL_STEP = math.radians(10.0)
"""The short flight's roll step, rad (at STEP_TIME_S)."""
STEP_TIME_S, DURATION_S = 0.2, 0.9
TRACKING_WINDOW_S = (0.3, 0.9)
"""The window of the RMS roll error, s: from 0.1 s after the step to the flight's end."""


def _roll_step_rms(controller) -> float:
    """The RMS roll error (rad) over TRACKING_WINDOW_S of the default free flight's trimmed start flown by
    `controller` (a ControllerChoice; None: the default cycle MPC) towards a roll step of ROLL_STEP."""
    from aerobat_drake.diagram import build_diagram, simulate

    scenario = Scenario(duration=DURATION_S)
    if controller is not None:
        scenario.controller = controller
    scenario.reference.roll_steps = [[0.0, 0.0], [STEP_TIME_S, ROLL_STEP]]
    handles = build_diagram(scenario)
    context = simulate(handles).simulator.get_context()
    log = handles.loggers["plant_state"].FindLog(context)
    t, roll = log.sample_times(), handles.aerobat.body_history(log.data()).roll_pitch_yaw[:, 0]
    window = (t >= TRACKING_WINDOW_S[0]) & (t < TRACKING_WINDOW_S[1])
    return float(np.sqrt(np.mean((roll[window] - ROLL_STEP) ** 2)))


def test_the_cascade_tracks_a_roll_step_better_than_the_cycle_mpc_alone(scenario):
    """The same start and step, the same window: the cascade's inner loop adds within-cycle roll control to
    the same outer loop, so its error is smaller (measured: docs/cascade.md)."""
    alone, cascade = _roll_step_rms(None), _roll_step_rms(scenario.controller)
    assert cascade < alone, (math.degrees(cascade), math.degrees(alone))
