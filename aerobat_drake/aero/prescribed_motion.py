"""Prescribed motion for Σ_Aero without a plant: bodies' poses and spatial velocities from a function of time
(`PrescribedBodyMotion`, the format of MultibodyPlant's body_poses / body_spatial_velocities ports), a body in
steady translation, and the robot's wing bodies in a prescribed gait on a steadily moving body
(`PrescribedFlapping`: the cycle-averaged trim's and the flight envelope's motion, trim.py)."""

from __future__ import annotations

import math
from typing import Callable, Sequence

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.common.value import AbstractValue, Value
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.math import SpatialVelocity
from pydrake.systems.framework import LeafSystem, ValueProducer

from aerobat_drake.aero.indicial_aero import MassModel
from aerobat_drake.config import check_positive
from aerobat_drake.robot.kinematics import (
    NOMINAL_REGULATOR_LENGTHS,
    REFERENCE_CRANK_ANGLE,
    ArmwingGeometry,
    armwing_rates,
    sweep_crank_cycle,
)
from aerobat_drake.robot.model_file import SIDES, ModelConfig

_MM = 1e-3


class PrescribedBodyMotion(LeafSystem):
    """Body poses and spatial velocities in W from a function of time, in the format of MultibodyPlant's
    body_poses / body_spatial_velocities output ports: drives `IndicialAero` without a plant.

    `motion(t)` returns (list of RigidTransform X_WL, list of SpatialVelocity V_WL), indexed by body.
    """

    def __init__(self, motion: Callable[[float], tuple[Sequence[RigidTransform], Sequence[SpatialVelocity]]]):
        super().__init__()
        self._motion = motion
        self._cache = self.DeclareCacheEntry(
            "prescribed motion", ValueProducer(allocate=Value[object](None).Clone,
                                               calc=lambda c, v: v.set_value(tuple(motion(c.get_time())))),
            {self.time_ticket()})
        self._poses = self.DeclareAbstractOutputPort(
            "body_poses", lambda: AbstractValue.Make([RigidTransform()]),
            lambda c, o: o.set_value(list(self._cache.Eval(c)[0])), {self._cache.ticket()})
        self._velocities = self.DeclareAbstractOutputPort(
            "body_spatial_velocities", lambda: AbstractValue.Make([SpatialVelocity()]),
            lambda c, o: o.set_value(list(self._cache.Eval(c)[1])), {self._cache.ticket()})

    def get_body_poses_output_port(self):
        return self._poses

    def get_body_spatial_velocities_output_port(self):
        return self._velocities


def steady_translation(X_WA: RigidTransform, v_WA) -> Callable[[float], tuple[list, list]]:
    """A `PrescribedBodyMotion` function: one body (index 0) in pure translation at constant v_WA (m/s, W)."""
    v_WA = np.asarray(v_WA, dtype=float)
    rotation, p0 = X_WA.rotation(), np.asarray(X_WA.translation())
    velocity = SpatialVelocity(np.zeros(3), v_WA)
    return lambda t: ([RigidTransform(rotation, p0 + v_WA * t)], [velocity])


ROBOT_BODY_INDEX = {"body": 1, "left_humerus": 2, "left_radius": 3, "right_humerus": 4, "right_radius": 5}
"""Body indices of the pose lists made by `PrescribedFlapping` (index 0 is the world, as in a plant)."""


class PrescribedFlapping:
    """The robot's wing bodies in a prescribed gait, for `PrescribedBodyMotion` (no plant needed).

    The crank turns at `frequency` from θ1 = −90° at t = 0, both wings with their regulator lengths held;
    the shoulder θ5 and elbow θ6 (absolute) and their rates come from kinematics.py, tabulated at
    `samples` crank angles per turn and interpolated linearly (exact at the sample times
    `sample_times`). The body moves at the constant spatial velocity V_WB (in W) from the pose X_WB0.
    Frames as in plant.py: humerus frame H at P5 with R_BH = RotX(s·θ5), radius frame R at P6 with
    R_BR = RotX(s·θ6), both wing planes at body x = model.wing_plane_x. Masses from `model` (the small
    links lumped into the body), CoMs the reference's.
    """

    def __init__(self, X_WB0: RigidTransform = RigidTransform(), V_WB: SpatialVelocity | None = None,
                 frequency: float = 10.0, left_lengths=None, right_lengths=None, samples: int = 720,
                 model: ModelConfig = ModelConfig(), geometry: ArmwingGeometry = ArmwingGeometry()):
        check_positive("frequency", frequency)
        self.period = 1.0 / frequency
        self.sample_times = self.period * np.arange(samples) / samples
        crank_rate = 2.0 * math.pi * frequency
        self._tables = []
        for lengths in (left_lengths, right_lengths):
            lengths = NOMINAL_REGULATOR_LENGTHS if lengths is None else np.asarray(lengths, dtype=float)
            poses = sweep_crank_cycle(lengths, samples=samples, start=REFERENCE_CRANK_ANGLE, geometry=geometry)
            rates = np.array([armwing_rates(p, crank_rate, geometry=geometry)[2:4] for p in poses])
            angles = np.array([[p.humerus, p.radius] for p in poses])
            self._tables.append(np.hstack([angles, rates]))  # (samples, 4): θ5, θ6, θ̇5, θ̇6
        self._geometry = geometry
        self._x_w = model.wing_plane_x
        self.planform = model.planform
        """The wings' planform (for `robot_strip_geometry` on this motion's bodies)."""
        self.X_WB0 = X_WB0
        self.V_WB = V_WB if V_WB is not None else SpatialVelocity(np.zeros(3), np.zeros(3))
        self.mass_model = MassModel(
            ROBOT_BODY_INDEX["body"], tuple(ROBOT_BODY_INDEX.values()),
            np.array([model.body_mass] + [model.humerus_mass, model.radius_mass] * 2),
            np.array([[0.0, 0.0, 0.0]] + [[0.0, s * a, b] for _, s in SIDES
                                           for a, b in ((23.447 * _MM, 5.796 * _MM), (45.0 * _MM, 0.0))]))

    def wing_angles(self, t: float) -> np.ndarray:
        """(2, 4): per side (left, right) θ5, θ6, θ̇5, θ̇6 at time t (rad, rad/s)."""
        phase = (t % self.period) / self.period * len(self.sample_times)
        i = int(phase) % len(self.sample_times)
        f = phase - int(phase)
        j = (i + 1) % len(self.sample_times)
        return np.array([(1 - f) * table[i] + f * table[j] for table in self._tables])

    def __call__(self, t: float) -> tuple[list, list]:
        """Poses and spatial velocities (in W) of [world, body, left humerus, left radius, right ...]."""
        g, x_w = self._geometry, self._x_w
        w_WB, v_WBo = np.asarray(self.V_WB.rotational()), np.asarray(self.V_WB.translational())
        R0 = self.X_WB0.rotation()
        angle = np.linalg.norm(w_WB) * t
        R_WB = (RotationMatrix(AngleAxis(angle, w_WB / np.linalg.norm(w_WB))) if angle > 0 else RotationMatrix()) @ R0
        X_WB = RigidTransform(R_WB, np.asarray(self.X_WB0.translation()) + v_WBo * t)
        poses, velocities = [RigidTransform(), X_WB], [SpatialVelocity(np.zeros(3), np.zeros(3)), self.V_WB]
        R = R_WB.matrix()
        p5, offset = np.asarray(g.p5), np.asarray(g.elbow_offset)
        for (_, s), (t5, t6, d5, d6) in zip(SIDES, self.wing_angles(t)):
            c5, s5 = math.cos(t5), math.sin(t5)
            p6 = p5 + np.array([c5 * offset[0] - s5 * offset[1], s5 * offset[0] + c5 * offset[1]])
            p6_dot = d5 * np.array([-s5 * offset[0] - c5 * offset[1], c5 * offset[0] - s5 * offset[1]])
            for theta, rate, pivot, pivot_dot in ((t5, d5, p5, np.zeros(2)), (t6, d6, p6, p6_dot)):
                p_BLo = np.array([x_w, s * pivot[0], pivot[1]])
                r_W = R @ p_BLo
                poses.append(RigidTransform(R_WB @ RotationMatrix.MakeXRotation(s * theta), X_WB.translation() + r_W))
                velocities.append(SpatialVelocity(w_WB + R @ np.array([s * rate, 0.0, 0.0]),
                                                  v_WBo + np.cross(w_WB, r_W)
                                                  + R @ np.array([0.0, s * pivot_dot[0], pivot_dot[1]])))
        return poses, velocities
