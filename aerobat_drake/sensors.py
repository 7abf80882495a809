"""What the controller measures, read from the plant's state: the body's attitude and angular velocity,
the crank angle, and the body's velocity relative to the air (a perfect-state sensor)."""

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RollPitchYaw, RotationMatrix
from pydrake.systems.framework import BasicVector, Context, LeafSystem

from aerobat_drake.plant import AerobatPlant


class BodySensor(LeafSystem):
    """Input ports ``plant_state`` (the plant's [q, v]) and ``wind_velocity_W`` (3, m/s; unconnected: still
    air). Output ports:

    - ``body_state`` (6): [roll, pitch, yaw] of R_WB (Drake RollPitchYaw, rad) and ω_B, the body's angular
      velocity expressed in B (rad/s);
    - ``crank_angle`` (1): θ1 of the left crank, rad;
    - ``air_velocity_B`` (3): velocity of the body origin relative to the air, expressed in B, m/s.
    """

    def __init__(self, aerobat: AerobatPlant):
        super().__init__()
        self.set_name("body_sensor")
        plant = aerobat.plant
        body = aerobat.body
        self._q0 = body.floating_positions_start()
        self._v0 = plant.num_positions() + body.floating_velocities_start_in_v()
        self._crank = aerobat.position_indices(["left_crank_joint"])[0]
        self._state = self.DeclareVectorInputPort("plant_state", plant.num_multibody_states())
        self._wind = self.DeclareVectorInputPort("wind_velocity_W", 3)
        state_only = {self.input_port_ticket(self._state.get_index())}
        self.DeclareVectorOutputPort("body_state", 6, self._calc_body_state, state_only)
        self.DeclareVectorOutputPort("crank_angle", 1, self._calc_crank_angle, state_only)
        self.DeclareVectorOutputPort("air_velocity_B", 3, self._calc_air_velocity, {self.all_input_ports_ticket()})

    def get_plant_state_input_port(self):
        return self._state

    def get_wind_velocity_input_port(self):
        return self._wind

    def _rotation(self, context: Context) -> RotationMatrix:
        quaternion = self._state.Eval(context)[self._q0:self._q0 + 4]
        return RotationMatrix(Quaternion(quaternion / np.linalg.norm(quaternion)))

    def _calc_body_state(self, context: Context, output: BasicVector) -> None:
        R_WB = self._rotation(context)
        w_W = self._state.Eval(context)[self._v0:self._v0 + 3]
        output.SetFromVector(np.concatenate([RollPitchYaw(R_WB).vector(), R_WB.inverse() @ w_W]))

    def _calc_crank_angle(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector([self._state.Eval(context)[self._crank]])

    def _calc_air_velocity(self, context: Context, output: BasicVector) -> None:
        v_W = self._state.Eval(context)[self._v0 + 3:self._v0 + 6]
        if self._wind.HasValue(context):
            v_W = v_W - self._wind.Eval(context)
        output.SetFromVector(self._rotation(context).inverse() @ v_W)
