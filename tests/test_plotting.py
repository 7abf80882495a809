"""The paper's figures: drawn data against hand-computed geometry (synthetic motions), and every figure
rendered to PNG from a short real run's logs."""

import math

import numpy as np
import pytest
from matplotlib.patches import Polygon
from matplotlib.quiver import Quiver

from aerobat_drake.diagram import build_diagram, simulate
from aerobat_drake.outputs.plotting import (
    PITCH_LABEL,
    planform_outline,
    plot_frontal_snapshots,
    plot_states,
    plot_top_view,
    plot_wing_angles,
)
from aerobat_drake.robot.planform import WingPlanform
from aerobat_drake.scenario import InitialCondition, Scenario

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _polygons(ax) -> dict[str, np.ndarray]:
    return {patch.get_gid(): patch.get_xy() for patch in ax.patches if isinstance(patch, Polygon)}


def _line(ax, gid):
    (line,) = [line for line in ax.lines if line.get_gid() == gid]
    return line


# ----- planform
@pytest.mark.parametrize("layout", ["forward", "reversed"])
def test_planform_is_the_reference_wing(layout):
    outline = planform_outline(WingPlanform(layout=layout))
    np.testing.assert_allclose(outline[0], outline[-1])  # closed
    x, y = outline[:, 0], outline[:, 1]
    # Mirror image about the centre line; tips at ±(25 + 50 + 132) mm.
    vertices = outline[:-1, :2]
    mirrored = vertices * [1.0, -1.0]
    order = lambda v: v[np.lexsort((v[:, 1], v[:, 0]))]  # noqa: E731
    np.testing.assert_allclose(order(vertices), order(mirrored), atol=1e-15)
    assert y.max() == pytest.approx(0.207) and y.min() == pytest.approx(-0.207)
    # Root leading edge at the wing plane (−42 mm) plus the root's front edge: 63.5 mm forward of the bone
    # line in the group's table, 95.6 mm (its rear edge mirrored) in the reversed layout.
    assert outline[0, 0] == pytest.approx(-0.042 + (0.0635 if layout == "forward" else 0.0956))
    assert np.all(outline[:, 2] == 0.0)
    # Area: each wing's is the reference's 0.0239 m²; the centre section spans the 50 mm body at the root chord.
    area = 0.5 * abs(np.sum(x[:-1] * y[1:] - x[1:] * y[:-1]))
    assert (area - 0.05 * (0.0635 + 0.0956)) / 2 == pytest.approx(0.0239, rel=0.01)


# ----- top view
def test_top_view_draws_the_given_path_and_the_planform_rotated_by_yaw():
    times = np.linspace(0.0, 2.0, 201)
    p_WB = np.stack([np.sin(times), 1.0 - np.cos(times), 0.1 * times], axis=1)
    rpy = np.stack([np.zeros_like(times), np.zeros_like(times), times], axis=1)
    rpy[100, 2] = math.pi / 2  # at t = 1 s: nose along +y
    p_WB[100] = [1.0, 2.0, 0.5]
    outline = planform_outline()
    figure = plot_top_view(times, p_WB, rpy, every=0.5)
    ax = figure.axes[0]
    path = _line(ax, "body_path")
    np.testing.assert_array_equal(path.get_xdata(), p_WB[:, 0])
    np.testing.assert_array_equal(path.get_ydata(), p_WB[:, 1])
    polygons = _polygons(ax)
    assert sorted(polygons) == [f"planform_{k}" for k in (0, 100, 150, 200, 50)]
    # At t = 0 (yaw 0) the planform is the outline moved to p_WB; at t = 1 s (yaw 90°) body x is world y.
    np.testing.assert_allclose(polygons["planform_0"][:len(outline)], outline[:, :2] + p_WB[0, :2], atol=1e-15)
    expected = np.stack([1.0 - outline[:, 1], 2.0 + outline[:, 0]], axis=1)
    np.testing.assert_allclose(polygons["planform_100"][:len(outline)], expected, atol=1e-12)
    assert ax.get_aspect() == 1.0
    assert ax.get_xlabel() == "x [m]" and ax.get_ylabel() == "y [m]"


def test_top_view_foreshortens_a_rolled_planform():
    times = np.array([0.0, 1.0])
    rpy = np.array([[math.pi / 3, 0.0, 0.0], [math.pi / 3, 0.0, 0.0]])  # 60° roll: span halves on the ground
    polygons = _polygons(plot_top_view(times, np.zeros((2, 3)), rpy, every=1.0).axes[0])
    outline = planform_outline()
    np.testing.assert_allclose(polygons["planform_0"][:len(outline)],
                               np.stack([outline[:, 0], 0.5 * outline[:, 1]], axis=1), atol=1e-12)


def test_figures_name_a_wrongly_shaped_log():
    times = np.linspace(0.0, 1.0, 11)
    with pytest.raises(ValueError, match=r"p_WB must have one row per sample.*transpose"):
        plot_top_view(times, np.zeros((3, 11)), np.zeros((11, 3)))
    with pytest.raises(ValueError, match="every"):
        plot_top_view(times, np.zeros((11, 3)), np.zeros((11, 3)), every=0.0)


# ----- states
def test_states_plot_positions_angles_in_degrees_and_dashed_references():
    times = np.linspace(0.0, 1.0, 51)
    p_WB = np.stack([2 * times, -times, 0.5 * times ** 2], axis=1)
    rpy = np.stack([0.1 * np.sin(times), -0.17 + 0 * times, 0.3 * times], axis=1)
    t_ref = np.array([0.0, 0.5, 0.5, 1.0])
    roll_ref, pitch_ref = np.radians([0.0, 0.0, 15.0, 15.0]), np.radians([-10.0] * 4)
    figure = plot_states(times, p_WB, rpy, references=(t_ref, roll_ref, pitch_ref))
    axes = np.array(figure.axes).reshape(3, 2)
    for k in range(3):
        np.testing.assert_array_equal(axes[k, 0].lines[0].get_ydata(), p_WB[:, k])
        np.testing.assert_allclose(axes[k, 1].lines[0].get_ydata(), np.degrees(rpy[:, k]))
    assert axes[1, 1].get_ylabel() == PITCH_LABEL
    for k, reference_deg in ((0, [0.0, 0.0, 15.0, 15.0]), (1, [-10.0] * 4)):
        (dashed,) = [line for line in axes[k, 1].lines if line.get_linestyle() == "--"]
        np.testing.assert_allclose(dashed.get_ydata(), reference_deg)
        np.testing.assert_array_equal(dashed.get_xdata(), t_ref)
    assert not [line for line in axes[2, 1].lines if line.get_linestyle() == "--"]  # no yaw reference


# ----- frontal snapshots
def _yawed_two_strip_wings():
    """Two strips per wing in body coordinates, the body at (1, 2, 3) yawed 90° (body x = world y, body y =
    world −x), and one force per strip in W."""
    ends_B = np.array([[[-0.05, 0.03, 0.00], [-0.05, 0.08, 0.01]],
                       [[-0.07, 0.08, 0.01], [-0.07, 0.13, 0.03]],
                       [[-0.05, -0.03, 0.00], [-0.05, -0.08, -0.02]],
                       [[-0.07, -0.08, -0.02], [-0.07, -0.13, -0.05]]])
    p_WB = np.array([1.0, 2.0, 3.0])
    ends_W = np.stack([1.0 - ends_B[..., 1], 2.0 + ends_B[..., 0], 3.0 + ends_B[..., 2]], axis=-1)
    forces_W = np.array([[1.0, 0.0, 2.0], [0.0, 1.0, 0.5], [-0.5, 0.0, 1.0], [0.0, 0.0, -1.0]])
    return ends_B, p_WB, ends_W, forces_W


def test_frontal_view_arrows_point_along_the_forces_from_the_quarter_chord_points():
    ends_B, p_WB, ends_W, forces_W = _yawed_two_strip_wings()
    times = np.array([0.0, 0.01, 0.02])
    rows = lambda v: np.tile(v.ravel(), (3, 1))  # noqa: E731 (the same configuration at every sample)
    rpy = np.tile([0.0, 0.0, math.pi / 2], (3, 1))
    figure = plot_frontal_snapshots(times, rows(ends_W), rows(forces_W), np.tile(p_WB, (3, 1)), rpy,
                                    instants=[0.011], scale=0.2)
    ax = figure.axes[0]
    (quiver,) = [c for c in ax.collections if isinstance(c, Quiver)]
    # Body-frame forces by hand: F_B = (F·y_W, −F·x_W, F·z_W); drawn (right = −y_B, up = z_B).
    expected_uv = np.array([[1.0, 2.0], [0.0, 0.5], [-0.5, 1.0], [0.0, -1.0]])
    np.testing.assert_allclose(np.column_stack([quiver.U, quiver.V]), expected_uv, atol=1e-12)
    midpoints_B = ends_B.mean(axis=1)
    np.testing.assert_allclose(quiver.get_offsets(), np.column_stack([-midpoints_B[:, 1], midpoints_B[:, 2]]),
                               atol=1e-12)
    assert quiver.scale_units == "xy" and quiver.angles == "xy" and quiver.scale == pytest.approx(1 / 0.2)
    # Each wing's line joins its segments root to tip: left then right.
    wings = [line for line in ax.lines if len(line.get_xdata()) == 4]
    assert len(wings) == 2
    for line, strips in zip(wings, (ends_B[:2], ends_B[2:])):
        points = strips.reshape(-1, 3)
        np.testing.assert_allclose(line.get_xdata(), -points[:, 1], atol=1e-12)
        np.testing.assert_allclose(line.get_ydata(), points[:, 2], atol=1e-12)
    assert ax.get_title() == "t = 0.010 s"


def test_frontal_view_one_panel_per_instant_and_bad_instants():
    ends_B, p_WB, ends_W, forces_W = _yawed_two_strip_wings()
    times = np.linspace(0.0, 0.1, 11)
    k = len(times)
    args = (times, np.tile(ends_W.ravel(), (k, 1)), np.tile(forces_W.ravel(), (k, 1)), np.tile(p_WB, (k, 1)),
            np.tile([0.0, 0.0, math.pi / 2], (k, 1)))
    figure = plot_frontal_snapshots(*args, instants=np.linspace(0.0, 0.07, 8), columns=4)
    visible = [ax for ax in figure.axes if ax.get_visible()]
    assert [ax.get_title() for ax in visible] == [f"t = {t:.3f} s" for t in np.linspace(0.0, 0.07, 8)]
    with pytest.raises(ValueError, match="outside the logged samples"):
        plot_frontal_snapshots(*args, instants=[0.3])
    with pytest.raises(ValueError, match="strip_force_W must have one row per sample"):
        plot_frontal_snapshots(args[0], args[1], args[2].T, *args[3:], instants=[0.0])


# ----- every figure from a short real run
@pytest.fixture(scope="module")
def run():
    handles = build_diagram(Scenario(duration=0.06, control=False,
                                     initial=InitialCondition(velocity=[2.0, 0.0, 0.0])))
    result = simulate(handles)
    context = result.simulator.get_context()
    logs = {name: logger.FindLog(context) for name, logger in handles.loggers.items()}
    return handles, logs


def test_every_figure_renders_to_png_from_a_real_run(run, tmp_path):
    handles, logs = run
    times = logs["plant_state"].sample_times()
    body = handles.aerobat.body_history(logs["plant_state"].data())
    paths = {
        "top": tmp_path / "top_view.png", "states": tmp_path / "states.png",
        "frontal": tmp_path / "frontal.png", "wings": tmp_path / "wing_angles.png",
    }
    top = plot_top_view(times, body.p_WB, body.roll_pitch_yaw, path=paths["top"], every=0.02)
    plot_states(times, body.p_WB, body.roll_pitch_yaw, references=(times, 0 * times, np.radians(-10) + 0 * times),
                path=paths["states"])
    frontal = plot_frontal_snapshots(times, logs["strip_bound_vortex_W"].data().T, logs["strip_force_W"].data().T,
                                     body.p_WB, body.roll_pitch_yaw, np.linspace(0.0, 0.05, 8),
                                     path=paths["frontal"])
    plot_wing_angles(times, handles.aerobat.wing_angle_history(logs["plant_state"].data()),
                     logs["regulator_state"].data()[:6].T, path=paths["wings"])
    for path in paths.values():
        assert path.read_bytes()[:8] == PNG_SIGNATURE
    path_line = _line(top.axes[0], "body_path")
    np.testing.assert_array_equal(path_line.get_xdata(), body.p_WB[:, 0])
    np.testing.assert_array_equal(path_line.get_ydata(), body.p_WB[:, 1])
    # The frontal arrows of the real run: 16 strips per panel, drawn in the body frame of the plant's own
    # body pose at that sample (right = −y_B, up = z_B).
    quivers = [c for ax in frontal.axes for c in ax.collections if isinstance(c, Quiver)]
    assert len(quivers) == 8 and all(len(q.U) == 16 for q in quivers)
    plant = handles.aerobat.plant
    plant_context = plant.CreateDefaultContext()
    k = int(np.argmin(np.abs(times - 0.05)))
    plant.SetPositionsAndVelocities(plant_context, logs["plant_state"].data()[:, k])
    R_WB = plant.EvalBodyPoseInWorld(plant_context, handles.aerobat.body).rotation().matrix()
    f_B = logs["strip_force_W"].data()[:, k].reshape(16, 3) @ R_WB
    np.testing.assert_allclose(np.column_stack([quivers[-1].U, quivers[-1].V]),
                               np.column_stack([-f_B[:, 1], f_B[:, 2]]), atol=1e-9)
    assert np.abs(f_B).max() > 1e-3
    assert not list(tmp_path.glob(".*"))  # no temporary file left behind
