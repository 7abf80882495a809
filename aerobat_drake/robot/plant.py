"""Σ_Full: the Aerobat as a discrete MultibodyPlant (SAP) with loop-closed armwings.

The model (models/aerobat.sdf, written by model_file.py) is a free-floating body and two mirror-image
armwings. Each armwing is a tree — body–crank–coupler–link 4–link 5–link 6 and body–humerus–radius —
whose three loops are closed by ball constraints at J4, J8 and J10 (the paper's holonomic constraint
y1 = h1(x)). Ball constraints need SAP, so the plant is discrete. Inside the links, prismatic joints carry
the regulators: their positions *are* the lengths L3b, L5a, L5b in metres, so a regulator really changes
the linkage geometry.

Eight actuators are PD-controlled by the plant itself (SAP treats the PD terms implicitly, so stiff gains
are stable): the two cranks, driven by the generator's desired crank state, and the six regulator joints,
which follow the regulator servos' lengths and rates. `desired_state_from_commands` maps
[crank angles (2), crank rates (2)] and [lengths (6), rates (6)] onto the plant's desired-state port.

Frames: world W z up; body B at the body's centre of mass, x forward, y left, z up. Each wing link L has
its frame at its pivot with R_BL = RotX(s·θ_L), s = +1 left and −1 right, θ_L its absolute planar angle
from kinematics.py; a link-planar point (a, b) with chordwise offset x is p_LQ = (x, s·a, b).
"""


import dataclasses
import math
import typing

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.math import SpatialVelocity
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import (
    FixedOffsetFrame,
    JointActuatorIndex,
    PdControllerGains,
    RevoluteJoint,
    SpatialInertia,
    UnitInertia,
)
from pydrake.systems.framework import Context, DiagramBuilder

from aerobat_drake.config import check_choice, check_length, check_positive, check_range, validate
from aerobat_drake.robot.kinematics import NOMINAL_REGULATOR_LENGTHS, ArmwingGeometry, armwing_rates, solve_armwing
from aerobat_drake.robot.model_file import MODEL_URL, MODELS_DIR, SIDES, ModelConfig, aerobat_sdf, loop_closures

REGULATOR_NAMES = tuple(f"{side}_{name}" for side, _ in SIDES for name in ("l3b", "l5a", "l5b"))
"""The six regulators in the order used by every port of this package."""
CRANK_JOINTS = tuple(f"{side}_crank_joint" for side, _ in SIDES)
WING_BODIES = tuple(f"{side}_{part}" for side, _ in SIDES for part in ("humerus", "radius"))
"""The bodies that carry membrane (and aerodynamic strips)."""
MOUNTS = ("free", "welded", "roll_gimbal", "pitch_gimbal", "two_axis_gimbal")
"""Choices of `PlantConfig.mount`."""


@dataclasses.dataclass
class PlantConfig:
    """Σ_Full: the multibody plant and its built-in actuator servos."""

    time_step: float = 1e-4
    """Discrete step of the plant, s (the paper's integration step)."""
    mount: str = "free"
    """How the body is held: "free" (free flight), "welded" to the world (bench tests of the linkage), or on
    a wind-tunnel test stand with the body's centre of mass fixed: "roll_gimbal" (a revolute joint about
    the body's own x axis, held at `gimbal_pitch`; only roll is free), "pitch_gimbal" (a revolute joint
    about the world's y axis; only pitch is free) or "two_axis_gimbal" (pitch about the world's y axis,
    then roll about the body's x axis, through a light gimbal ring; roll and pitch free, yaw held at 0)."""
    gimbal_pitch: float = math.radians(-10.0)
    """Pitch of the roll gimbal's axis, rad (Drake RollPitchYaw: −10° is 10° nose up, the paper's reference)."""
    gimbal_pivot_B: typing.Optional[list[float]] = None
    """Where a stand's gimbal holds the body: the pivot's position in B, m. Default (None): the robot's
    centre of mass, averaged over a crank cycle at the nominal regulator lengths (about 25 mm behind and
    8 mm below the body's own centre of mass), so that the weight makes no mean moment about the pivot,
    as on a wind-tunnel balance mounted at the centre of mass."""
    gimbal_ring_mass: float = 1e-4
    """Mass of the two-axis gimbal's ring (between its pitch and roll joints), kg: light against the robot's
    24 g, but not zero (a massless body between two joints would make the mass matrix singular)."""
    gravity: float = 9.81
    """Magnitude of gravity along −z of W, m/s²."""
    model: ModelConfig = dataclasses.field(default_factory=ModelConfig)
    crank_kp: float = 50.0
    """Stiffness of the crank motor's position loop, N·m/rad."""
    crank_kd: float = 0.05
    """Damping of the crank motor's position loop, N·m·s/rad."""
    regulator_kp: float = 1.0e8
    """Stiffness with which a regulator joint follows its servo's length, N/m."""
    regulator_kd: float = 1.0e3
    """Damping with which a regulator joint follows its servo's rate, N·s/m."""

    def validate(self, path: str) -> None:
        check_positive(f"{path}.time_step", self.time_step)
        check_range(f"{path}.time_step", self.time_step, 1e-6, 1e-2)
        check_range(f"{path}.gravity", self.gravity, 0.0, 100.0)
        check_choice(f"{path}.mount", self.mount, MOUNTS)
        check_range(f"{path}.gimbal_pitch", self.gimbal_pitch, -math.pi / 2, math.pi / 2)
        for name in ("crank_kp", "crank_kd", "regulator_kp", "regulator_kd", "gimbal_ring_mass"):
            check_positive(f"{path}.{name}", getattr(self, name))
        if self.gimbal_pivot_B is not None:
            check_length(f"{path}.gimbal_pivot_B", self.gimbal_pivot_B, 3)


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


@dataclasses.dataclass
class AerobatPlant:
    """Handles to the Aerobat's plant inside a diagram, and helpers that read or set its state."""

    plant: MultibodyPlant
    scene_graph: object
    model_instance: object
    config: PlantConfig
    geometry: ArmwingGeometry

    @property
    def body(self):
        """The free (or welded) body, frame B at its centre of mass."""
        return self.plant.GetBodyByName("body", self.model_instance)

    def joint(self, name: str):
        return self.plant.GetJointByName(name, self.model_instance)

    def set_posture(self, plant_context: Context, crank_angle: float, regulator_lengths, crank_rate: float = 0.0,
                    regulator_rates=np.zeros(6)) -> None:
        """Sets every wing joint to the assembled linkage (positions and velocities that satisfy the loop
        constraints), from the crank angle θ1 (rad), its rate (rad/s) and the six regulator lengths (m)
        and rates (m/s), both wings the same crank angle."""
        regulator_lengths = np.asarray(regulator_lengths, dtype=float)
        regulator_rates = np.asarray(regulator_rates, dtype=float)
        q, v = self.plant.GetPositions(plant_context), self.plant.GetVelocities(plant_context)
        for k, (side, _) in enumerate(SIDES):
            lengths, rates = regulator_lengths[3 * k:3 * k + 3], regulator_rates[3 * k:3 * k + 3]
            pose = solve_armwing(crank_angle, *lengths, geometry=self.geometry)
            t2, t3, t5, t6, t8, t9 = pose.unknowns
            d2, d3, d5, d6, d8, d9 = armwing_rates(pose, crank_rate, rates, self.geometry)
            joint_values = {
                "crank_joint": (crank_angle, crank_rate),
                "coupler_joint": (t2 - crank_angle, d2 - crank_rate),
                "link4_joint": (t3 - t2, d3 - d2),
                "link5_joint": (t8 - t3, d8 - d3),
                "link6_joint": (t9 - t8, d9 - d8),
                "shoulder": (t5, d5),
                "elbow": (t6 - t5, d6 - d5),
                "l3b": (lengths[0], rates[0]),
                "l5a": (lengths[1], rates[1]),
                "l5b": (lengths[2], rates[2]),
            }
            for name, (position, velocity) in joint_values.items():
                joint = self.joint(f"{side}_{name}")
                q[joint.position_start()] = position
                v[joint.velocity_start()] = velocity
        self.plant.SetPositions(plant_context, q)
        self.plant.SetVelocities(plant_context, v)

    def set_body_state(self, plant_context: Context, X_WB: RigidTransform, V_WB: SpatialVelocity) -> None:
        """Sets the body's pose and spatial velocity (in W) as far as its mount allows: all of it for a free
        body, the gimbals' angles and rates on a stand (roll about the body's x axis, pitch about the world's
        y axis; of a two-axis stand's state, the part that R_WB = Ry(pitch) Rx(roll) can hold), nothing if
        welded."""
        if self.config.mount == "free":
            self.plant.SetFreeBodyPose(plant_context, self.body, X_WB)
            self.plant.SetFreeBodySpatialVelocity(plant_context, self.body, V_WB)
        elif self.config.mount != "welded":
            rpy = RollPitchYaw(X_WB.rotation())
            w_B = X_WB.rotation().inverse() @ V_WB.rotational()
            w_W = np.asarray(V_WB.rotational())
            if self.config.mount == "roll_gimbal":
                joints = [("roll_gimbal", rpy.roll_angle(), w_B[0])]
            elif self.config.mount == "pitch_gimbal":
                joints = [("pitch_gimbal", rpy.pitch_angle(), w_W[1])]
            else:  # R_WB = Ry(pitch) Rx(roll): ω_W = pitch rate ŷ_W + roll rate x̂_B
                joints = [("pitch_gimbal", rpy.pitch_angle(), w_W[1]), ("roll_gimbal", rpy.roll_angle(), w_B[0])]
            for name, angle, rate in joints:
                joint = self.plant.GetJointByName(name)
                joint.set_angle(plant_context, angle)
                joint.set_angular_rate(plant_context, float(rate))

    def position_indices(self, names) -> list[int]:
        """Indices of the named joints' positions in the plant's q (and in its logged state)."""
        return [self.joint(n).position_start() for n in names]

    def joint_positions(self, plant_context: Context, names) -> np.ndarray:
        """Positions of the named joints (rad or m)."""
        return self.plant.GetPositions(plant_context)[self.position_indices(names)]

    def shoulder_and_elbow(self, plant_context: Context) -> np.ndarray:
        """[left shoulder θ5, left elbow θ6 − θ5, right shoulder, right elbow], rad."""
        return self.joint_positions(plant_context, [f"{side}_{j}" for side, _ in SIDES for j in ("shoulder", "elbow")])

    def loop_closure_gaps(self, plant_context: Context) -> np.ndarray:
        """Distance between the two points of each loop closure (left J4, J8, J10, right ...), m."""
        gaps = []
        for closure in loop_closures(self.config.model, self.geometry):
            frame_a = self.plant.GetBodyByName(closure.body_a, self.model_instance).body_frame()
            frame_b = self.plant.GetBodyByName(closure.body_b, self.model_instance).body_frame()
            p_WP = self.plant.CalcPointsPositions(plant_context, frame_a, np.array(closure.p_AP), self.plant.world_frame())
            p_WQ = self.plant.CalcPointsPositions(plant_context, frame_b, np.array(closure.p_BQ), self.plant.world_frame())
            gaps.append(float(np.linalg.norm(p_WP - p_WQ)))
        return np.array(gaps)

    def crank_torques_from_actuation(self) -> np.ndarray:
        """Matrix S with [left, right] crank torques (N·m) = S · the plant's net actuation (its PD-controlled
        actuators' efforts, in actuator order)."""
        actuated = [self.plant.get_joint_actuator(i).joint().name() for i in self.plant.GetJointActuatorIndices(self.model_instance)]
        S = np.zeros((len(CRANK_JOINTS), len(actuated)))
        for row, name in enumerate(CRANK_JOINTS):
            S[row, actuated.index(name)] = 1.0
        return S

    def crank_rates_from_state(self) -> np.ndarray:
        """Matrix V with [left, right] crank rates (rad/s) = V · the plant's state [q; v]."""
        V = np.zeros((len(CRANK_JOINTS), self.plant.num_multibody_states()))
        for row, name in enumerate(CRANK_JOINTS):
            V[row, self.plant.num_positions() + self.joint(name).velocity_start()] = 1.0
        return V

    def desired_state_from_commands(self) -> np.ndarray:
        """Matrix P with x_desired = P · [crank angles (2), crank rates (2), lengths (6), rates (6)].

        x_desired is the plant's desired-state port of the model instance: the positions then the
        velocities of the PD-controlled actuators, in actuator order.
        """
        actuated = [self.plant.get_joint_actuator(i).joint().name() for i in self.plant.GetJointActuatorIndices(self.model_instance)]
        n_crank, n_reg = len(CRANK_JOINTS), len(REGULATOR_NAMES)
        column_of = {}
        for k, name in enumerate(CRANK_JOINTS):
            column_of[name] = (k, n_crank + k)
        for k, name in enumerate(REGULATOR_NAMES):
            column_of[name] = (2 * n_crank + k, 2 * n_crank + n_reg + k)
        n = len(actuated)
        P = np.zeros((2 * n, 2 * (n_crank + n_reg)))
        for row, name in enumerate(actuated):
            position_column, velocity_column = column_of[name]
            P[row, position_column] = 1.0
            P[n + row, velocity_column] = 1.0
        return P

    def body_history(self, plant_state: np.ndarray) -> BodyHistory:
        """The body's pose and velocity per logged sample, from the plant's logged state (columns); any mount."""
        plant, body = self.plant, self.body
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

    def wing_angle_history(self, plant_state: np.ndarray) -> np.ndarray:
        """[left shoulder, left elbow, right shoulder, right elbow] per logged sample (rows), rad.

        `plant_state` is the plant's logged state, one column per sample.
        """
        names = [f"{side}_{joint}" for side, _ in SIDES for joint in ("shoulder", "elbow")]
        return plant_state[self.position_indices(names)].T

    def max_loop_closure_gap(self, plant_state: np.ndarray) -> float:
        """Largest distance between the two points of any loop closure over the logged samples, m."""
        plant = self.plant
        context = plant.CreateDefaultContext()
        n_q = plant.num_positions()
        worst = 0.0
        for x in plant_state.T:
            plant.SetPositions(context, x[:n_q])
            worst = max(worst, float(self.loop_closure_gaps(context).max()))
        return worst


def mean_center_of_mass_B(model: ModelConfig = ModelConfig(), geometry: ArmwingGeometry = ArmwingGeometry(),
                          samples: int = 36) -> list[float]:
    """The robot's centre of mass in B (m), averaged over a crank cycle at the nominal regulator lengths."""
    aerobat = add_aerobat(DiagramBuilder(), PlantConfig(mount="welded", model=model), geometry)
    plant, context = aerobat.plant, aerobat.plant.CreateDefaultContext()
    total = np.zeros(3)
    for angle in np.linspace(0.0, 2 * math.pi, samples, endpoint=False):
        aerobat.set_posture(context, angle, np.tile(NOMINAL_REGULATOR_LENGTHS, 2))
        total += plant.CalcCenterOfMassPositionInWorld(context)
    return [float(v) for v in total / samples]


def add_aerobat(builder: DiagramBuilder, config: PlantConfig = PlantConfig(),
                geometry: ArmwingGeometry = ArmwingGeometry()) -> AerobatPlant:
    """Adds the Aerobat's MultibodyPlant (discrete, SAP) and a SceneGraph to `builder`; finalizes it."""
    validate(config, "plant")
    # Live (not sampled) output ports: the step is then a plain discrete update, cheaper than the sampled
    # ports' unrestricted update that also stores the step's results; the ports used here (state, body
    # poses and velocities) depend on the state alone either way.
    plant, scene_graph = AddMultibodyPlant(
        MultibodyPlantConfig(time_step=config.time_step, discrete_contact_approximation="sap",
                             use_sampled_output_ports=False), builder)
    plant.set_name("aerobat_plant")
    parser = Parser(plant)
    parser.package_map().AddPackageXml(str(MODELS_DIR / "package.xml"))
    if config.model == ModelConfig() and geometry == ArmwingGeometry():
        (model_instance,) = parser.AddModels(url=MODEL_URL)
    else:
        (model_instance,) = parser.AddModelsFromString(aerobat_sdf(config.model, geometry), "sdf")
    plant.mutable_gravity_field().set_gravity_vector([0.0, 0.0, -config.gravity])
    body = plant.GetBodyByName("body", model_instance)
    if config.mount.endswith("gimbal"):
        pivot = mean_center_of_mass_B(config.model, geometry) if config.gimbal_pivot_B is None else config.gimbal_pivot_B
        body_pivot = plant.AddFrame(FixedOffsetFrame("gimbal_pivot", body.body_frame(), RigidTransform(np.asarray(pivot))))
    if config.mount == "welded":
        plant.WeldFrames(plant.world_frame(), body.body_frame())
    elif config.mount == "roll_gimbal":
        gimbal = plant.AddFrame(FixedOffsetFrame("gimbal_mount", plant.world_frame(),
                                                 RigidTransform(RotationMatrix.MakeYRotation(config.gimbal_pitch))))
        plant.AddJoint(RevoluteJoint("roll_gimbal", gimbal, body_pivot, [1.0, 0.0, 0.0]))
    elif config.mount == "pitch_gimbal":
        plant.AddJoint(RevoluteJoint("pitch_gimbal", plant.world_frame(), body_pivot, [0.0, 1.0, 0.0]))
    elif config.mount == "two_axis_gimbal":
        m = config.gimbal_ring_mass
        ring = plant.AddRigidBody("gimbal_ring", model_instance, SpatialInertia(m, np.zeros(3), UnitInertia.SolidSphere(0.01)))
        plant.AddJoint(RevoluteJoint("pitch_gimbal", plant.world_frame(), ring.body_frame(), [0.0, 1.0, 0.0]))
        plant.AddJoint(RevoluteJoint("roll_gimbal", ring.body_frame(), body_pivot, [1.0, 0.0, 0.0]))
    # (GetJointActuatorIndices(model_instance) is empty before Finalize, so walk all actuators.)
    for index in range(plant.num_actuators()):
        actuator = plant.get_mutable_joint_actuator(JointActuatorIndex(index))
        if actuator.joint().name() in CRANK_JOINTS:
            actuator.set_controller_gains(PdControllerGains(p=config.crank_kp, d=config.crank_kd))
        else:
            actuator.set_controller_gains(PdControllerGains(p=config.regulator_kp, d=config.regulator_kd))
    plant.Finalize()
    return AerobatPlant(plant, scene_graph, model_instance, config, geometry)
