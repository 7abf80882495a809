"""What the controller measures, read from the plant: the body's attitude and angular velocity, the crank
angle, and the body's velocity relative to the air (a perfect-state sensor, whatever the body's mount)."""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.math import SpatialVelocity
from pydrake.systems.framework import BasicVector, Context, LeafSystem

from aerobat_drake.plant import AerobatPlant


class BodySensor(LeafSystem):
    """Input ports ``body_poses`` and ``body_spatial_velocities`` (the plant's ports of those names),
    ``plant_state`` (the plant's [q, v]) and ``wind_velocity_W`` (3, m/s; unconnected: still air). Output ports:

    - ``body_state`` (6): [roll, pitch, yaw] of R_WB (Drake RollPitchYaw, rad) and ω_B, the body's angular
      velocity expressed in B (rad/s);
    - ``crank_angle`` (1): θ1 of the left crank, rad;
    - ``air_velocity_B`` (3): velocity of the body origin relative to the air, expressed in B, m/s.
    """

    def __init__(self, aerobat: AerobatPlant):
        super().__init__()
        self.set_name("body_sensor")
        self._body = int(aerobat.body.index())
        self._crank = aerobat.position_indices(["left_crank_joint"])[0]
        self._poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self._velocities = self.DeclareAbstractInputPort("body_spatial_velocities",
                                                         AbstractValue.Make([SpatialVelocity()]))
        self._state = self.DeclareVectorInputPort("plant_state", aerobat.plant.num_multibody_states())
        self._wind = self.DeclareVectorInputPort("wind_velocity_W", 3)
        kinematics = {self.input_port_ticket(p.get_index()) for p in (self._poses, self._velocities)}
        self.DeclareVectorOutputPort("body_state", 6, self._calc_body_state, kinematics)
        self.DeclareVectorOutputPort("crank_angle", 1, self._calc_crank_angle,
                                     {self.input_port_ticket(self._state.get_index())})
        self.DeclareVectorOutputPort("air_velocity_B", 3, self._calc_air_velocity,
                                     kinematics | {self.input_port_ticket(self._wind.get_index())})

    def connect(self, builder, aerobat: AerobatPlant) -> None:
        """Connects the plant's ports to this sensor's inputs (the wind is left to the caller)."""
        plant = aerobat.plant
        builder.Connect(plant.get_body_poses_output_port(), self._poses)
        builder.Connect(plant.get_body_spatial_velocities_output_port(), self._velocities)
        builder.Connect(plant.get_state_output_port(), self._state)

    def get_wind_velocity_input_port(self):
        return self._wind

    def _calc_body_state(self, context: Context, output: BasicVector) -> None:
        R_WB = self._poses.Eval(context)[self._body].rotation()
        w_W = self._velocities.Eval(context)[self._body].rotational()
        output.SetFromVector(np.concatenate([RollPitchYaw(R_WB).vector(), R_WB.inverse() @ w_W]))

    def _calc_crank_angle(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector([self._state.Eval(context)[self._crank]])

    def _calc_air_velocity(self, context: Context, output: BasicVector) -> None:
        v_W = self._velocities.Eval(context)[self._body].translational()
        if self._wind.HasValue(context):
            v_W = v_W - self._wind.Eval(context)
        output.SetFromVector(self._poses.Eval(context)[self._body].rotation().inverse() @ v_W)
