"""Paths: their geometry against hand-computed circles, tangents and fillets, progress along a path that
crosses itself, and their validation (a turn tighter than the bank limit allows names its leg)."""

import math

import numpy as np
import pytest
from pydrake.geometry import Meshcat, MeshcatParams

from aerobat_drake.config import ConfigError
from aerobat_drake.control.guidance.law import GuidanceConfig
from aerobat_drake.control.guidance.paths import Circle, FigureEight, Waypoints
from aerobat_drake.outputs.plotting import plot_path_tracking, plot_top_view
from aerobat_drake.outputs.replay import PATH_LINE, ReplayVisualizers, VisualizationConfig, save_replay
from aerobat_drake.scenario import load_scenario

ROUND_OFF = 1e-9
"""Positions and arc lengths built leg by leg from sines and cosines agree to round-off, m (or rad)."""


def test_a_circle_is_its_lead_in_then_a_circle_tangent_to_it():
    radius, lead_in = 3.0, 2.0
    geometry = Circle(radius=radius, lead_in=lead_in, turn="right").geometry()
    assert geometry.length == pytest.approx(lead_in + 2 * math.pi * radius, abs=ROUND_OFF)
    # A right turn from (2, 0) heading +x has its centre at (2, −3): a quarter lap on it is at (5, −3),
    # heading −y, half a lap at (2, −6), heading −x.
    quarter = lead_in + 0.5 * math.pi * radius
    np.testing.assert_allclose(geometry.point(quarter), [lead_in + radius, -radius], atol=ROUND_OFF)
    assert geometry.course(quarter) == pytest.approx(-0.5 * math.pi, abs=ROUND_OFF)
    np.testing.assert_allclose(geometry.point(lead_in + math.pi * radius), [lead_in, -2 * radius], atol=ROUND_OFF)
    assert geometry.curvature(quarter) == pytest.approx(-1 / radius)
    assert geometry.curvature(1.0) == 0.0
    # After its lap it is back at the circle's start, heading +x again, and goes on straight.
    np.testing.assert_allclose(geometry.point(geometry.length + 1.0), [lead_in + 1.0, 0.0], atol=ROUND_OFF)


def test_the_closest_point_and_the_signed_cross_track_error():
    radius, lead_in = 3.0, 2.0
    geometry = Circle(radius=radius, lead_in=lead_in, turn="right").geometry()
    # Left of the lead-in: the foot of the perpendicular, e > 0.
    s, e = geometry.closest([1.2, 0.5, 7.0])
    assert (s, e) == (pytest.approx(1.2), pytest.approx(0.5))
    # 0.4 m outside the circle at its quarter point (5.4, −3): left of a right turn, e = +0.4; inside, −0.4.
    for offset in (0.4, -0.4):
        s, e = geometry.closest([lead_in + radius + offset, -radius])
        assert s == pytest.approx(lead_in + 0.5 * math.pi * radius, abs=ROUND_OFF)
        assert e == pytest.approx(offset, abs=ROUND_OFF)
    # Behind the start, on the straight continuation backwards.
    assert geometry.closest([-1.0, -0.3]) == (pytest.approx(-1.0), pytest.approx(-0.3))


def test_waypoints_corners_are_turns_tangent_to_both_legs():
    # A square of 8 m sides turning right at each corner, 2.5 m turns: each 90° turn starts R·tan(45°) = R
    # before its corner, so each corner saves 2R of straight leg and flies πR/2 of turn.
    radius, side = 2.5, 8.0
    waypoints = Waypoints(waypoints=[[0, 0, 0], [side, 0, 0], [side, -side, 0], [0, -side, 1], [0, 0, 1]],
                          turn_radius=radius)
    geometry = waypoints.geometry()
    assert geometry.length == pytest.approx(4 * side + 3 * (0.5 * math.pi * radius - 2 * radius), abs=ROUND_OFF)
    first_turn = geometry.legs[1]
    assert first_turn.name == "the turn at waypoints[1]"
    assert first_turn.start == pytest.approx((side - radius, 0.0))
    assert first_turn.curvature == pytest.approx(-1 / radius)
    # The turn's end lies R after the corner along the next leg, heading −y.
    end = first_turn.s0 + first_turn.length
    np.testing.assert_allclose(geometry.point(end), [side, -radius], atol=ROUND_OFF)
    assert geometry.course(end) == pytest.approx(-0.5 * math.pi, abs=ROUND_OFF)
    # The altitude: 0 up to the middle of the second turn, 1 m from the middle of the third, linear between.
    second, third = geometry.legs[3], geometry.legs[5]
    climb_start, climb_end = second.s0 + 0.5 * second.length, third.s0 + 0.5 * third.length
    assert geometry.altitude(climb_start) == pytest.approx(0.0)
    assert geometry.altitude(0.5 * (climb_start + climb_end)) == pytest.approx(0.5)
    assert geometry.altitude(geometry.length) == pytest.approx(1.0)
    np.testing.assert_allclose(geometry.point(geometry.length), [0.0, 0.0], atol=ROUND_OFF)


def test_a_figure_eight_closes_at_its_crossing_and_is_followed_through_it():
    radius, separation, lead_in = 3.0, 9.0, 2.0
    geometry = FigureEight(radius=radius, separation=separation, lead_in=lead_in).geometry()
    alpha = math.asin(2 * radius / separation)
    tangent = math.sqrt((separation / 2)**2 - radius**2)
    loop = (math.pi + 2 * alpha) * radius
    assert geometry.length == pytest.approx(lead_in + 4 * tangent + 2 * loop, abs=ROUND_OFF)
    crossing = [lead_in, 0.0]
    # Through the crossing between the loops, and back at it at the end, on the start's course.
    np.testing.assert_allclose(geometry.point(lead_in + 2 * tangent + loop), crossing, atol=ROUND_OFF)
    np.testing.assert_allclose(geometry.point(geometry.length), crossing, atol=ROUND_OFF)
    assert geometry.course(geometry.length) == pytest.approx(0.0, abs=ROUND_OFF)
    # The loops turn opposite ways: right, then left.
    assert geometry.legs[2].curvature == pytest.approx(-1 / radius)
    assert geometry.legs[4].curvature == pytest.approx(1 / radius)
    # Followed along its own points (every 5 cm), the progress keeps to the branch being flown, through the
    # crossing where the other branch is as close.
    points = geometry.sample(0.05)
    s, e = geometry.track(points)
    np.testing.assert_allclose(s, np.linspace(0.0, geometry.length, len(points)), atol=1e-6)
    np.testing.assert_allclose(e, 0.0, atol=1e-6)


def test_laps_of_a_circle_are_followed_one_after_the_other():
    radius = 3.0
    geometry = Circle(radius=radius, lead_in=0.0, laps=2).geometry()
    points = geometry.sample(0.05)
    s, _ = geometry.track(points)
    assert s[-1] == pytest.approx(4 * math.pi * radius, abs=1e-6)
    assert np.all(np.diff(s) > 0)


def test_the_tightest_turn_is_the_guidances_own_at_the_bank_limit():
    # R = V²/(η g tan φ_max): the coordinated turn's for a robot that turns as it (η = 1), and 1/η times
    # that for one that turns at η of its rate.
    coordinated = GuidanceConfig(bank_limit=math.radians(20.0), speed=2.5, turn_efficiency=1.0)
    assert coordinated.min_turn_radius() == pytest.approx(1.7504, abs=1e-4)  # 6.25 / (9.81 · 0.36397)
    slower = GuidanceConfig(bank_limit=math.radians(20.0), speed=2.5, turn_efficiency=0.8)
    assert slower.min_turn_radius() == pytest.approx(1.7504 / 0.8, abs=1e-4)


def test_a_path_file_with_a_too_tight_turn_is_rejected_naming_the_leg(tmp_path):
    # At 2.5 m/s and a 20° bank limit, for a robot that turns as the coordinated turn, no turn may be
    # tighter than 1.75 m.
    path = tmp_path / "box.yaml"
    path.write_text("path: !Waypoints\n"
                    "  waypoints: [[0, 0, 0], [8, 0, 0], [8, -8, 0], [0, -8, 0]]\n"
                    "  turn_radius: 1.5\n"
                    "  guidance: {bank_limit: 0.3490658503988659, speed: 2.5, turn_efficiency: 1.0}\n")
    with pytest.raises(ConfigError, match=r"scenario\.path\.turn_radius = 1\.5 is invalid: leg 1 \(the turn at "
                                          r"waypoints\[1\]\) turns at a radius of 1\.5 m and needs at least 1\.75 m"):
        load_scenario(path)
    with pytest.raises(ConfigError, match=r"scenario\.path\.radius = 1\.0 .* leg 1 \(the circle\)"):
        load_scenario(data="path: !Circle {radius: 1.0, guidance: {bank_limit: 0.349, speed: 2.5, turn_efficiency: 1.0}}")
    with pytest.raises(ConfigError, match=r"scenario\.path\.radius = 1\.2 .* leg 2 \(lap 1: the first loop\)"):
        load_scenario(data="path: !FigureEight {radius: 1.2, separation: 5.0, "
                           "guidance: {bank_limit: 0.349, speed: 2.5, turn_efficiency: 1.0}}")


@pytest.mark.parametrize("yaml_text, message", [
    ("path: !Waypoints {waypoints: [[0, 0, 0]]}", r"scenario\.path\.waypoints is invalid: .* two waypoints"),
    ("path: !Waypoints {waypoints: [[0, 0, 0], [0, 0, 1]]}", r"scenario\.path\.waypoints\[1\] .* lies on"),
    ("path: !Waypoints {waypoints: [[0, 0, 0], [5, 0, 0], [0, 0, 0]]}", r"waypoints\[1\] .* turns back on itself"),
    ("path: !Waypoints {waypoints: [[0, 0, 0], [8, 0, 0], [8, -4, 0], [0, -4, 0]], turn_radius: 3.0}",
     r"scenario\.path\.turn_radius = 3\.0 .* the straight leg from waypoints\[1\] to waypoints\[2\] \(4 m\) is too "
     r"short for the turns at its ends, which take 6 m"),
    ("path: !Waypoints {waypoints: [[0, 0, 0], [5, 0]]}", r"scenario\.path\.waypoints\[1\] .* 3 finite numbers"),
    ("path: !FigureEight {radius: 3.0, separation: 6.0}", r"scenario\.path\.separation = 6\.0 .* twice the radius"),
    ("path: !Circle {turn: up}", r"scenario\.path\.turn = 'up'"),
    ("path: !Circle {laps: 0}", r"scenario\.path\.laps = 0"),
    ("path: !Circle {guidance: {bank_limit: 2.0}}", r"scenario\.path\.guidance\.bank_limit = 2\.0"),
    ("path: !Circle {guidance: {samples_per_cycle: 0}}", r"scenario\.path\.guidance\.samples_per_cycle = 0"),
    ("path: !Spiral {}", r"scenario\.path has the tag !Spiral"),
    ("path: !Circle {}\ncontrol: false", r"scenario\.path needs a controller"),
])
def test_bad_paths_are_named(yaml_text, message):
    with pytest.raises(ConfigError, match=message):
        load_scenario(data=yaml_text)


def test_a_scenario_has_no_path_by_default():
    assert load_scenario().path is None


def test_the_figures_and_the_replay_draw_the_path(tmp_path):
    geometry = Circle().geometry()
    points = geometry.sample()
    t = np.linspace(0.0, 1.0, 11)
    p_WB = np.column_stack([2.0 * t, 0.05 * t, np.zeros_like(t)])
    figure = plot_top_view(t, p_WB, np.zeros((len(t), 3)), path_W=points)
    (line,) = [line for line in figure.axes[0].lines if line.get_gid() == "path"]
    np.testing.assert_allclose(line.get_xydata(), points[:, :2])
    progress, cross_track = geometry.track(p_WB)
    reference = np.column_stack([0.1 * t, np.zeros_like(t), np.zeros_like(t)])
    out = tmp_path / "path_tracking.png"
    plot_path_tracking(t, cross_track, p_WB[:, 2], geometry.altitude(progress), np.zeros_like(t), t, reference,
                       math.radians(17.5), 0.0, path=out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ValueError, match="cross_track must have one entry per sample"):
        plot_path_tracking(t, cross_track[:-1], p_WB[:, 2], p_WB[:, 2], t, t, reference, 0.3)
    meshcat = Meshcat(MeshcatParams(host="localhost", port=0))
    config = VisualizationConfig(camera="frame_path")
    meshcat.StartRecording(config.frames_per_second)
    save_replay(meshcat, ReplayVisualizers(meshcat, None, None, config), tmp_path / "replay.html", trail_W=p_WB,
                path_W=points)
    assert meshcat.HasPath(PATH_LINE)
