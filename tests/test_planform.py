"""The wing planform: strips derived by the group's rule against the reference's tables, the force points'
lever arms in the full plant, the membranes drawn from the same planform, and bad planforms named."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.math import SpatialVelocity
from pydrake.systems.framework import DiagramBuilder

from aerobat_drake.aero.indicial_aero import AeroConfig, add_indicial_aero
from aerobat_drake.config import ConfigError, load_typed, validate
from aerobat_drake.robot.kinematics import NOMINAL_REGULATOR_LENGTHS
from aerobat_drake.robot.model_file import ModelConfig, membrane_mesh_name, membrane_meshes
from aerobat_drake.robot.planform import SegmentPlanform, WingPlanform
from aerobat_drake.robot.plant import PlantConfig, add_aerobat

MM = 1e-3
# AEROBAT.md, "Aerodynamics" and "Wing layout and lift law as the group coded them" (rounded to 0.1 mm).
TABLE_SPANWISE = np.array([37.5, 62.5, 86.0, 108.0, 130.0, 152.0, 174.0, 196.0]) * MM
TABLE_CHORD = np.array([166.2, 180.4, 192.6, 165.0, 137.3, 109.7, 69.4, 23.1]) * MM
TABLE_FORWARD_DC = np.array([25.2, 28.2, 33.8, 51.6, 69.3, 87.1, 95.3, 99.1]) * MM
TABLE_REVERSED_DC = np.array([57.9, 62.0, 62.5, 30.9, -0.7, -32.2, -60.6, -87.5]) * MM
ROUNDING = 0.06 * MM


@pytest.mark.parametrize("layout, dc_x", [("forward", TABLE_FORWARD_DC), ("reversed", TABLE_REVERSED_DC)])
def test_strips_are_the_reference_tables(layout, dc_x):
    strips = WingPlanform(layout=layout).strips()
    assert strips.bone == ("humerus",) * 2 + ("radius",) * 6
    np.testing.assert_allclose(strips.spanwise_position, TABLE_SPANWISE, atol=1e-12)
    np.testing.assert_allclose(strips.width, [25 * MM] * 2 + [22 * MM] * 6, atol=1e-12)
    np.testing.assert_allclose(strips.chord, TABLE_CHORD, atol=ROUNDING)
    np.testing.assert_allclose(strips.force_point_forward, dc_x, atol=ROUNDING)
    assert WingPlanform(layout=layout).span == pytest.approx(0.414)


def test_force_point_rule_on_a_hand_computed_segment():
    """A trapezoid from (front 40, rear −60) mm at the root to (20, −20) mm at 100 mm, one strip at 50 mm:
    c = 30 − (−40) = 70 mm, dc_x = 30 − 70/4 = 12.5 mm forward; reversed: front 40, rear −30, dc_x = 22.5."""
    segment = SegmentPlanform(stations=[0.0, 100 * MM], front=[40 * MM, 20 * MM], rear=[-60 * MM, -20 * MM],
                              strips=1)
    for layout, expected in (("forward", 12.5 * MM), ("reversed", 22.5 * MM)):
        strips = WingPlanform(layout=layout, proximal=segment, distal=segment).strips()
        np.testing.assert_allclose(strips.chord, [70 * MM] * 2, rtol=1e-12)
        np.testing.assert_allclose(strips.force_point_forward, [expected] * 2, rtol=1e-12)
        np.testing.assert_allclose(strips.distance_along_bone, [50 * MM] * 2, rtol=1e-12)


@pytest.mark.parametrize("layout", ["forward", "reversed"])
def test_strip_forces_act_at_the_planform_points_and_give_their_lever_arms_moment(layout):
    """In the full plant at a flapping posture and a tumbling body state: each strip's point (the centre of
    its bound vortex) lies at body x = wing plane + dc_x, and the total aerodynamic moment about the
    plant's centre of mass is Σ (p_Q − p_cm) × f over the strips."""
    model = ModelConfig(planform=WingPlanform(layout=layout))
    builder = DiagramBuilder()
    aerobat = add_aerobat(builder, PlantConfig(model=model))
    aero = add_indicial_aero(builder, aerobat.plant, AeroConfig(), connect_forces=False, planform=model.planform)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant, plant_context = aerobat.plant, aerobat.plant.GetMyMutableContextFromRoot(context)
    aerobat.set_posture(plant_context, 0.3, np.tile(NOMINAL_REGULATOR_LENGTHS, 2), 62.8)
    X_WB = RigidTransform(RollPitchYaw(0.1, -0.2, 0.3), [0.0, 0.0, 1.0])
    aerobat.set_body_state(plant_context, X_WB, SpatialVelocity([0.5, -0.2, 0.1], [2.0, 0.3, -0.5]))
    aero_context = aero.GetMyContextFromRoot(context)
    ends = aero.get_bound_vortex_output_port().Eval(aero_context).reshape(-1, 2, 3)
    p_WQ = ends.mean(axis=1)
    p_BQ = (X_WB.inverse().multiply(p_WQ.T)).T
    expected_x = model.wing_plane_x + WingPlanform(layout=layout).strips().force_point_forward
    np.testing.assert_allclose(p_BQ[:, 0], np.tile(expected_x, 2), atol=1e-12)

    forces = aero.get_strip_force_output_port().Eval(aero_context).reshape(-1, 3)
    p_Wcm = plant.CalcCenterOfMassPositionInWorld(plant_context)
    moment_W = np.sum(np.cross(p_WQ - p_Wcm, forces), axis=0)
    moment_B = aero.get_total_moment_output_port().Eval(aero_context)
    assert np.linalg.norm(moment_W) > 1e-4
    np.testing.assert_allclose(moment_B, X_WB.rotation().inverse() @ moment_W, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("layout", ["forward", "reversed"])
def test_membrane_meshes_are_drawn_from_the_planform(layout):
    """The OBJ vertices (link frame, x chordwise) are the planform's edges: the same chordwise values."""
    planform = WingPlanform(layout=layout)
    meshes = membrane_meshes()
    for part, segment in (("proximal", planform.proximal), ("distal", planform.distal)):
        _, front, rear = planform.edges(segment)
        for side in ("left", "right"):
            text = meshes[membrane_mesh_name(side, part, layout)]
            vertices = np.array([[float(v) for v in line.split()[1:]] for line in text.splitlines()
                                 if line.startswith("v ")])[1:]  # the first vertex is the fan's centre
            np.testing.assert_allclose(np.sort(vertices[:, 0]), np.sort(np.unique(np.concatenate([front, rear]))),
                                       atol=1e-9)


def test_bad_planforms_are_named():
    with pytest.raises(ConfigError, match=r"model\.planform\.layout"):
        validate(ModelConfig(planform=WingPlanform(layout="sideways")), "model")
    with pytest.raises(ConfigError, match=r"planform\.distal\.front\[1\]"):
        validate(WingPlanform(distal=SegmentPlanform([0.0, 0.1], [0.05, -0.05], [0.0, 0.0], 2)), "planform")
    with pytest.raises(ConfigError, match=r"planform\.proximal\.stations"):
        validate(WingPlanform(proximal=SegmentPlanform([0.01, 0.05], [0.05, 0.05], [0.0, 0.0], 2)), "planform")
    with pytest.raises(ConfigError, match=r"scenario\.layout"):
        load_typed(WingPlanform, data="layout: 3\n")
