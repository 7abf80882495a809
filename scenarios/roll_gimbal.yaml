# A wind-tunnel roll test stand: the body turns only about its own x axis, on a gimbal at its centre of
# mass held 10 deg nose up (the paper's pitch reference), in a 2 m/s stream (the speed the controller's
# moment map was identified at). It isolates the paper's control claim — roll tracking through an
# asymmetric gait — from the flight's missing trim (README, "Does it fly?"). Same reference as the banking
# turn: roll 0 before 1 s, 15 deg until 3.8 s, 0 after.
duration: 5.0
plant:
  mount: roll_gimbal
  gimbal_pitch: -0.17453292519943295
wind: [-2.0, 0.0, 0.0]
initial:
  roll_pitch_yaw: [0.0, -0.17453292519943295, 0.0]
  velocity: [0.0, 0.0, 0.0]
  regulator_lengths: [0.00671, 0.01118, 0.01, 0.00671, 0.01118, 0.01]
controller:
  # The stand holds pitch, so the controller tracks roll alone (the pitch and pitch-rate weights are 0).
  weights: [100.0, 0.0, 0.01, 0.0, 0.01]
