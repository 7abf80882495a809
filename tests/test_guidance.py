"""Guidance: the law against hand-computed commands (a bank towards the path, the coordinated turn's bank),
its saturation, the LeafSystem's state and ports, its place in the diagram, and a short closed loop that
captures a straight leg."""

import math

import numpy as np
import pytest

from aerobat_drake.control.guidance.law import GRAVITY, Guidance, GuidanceConfig, guidance_step
from aerobat_drake.control.guidance.paths import Circle, Waypoints
from aerobat_drake.diagram import build_diagram, simulate
from aerobat_drake.scenario import load_scenario

ROUND_OFF = 1e-12
"""The law is a few sines, arctangents and products: it matches the hand computation to round-off, rad."""
# Gains spelled out, so that the hand computations below do not follow the defaults.
CONFIG = GuidanceConfig(bank_limit=math.radians(17.5), speed=2.5, approach_angle=math.radians(45.0),
                        cross_track_gain=1.0, course_gain=1.2, integral_gain=0.15, turn_efficiency=1.0,
                        lead_time=0.0, altitude_lead_time=0.0)
LEG = Waypoints(waypoints=[[0.0, 0.0, 0.0], [20.0, 0.0, 0.0]]).geometry()  # along +x at z = 0
SPEED = 2.5


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_a_point_beside_a_straight_leg_commands_a_bank_towards_it(side):
    # 0.5 m left of the leg (side +1), flying along it: the field asks for a course −45°·(2/π)·atan(0.5) =
    # −0.231824 rad off the leg's, the course loop for 1.2 × that, −0.278189 rad/s (turning right), and the
    # bank atan(2.5 · 0.278189 / 9.81) = 0.0707757 rad, positive: right wing down, towards the leg.
    # Mirrored on the right, the same bank to the left.
    step = guidance_step(CONFIG, LEG, [5.0, 0.5 * side, 0.0], [SPEED, 0.0, 0.0], 5.0, 0.0)
    assert step.cross_track == pytest.approx(0.5 * side, abs=ROUND_OFF)
    assert step.roll == pytest.approx(side * 0.07077571592890357, abs=ROUND_OFF)
    assert step.integral_rate == step.cross_track


def test_a_course_across_the_leg_is_turned_back_with_the_fields_own_turning():
    # On the leg, heading 10° left of it: e = 0 but ė = 2.5 sin 10° = 0.434120 m/s, which the field turns
    # into −0.5 · 1.0 · ė = −0.217060 rad/s; with the course loop's 1.2 · (−10°) the turn rate is
    # −0.426500 rad/s and the bank atan(2.5 · 0.426500 / 9.81) = 0.108265 rad to the right.
    heading = math.radians(10.0)
    velocity = SPEED * np.array([math.cos(heading), math.sin(heading), 0.0])
    step = guidance_step(CONFIG, LEG, [5.0, 0.0, 0.0], velocity, 5.0, 0.0)
    assert step.roll == pytest.approx(0.10826504808477748, abs=ROUND_OFF)


@pytest.mark.parametrize("turn, efficiency, bank", [
    ("right", 1.0, 0.20925940998218306),    # atan(V²/(g R)) = atan(6.25 / 29.43): the coordinated turn
    ("left", 1.0, -0.20925940998218306),    # the other way: a negative roll turns left
    ("right", 0.7, 0.2945578701395752),     # atan(V²/(η g R)): a robot that turns at 70 % of it
])
def test_on_a_circle_the_bank_is_the_coordinated_turns(turn, efficiency, bank):
    circle = Circle(radius=3.0, lead_in=0.0, turn=turn).geometry()
    config = GuidanceConfig(**{**CONFIG.__dict__, "turn_efficiency": efficiency})
    step = guidance_step(config, circle, [0.0, 0.0, 0.0], [SPEED, 0.0, 0.0], 0.0, 0.0)
    assert step.cross_track == 0.0
    assert step.roll == pytest.approx(bank, abs=ROUND_OFF)
    assert bank == pytest.approx(math.atan(SPEED**2 / (efficiency * GRAVITY * 3.0)) * (1 if turn == "right" else -1))


def test_the_bank_saturates_at_the_limit_and_the_integral_stops_there():
    # 5 m off the leg the law asks for more than the limit: the command is the limit, and the integral,
    # which would drive it further, stops. A circle tighter than the limit allows: the limit too.
    step = guidance_step(CONFIG, LEG, [5.0, 5.0, 0.0], [0.0, SPEED, 0.0], 5.0, 0.0)
    assert step.unsaturated_roll > CONFIG.bank_limit
    assert step.roll == CONFIG.bank_limit
    assert step.integral_rate == 0.0
    tight = Circle(radius=0.5, lead_in=0.0, turn="left").geometry()
    step = guidance_step(CONFIG, tight, [0.0, 0.0, 0.0], [SPEED, 0.0, 0.0], 0.0, 0.0)
    assert step.roll == -CONFIG.bank_limit
    # Saturated the other way round, the integral may unwind: it runs.
    step = guidance_step(CONFIG, tight, [0.0, 0.1, 0.0], [SPEED, 0.0, 0.0], 0.0, 0.0)
    assert step.roll == -CONFIG.bank_limit and step.integral_rate == step.cross_track != 0.0


def test_the_altitude_is_the_paths_ahead_of_the_closest_point():
    climb = Waypoints(waypoints=[[0.0, 0.0, 0.0], [10.0, 0.0, 1.0]]).geometry()  # 0.1 m per m
    config = GuidanceConfig(**{**CONFIG.__dict__, "altitude_lead_time": 0.4})
    step = guidance_step(config, climb, [5.0, 0.0, 0.0], [SPEED, 0.0, 0.0], 5.0, 0.0)
    assert step.altitude == pytest.approx(0.1 * (5.0 + SPEED * 0.4), abs=ROUND_OFF)


def test_the_system_holds_its_reference_as_state_and_measures_the_velocity_over_a_wing_beat():
    period, pitch = 0.05, -0.1
    config = GuidanceConfig(**{**CONFIG.__dict__, "bank_rate_limit": 100.0})  # no rate limit in the way
    p0, v0 = np.array([0.0, 0.5, 0.0]), np.array([SPEED, 0.0, 0.0])
    guidance = Guidance(LEG, config, period, pitch, p0, v0)
    assert not guidance.HasAnyDirectFeedthrough()
    context = guidance.CreateDefaultContext()
    first = guidance_step(config, LEG, p0, v0, 0.0, 0.0)
    np.testing.assert_allclose(guidance.GetOutputPort("reference").Eval(context), [first.roll, pitch, 0.0])
    # Half a wing beat later the body is 0.15 m further and 0.05 m nearer the leg: the velocity over the
    # last wing beat (two samples of 0.05 s) is the start's 0.125 m from before t = 0 plus these, over 0.1 s.
    p1 = p0 + [0.15, -0.05, 0.0]
    guidance.get_position_input_port().FixValue(context, p1)
    context.SetTime(period)
    state = guidance.EvalUniquePeriodicDiscreteUpdate(context)
    velocity = (p1 - (p0 - 2 * period * v0)) / (2 * period)
    expected = guidance_step(config, LEG, p1, velocity, 0.0, 0.0)
    np.testing.assert_allclose(state.get_vector(0).get_value(), [expected.roll, pitch, 0.0], atol=ROUND_OFF)
    np.testing.assert_allclose(state.get_vector(1).get_value(), [expected.progress, period * 0.45], atol=ROUND_OFF)
    np.testing.assert_allclose(state.get_vector(2).get_value(), np.concatenate([p0 - period * v0, p1]))


def test_the_roll_command_moves_no_faster_than_its_rate_limit():
    # 2 m beside the leg the law asks for about 11° at once; at 25°/s the command starts from a level bank
    # and moves 25°/s · 0.05 s = 1.25° per update towards it.
    period = 0.05
    p0, v0 = np.array([0.0, 2.0, 0.0]), np.array([SPEED, 0.0, 0.0])
    guidance = Guidance(LEG, CONFIG, period, 0.0, p0, v0)
    context = guidance.CreateDefaultContext()
    step = math.radians(25.0) * period
    assert guidance_step(CONFIG, LEG, p0, v0, 0.0, 0.0).roll > 5 * step
    rolls = []
    for k in range(4):  # flying on along the leg
        rolls.append(guidance.GetOutputPort("reference").Eval(context)[0])
        context.SetTime(k * period)
        guidance.get_position_input_port().FixValue(context, p0 + k * period * v0)
        context.SetDiscreteState(guidance.EvalUniquePeriodicDiscreteUpdate(context))
    np.testing.assert_allclose(rolls, step * np.arange(1, 5), atol=ROUND_OFF)


def test_with_a_path_the_guidance_feeds_the_controllers_reference():
    scenario = load_scenario(data="duration: 0.01\npath: !Circle {}\n")
    handles = build_diagram(scenario)
    systems = {system.get_name(): system for system in handles.diagram.GetSystems()}
    guidance, controller = systems["guidance"], systems["controller"]
    assert "reference" not in systems  # the reference steps are gone
    connections = handles.diagram.connection_map()
    source = connections[(controller, controller.GetInputPort("reference").get_index())]
    assert source == (guidance, guidance.GetOutputPort("reference").get_index())
    context = handles.diagram.CreateDefaultContext()
    reference = handles.diagram.GetOutputPort("reference").Eval(context)
    assert reference[1] == scenario.reference.initial_pitch  # the trimmed flight's mean pitch


CLOSED_LOOP_S = 1.5
"""The short closed loop's flight, s."""


def test_a_short_closed_loop_captures_a_straight_leg_offset_by_half_a_metre():
    # The trimmed start along +x with the leg 0.5 m to its right. Linearised, the default gains make the
    # cross-track error's roots −cV and −k_χ (c = 2χ_∞k_e/π = 0.5 /m at V ≈ 2.1 m/s, k_χ = 1.2 /s), which
    # halve an error in 1.5 s without overshoot if the robot turns as the guidance takes it to (η of the
    # coordinated turn); the bank's lag slows that, a turn better than η at these small banks quickens it.
    scenario = load_scenario(data=f"duration: {CLOSED_LOOP_S}\n"
                                  "path: !Waypoints {waypoints: [[0.0, -0.5, 0.0], [30.0, -0.5, 0.0]]}\n")
    handles = build_diagram(scenario)
    result = simulate(handles)
    context = result.simulator.get_context()
    logs = {name: logger.FindLog(context) for name, logger in handles.loggers.items()}
    body = handles.aerobat.body_history(logs["plant_state"].data())
    _, e = scenario.path.geometry().track(body.p_WB)
    roll_command = logs["reference"].data()[0]
    assert e[0] == pytest.approx(0.5)
    assert roll_command[0] > 0  # towards the leg, on the right
    every_tenth = e[::100]  # 0.1 s apart: the wing beat's own sideways swing is a few mm
    assert np.all(np.diff(every_tenth[2:]) < 0)  # closing in once the bank is built, without overshoot
    assert 0.0 < e[-1] < 0.25  # measured: 0.16 m
