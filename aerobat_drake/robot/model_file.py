"""Writes the Aerobat SDFormat model (models/aerobat.sdf) from the reference geometry and masses.

The model is generated rather than hand-written because the right armwing is the exact mirror of the
left one and every joint location follows from the loop-closure geometry of kinematics.py; the committed
file is this module's output at the default `ModelConfig` (a test keeps them equal), so Drake's tools can
load it on its own. `scripts/generate_model.py` rewrites it.

Conventions (see plant.py): each link body L has its frame at its tree pivot with R_BL = RotX(s·θ_L),
s = +1 for the left wing and −1 for the right; a link-planar point (a, b) with chordwise offset x is
p_LQ = (x, s·a, b). Link poses in the file are written at the zero configuration (every joint at 0, loops
open); the loops are closed by `drake:ball_constraint`s at J4, J8 and J10.
"""


import dataclasses
import math
from pathlib import Path

import numpy as np

from aerobat_drake.config import ConfigError, check_length, check_positive, check_range
from aerobat_drake.robot.kinematics import REGULATOR_STROKES, ArmwingGeometry
from aerobat_drake.robot.planform import LAYOUTS, WingPlanform

_MM = 1e-3
SIDES = (("left", 1.0), ("right", -1.0))
"""The two armwings and their mirror signs s."""

MODELS_DIR = Path(__file__).parents[1] / "models"
HARD_STOP_MARGIN = 0.1 * _MM
"""How far beyond its stroke a regulator joint's hard stop lies, m."""
MODEL_URL = "package://aerobat_drake/aerobat.sdf"

@dataclasses.dataclass
class ModelConfig:
    """Masses (kg) and placement (m) of the model; defaults are the 24 g flight article of the reference."""

    wing_plane_x: float = -0.042
    """Body x of the armwings' plane (behind the CoM); it sets pitch trim. [S, conflicting sources]"""
    body_mass: float = 12.84e-3
    """Body including the small links of both wings; the small links are modelled as separate bodies and
    their mass (and the regulator sliders') is taken out of the body so that the total stays 23.67 g."""
    humerus_mass: float = 1.705e-3
    """Humerus with the proximal membrane, per wing."""
    radius_mass: float = 3.711e-3
    """Radius with the distal membrane, per wing."""
    crank_mass: float = 0.16e-3
    coupler_mass: float = 0.20e-3
    link4_mass: float = 0.19e-3
    link5_mass: float = 0.55e-3
    link6_mass: float = 0.18e-3
    slider_mass: float = 0.1e-3
    """Moving part of each regulator (three per wing), taken out of the body mass. [A] The reference gives no
    regulator mass; 0.1 g is the order of a micro linear actuator's carriage. It also sets how stiffly SAP
    can hold the slider at its set point (SAP regularises constraints by the effective mass they act on):
    with 0.01 g the sliders yield by tens of micrometres under the linkage loads."""
    body_inertia: list[float] = dataclasses.field(default_factory=lambda: [2.209e-4, 9.853e-5, 2.208e-4])
    """Principal moments of inertia of the body link about its centre of mass, about body x (roll), y (pitch)
    and z (yaw), kg·m². [S] The Aerobat group's 24 g model ("updated with mass property"); the 25 × 40 mm
    cylinder of the body's mass that this model used before, about [4.0e-6, 3.7e-6, 3.7e-6], is 26× smaller
    in pitch, and with it the flapping alone swings the body by ±21° per cycle."""
    body_center_of_mass: list[float] = dataclasses.field(default_factory=lambda: [0.0, 0.0, 0.0])
    """p_BBcm, where the body link's centre of mass lies in B, m. B is defined at it (the default, zero); a
    scenario's model error (`ModelErrorConfig.center_of_mass_offset`) moves it."""
    planform: WingPlanform = dataclasses.field(default_factory=WingPlanform)
    """The wings' membrane planform: the aerodynamic strips and the membranes drawn in the model."""

    def validate(self, path: str) -> None:
        check_range(f"{path}.wing_plane_x", self.wing_plane_x, -0.1, 0.1)
        check_length(f"{path}.body_inertia", self.body_inertia, 3)
        check_length(f"{path}.body_center_of_mass", self.body_center_of_mass, 3)
        for k, moment in enumerate(self.body_inertia):
            check_positive(f"{path}.body_inertia[{k}]", moment)
        ixx, iyy, izz = self.body_inertia
        if not (ixx <= iyy + izz and iyy <= izz + ixx and izz <= ixx + iyy):
            raise ConfigError(f"{path}.body_inertia = {self.body_inertia!r} is invalid: principal moments must "
                              "satisfy the triangle inequality (each at most the sum of the other two)")
        for name in ("body_mass", "humerus_mass", "radius_mass", "crank_mass", "coupler_mass", "link4_mass",
                     "link5_mass", "link6_mass", "slider_mass"):
            check_positive(f"{path}.{name}", getattr(self, name))
        check_positive(f"{path}.body_mass (after the small links and sliders are taken out)",
                       self.lumped_body_mass)

    @property
    def small_links_mass(self) -> float:
        """Crank, coupler, links 4–6 and the three sliders of one wing, kg."""
        return (self.crank_mass + self.coupler_mass + self.link4_mass + self.link5_mass + self.link6_mass
                + 3 * self.slider_mass)

    @property
    def lumped_body_mass(self) -> float:
        """Mass of the body link itself once the small links are separate bodies, kg."""
        return self.body_mass - 2 * self.small_links_mass

    @property
    def total_mass(self) -> float:
        """Whole robot, kg."""
        return self.body_mass + 2 * (self.humerus_mass + self.radius_mass)


def _planar(s: float, a: float, b: float, x: float = 0.0) -> np.ndarray:
    """A link-planar point (a, b) with chordwise offset x, in the link's 3-D frame."""
    return np.array([x, s * a, b])


def _rot2(angle: float) -> np.ndarray:
    c, si = math.cos(angle), math.sin(angle)
    return np.array([[c, -si], [si, c]])


def _vec(v) -> str:
    return " ".join(f"{float(c):.9g}" for c in v)


def _inertia_xml(mass: float, p_com, ixx: float, iyy: float, izz: float) -> str:
    return (f"      <inertial>\n        <pose>{_vec(p_com)} 0 0 0</pose>\n        <mass>{mass:.9g}</mass>\n"
            f"        <inertia><ixx>{ixx:.6e}</ixx><iyy>{iyy:.6e}</iyy><izz>{izz:.6e}</izz>"
            f"<ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia>\n      </inertial>\n")


def _rod_inertia(mass: float, length: float, radius: float = 1.0 * _MM):
    """(Ixx, Iyy, Izz) of a rod along the link's span axis (3-D y), about its centre."""
    transverse = mass * (3 * radius**2 + length**2) / 12
    return transverse, mass * radius**2 / 2, transverse


def _plate_inertia(mass: float, span: float, chord: float, thickness: float = 0.5 * _MM):
    """(Ixx, Iyy, Izz) of a plate with its span along 3-D y and its chord along x, about its centre."""
    return (mass * (span**2 + thickness**2) / 12, mass * (chord**2 + thickness**2) / 12,
            mass * (span**2 + chord**2) / 12)


def _bone_visual(name: str, start, end, radius: float, rgba: str) -> str:
    """A cylinder from `start` to `end` (link-frame points)."""
    start, end = np.asarray(start), np.asarray(end)
    axis = end - start
    length = float(np.linalg.norm(axis))
    centre = (start + end) / 2
    # SDF cylinders lie along their z axis; roll about x brings z onto the (y, z)-plane direction.
    roll = math.atan2(-axis[1], axis[2])
    return (f"      <visual name='{name}'>\n        <pose>{_vec(centre)} {roll:.9g} 0 0</pose>\n"
            f"        <geometry><cylinder><radius>{radius:.6g}</radius><length>{length:.9g}</length>"
            f"</cylinder></geometry>\n        <material><diffuse>{rgba}</diffuse></material>\n      </visual>\n")


def _link(name: str, pose_m, inertial: str, visuals: str) -> str:
    return f"    <link name='{name}'>\n      <pose>{_vec(pose_m)} 0 0 0</pose>\n{inertial}{visuals}    </link>\n"


def _joint(name: str, kind: str, parent: str, child: str, axis, limits: tuple[float, float] | None = None,
           actuated: bool = False) -> str:
    """A joint; Drake's parser gives it an actuator unless its effort limit is 0 (passive)."""
    limit = "" if limits is None else f"<lower>{limits[0]:.9g}</lower><upper>{limits[1]:.9g}</upper>"
    limit = f"<limit>{limit}{'' if actuated else '<effort>0</effort>'}</limit>"
    return (f"    <joint name='{name}' type='{kind}'>\n      <parent>{parent}</parent>\n      <child>{child}</child>\n"
            f"      <axis><xyz>{_vec(axis)}</xyz>{limit}</axis>\n    </joint>\n")


@dataclasses.dataclass(frozen=True)
class LoopClosure:
    """A ball constraint closing a loop: point P of body A coincides with point Q of body B (m, in A, B)."""

    name: str
    body_a: str
    p_AP: tuple[float, float, float]
    body_b: str
    p_BQ: tuple[float, float, float]


def loop_closures(config: ModelConfig, geometry: ArmwingGeometry = ArmwingGeometry()) -> list[LoopClosure]:
    """The six loop closures, J4 (coupler–lever), J8 (link 5–body at P8) and J10 (link 6–radius) per wing."""
    g = geometry
    closures = []
    for side, s in SIDES:
        n = f"{side}_"
        closures += [
            LoopClosure(n + "J4", n + "coupler", tuple(_planar(s, g.l2a, 0)), n + "l3b_slider", (0.0, 0.0, 0.0)),
            LoopClosure(n + "J8", n + "link5", (0.0, 0.0, 0.0), "body", tuple(_planar(s, *g.p8, config.wing_plane_x))),
            LoopClosure(n + "J10", n + "link6", tuple(_planar(s, g.l6, 0)), n + "radius", tuple(_planar(s, g.l7b, g.l7c))),
        ]
    return closures


def _ball(closure: LoopClosure) -> str:
    return (f"    <!-- loop closure {closure.name} -->\n    <drake:ball_constraint>\n"
            f"      <drake:ball_constraint_body_A>{closure.body_a}</drake:ball_constraint_body_A>\n"
            f"      <drake:ball_constraint_body_B>{closure.body_b}</drake:ball_constraint_body_B>\n"
            f"      <drake:ball_constraint_p_AP>{_vec(closure.p_AP)}</drake:ball_constraint_p_AP>\n"
            f"      <drake:ball_constraint_p_BQ>{_vec(closure.p_BQ)}</drake:ball_constraint_p_BQ>\n"
            "    </drake:ball_constraint>\n")


def membrane_obj(outline, s: float) -> str:
    """A two-sided triangle fan of the (planar) outline as Wavefront OBJ text, in the link's 3-D frame."""
    lines = ["# Aerobat membrane, generated by aerobat_drake.robot.model_file"]
    vertices = [_planar(s, a, b, x) for x, a, b in outline]
    centre = np.mean(vertices, axis=0)
    normal = np.cross(vertices[1] - centre, vertices[len(vertices) // 2] - centre)
    normal /= np.linalg.norm(normal)
    for v in [centre] + vertices:
        lines.append(f"v {_vec(v)}")
    lines.append(f"vn {_vec(normal)}")
    lines.append(f"vn {_vec(-normal)}")
    n = len(vertices)
    for i in range(n):
        j, k = 2 + i, 2 + (i + 1) % n
        lines.append(f"f 1//1 {j}//1 {k}//1")
        lines.append(f"f 1//2 {k}//2 {j}//2")
    return "\n".join(lines) + "\n"


def membrane_outlines(planform: WingPlanform, geometry: ArmwingGeometry = ArmwingGeometry()) -> dict[str, list]:
    """{"proximal", "distal"}: the membrane polygons as (x, a, b) link-planar vertices (m) in the humerus and
    radius frames: the planform's outline (planform.py) with its spanwise coordinate laid along the bone
    (the humerus's bone line P5→P6 from the shoulder, the radius's planar (1, 0) from the elbow)."""
    bones = {"proximal": (planform.proximal, geometry.elbow_offset / np.linalg.norm(geometry.elbow_offset)),
             "distal": (planform.distal, np.array([1.0, 0.0]))}
    return {part: [(x, *(y * direction)) for x, y in planform.outline(segment)]
            for part, (segment, direction) in bones.items()}


def membrane_mesh_name(side: str, part: str, layout: str) -> str:
    """File name of a membrane mesh in models/meshes, e.g. "left_distal_membrane_reversed.obj"."""
    return f"{side}_{part}_membrane_{layout}.obj"


def membrane_meshes(geometry: ArmwingGeometry = ArmwingGeometry()) -> dict[str, str]:
    """OBJ texts of both layouts' membranes (of the default segments), keyed by `membrane_mesh_name`."""
    meshes = {}
    for layout in LAYOUTS:
        outlines = membrane_outlines(WingPlanform(layout=layout), geometry)
        for side, s in SIDES:
            for part, outline in outlines.items():
                meshes[membrane_mesh_name(side, part, layout)] = membrane_obj(outline, s)
    return meshes


def aerobat_sdf(config: ModelConfig = ModelConfig(), geometry: ArmwingGeometry = ArmwingGeometry()) -> str:
    """The SDFormat text of the whole robot."""
    g, c = geometry, config
    out = ["<?xml version='1.0'?>\n",
           "<!-- Generated by aerobat_drake.robot.model_file (scripts/generate_model.py); do not edit by hand. -->\n",
           "<sdf version='1.9' xmlns:drake='http://drake.mit.edu'>\n  <model name='aerobat'>\n"]
    # Body: drawn as a cylinder r = 25 mm, 40 mm long about x with a head; its inertia is the config's.
    r, length = 25 * _MM, 40 * _MM
    body_visual = ("      <visual name='fuselage'>\n        <pose>0 0 0 0 1.5707963267949 0</pose>\n"
                   f"        <geometry><cylinder><radius>{r}</radius><length>{length}</length></cylinder></geometry>\n"
                   "        <material><diffuse>0.35 0.3 0.28 1</diffuse></material>\n      </visual>\n"
                   "      <visual name='head'>\n        <pose>0.028 0 0.004 0 0 0</pose>\n"
                   "        <geometry><sphere><radius>0.014</radius></sphere></geometry>\n"
                   "        <material><diffuse>0.3 0.25 0.22 1</diffuse></material>\n      </visual>\n")
    out.append(_link("body", (0, 0, 0), _inertia_xml(c.lumped_body_mass, c.body_center_of_mass, *c.body_inertia), body_visual))
    bone, link_rgba, membrane_rgba = "0.85 0.85 0.8 1", "0.55 0.55 0.6 1", "0.2 0.15 0.15 0.85"
    xw = c.wing_plane_x
    for side, s in SIDES:
        def at(a, b, origin=np.zeros(3), x=0.0):
            return origin + _planar(s, a, b, x)

        p1 = at(*g.p1, x=xw)
        p5 = at(*g.p5, x=xw)
        # Zero configuration: every link at planar angle 0, sliders at their pins.
        p2 = p1 + _planar(s, g.l1, 0)
        p_link4 = p2 + _planar(s, g.l2b, g.l2c)
        p_pin5 = p_link4 + _planar(s, g.l4, 0)
        p_link6 = p_pin5 + _planar(s, g.l5c, g.l5d)
        p6 = p5 + _planar(s, *g.elbow_offset)
        lever_origin_planar = _rot2(-g.alpha3) @ [0.0, g.l3c]
        p_lever = p5 + _planar(s, *lever_origin_planar)
        n = f"{side}_"
        rods = (("crank", p1, c.crank_mass, g.l1, (g.l1, 0)),
                ("coupler", p2, c.coupler_mass, g.l2a, (g.l2a, 0)),
                ("link4", p_link4, c.link4_mass, g.l4, (g.l4, 0)),
                ("link6", p_link6, c.link6_mass, g.l6, (g.l6, 0)))
        for name, origin, mass, rod_length, end in rods:
            ixx, iyy, izz = _rod_inertia(mass, rod_length)
            out.append(_link(n + name, origin, _inertia_xml(mass, _planar(s, rod_length / 2, 0), ixx, iyy, izz),
                             _bone_visual("rod", (0, 0, 0), _planar(s, *end), 0.8 * _MM, link_rgba)))
        # Link 5 (the lever about P8): pins at (−L5a, L5b) (nominal) and (L5c, L5d); its CoM midway.
        l5a0, l5b0 = REGULATOR_STROKES[1].nominal, REGULATOR_STROKES[2].nominal
        pin_a, pin_c = np.array([-l5a0, l5b0]), np.array([g.l5c, g.l5d])
        ixx, iyy, izz = _rod_inertia(c.link5_mass, float(np.linalg.norm(pin_c - pin_a)))
        out.append(_link(n + "link5", p_pin5, _inertia_xml(c.link5_mass, _planar(s, *(pin_a + pin_c) / 2), ixx, iyy, izz),
                         _bone_visual("lever", _planar(s, *pin_a), _planar(s, *pin_c), 0.8 * _MM, link_rgba)))
        slider = _inertia_xml(c.slider_mass, (0, 0, 0), *(_rod_inertia(c.slider_mass, 2 * _MM)))
        slider_visual = ("      <visual name='slider'>\n        <geometry><sphere><radius>0.0012</radius></sphere>"
                         "</geometry>\n        <material><diffuse>0.9 0.45 0.1 1</diffuse></material>\n      </visual>\n")
        for name, origin in (("l5a_slider", p_pin5), ("l5b_slider", p_pin5), ("l3b_slider", p_lever)):
            out.append(_link(n + name, origin, slider, slider_visual))
        meshes = {part: f"package://aerobat_drake/meshes/{membrane_mesh_name(side, part, c.planform.layout)}"
                  for part in ("proximal", "distal")}

        def membrane(part):
            return (f"      <visual name='{part}_membrane'>\n        <geometry><mesh><uri>{meshes[part]}</uri></mesh>"
                    f"</geometry>\n        <material><diffuse>{membrane_rgba}</diffuse></material>\n      </visual>\n")

        ixx, iyy, izz = _plate_inertia(c.humerus_mass, 50 * _MM, 70 * _MM)
        out.append(_link(n + "humerus", p5,
                         _inertia_xml(c.humerus_mass, _planar(s, 23.447 * _MM, 5.796 * _MM), ixx, iyy, izz),
                         _bone_visual("bone", (0, 0, 0), _planar(s, *g.elbow_offset), 1.5 * _MM, bone)
                         + _bone_visual("lever", (0, 0, 0), _planar(s, *(_rot2(-g.alpha3) @ [-REGULATOR_STROKES[0].nominal, g.l3c])),
                                        1.0 * _MM, bone)
                         + membrane("proximal")))
        ixx, iyy, izz = _plate_inertia(c.radius_mass, 130 * _MM, 70 * _MM)
        out.append(_link(n + "radius", p6, _inertia_xml(c.radius_mass, _planar(s, 45 * _MM, 0), ixx, iyy, izz),
                         _bone_visual("bone", _planar(s, g.l7b, g.l7c), _planar(s, 90 * _MM, 0), 1.2 * _MM, bone)
                         + _bone_visual("strut", (0, 0, 0), _planar(s, g.l7b, g.l7c), 1.0 * _MM, bone)
                         + membrane("distal")))
        x_axis = (s, 0, 0)  # positive joint angle = positive planar rotation of this wing
        # Hard stops just outside each regulator's stroke: a backstop that the servo (which clamps its
        # command to the stroke) never reaches, so that it does not fight the servo at the stroke ends.
        strokes = {st.name: (st.minimum - HARD_STOP_MARGIN, st.maximum + HARD_STOP_MARGIN) for st in REGULATOR_STROKES}
        out.append(_joint(n + "crank_joint", "revolute", "body", n + "crank", x_axis, actuated=True))
        out.append(_joint(n + "coupler_joint", "revolute", n + "crank", n + "coupler", x_axis))
        out.append(_joint(n + "link4_joint", "revolute", n + "coupler", n + "link4", x_axis))
        out.append(_joint(n + "link5_joint", "revolute", n + "link4", n + "l5a_slider", x_axis))
        out.append(_joint(n + "l5a", "prismatic", n + "l5a_slider", n + "l5b_slider", (0, s, 0), strokes["l5a"], actuated=True))
        out.append(_joint(n + "l5b", "prismatic", n + "l5b_slider", n + "link5", (0, 0, -1), strokes["l5b"], actuated=True))
        out.append(_joint(n + "link6_joint", "revolute", n + "link5", n + "link6", x_axis))
        out.append(_joint(n + "shoulder", "revolute", "body", n + "humerus", x_axis))
        out.append(_joint(n + "elbow", "revolute", n + "humerus", n + "radius", x_axis))
        # The L3b slider moves along the humerus lever, planar direction R(−α3)(−1, 0) in the humerus.
        lever_axis = _rot2(-g.alpha3) @ [-1.0, 0.0]
        out.append(_joint(n + "l3b", "prismatic", n + "humerus", n + "l3b_slider", _planar(s, *lever_axis), strokes["l3b"],
                          actuated=True))
    out += [_ball(closure) for closure in loop_closures(c, g)]
    out.append("  </model>\n</sdf>\n")
    return "".join(out)


def write_model_files(directory: Path = MODELS_DIR, config: ModelConfig = ModelConfig()) -> list[Path]:
    """Writes aerobat.sdf and the membrane meshes into `directory`; returns the paths written."""
    written = [directory / "aerobat.sdf"]
    written[0].write_text(aerobat_sdf(config))
    (directory / "meshes").mkdir(exist_ok=True)
    for name, text in membrane_meshes().items():
        path = directory / "meshes" / name
        path.write_text(text)
        written.append(path)
    return written
