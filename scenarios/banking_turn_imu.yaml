# The paper's banking turn at its constant 10 Hz (scenarios/banking_turn_10hz.yaml: its cycle-start estimator
# keeps the cycles by the time, so the frequency must not change) flown on the robot's own sensors:
# a BMI088 IMU at 1 kHz (its datasheet's noise, constant biases drawn from its offsets, bias random walks), a
# 3-axis air-data probe (noise, lag) and the estimator between them and the cycle MPC (aerobat_drake/sensing/imu.py,
# estimator.py; docs/sensors.md). No true state reaches the controller. Units SI, angles in radians.
base_scenario: banking_turn_10hz.yaml
sensing:
  imu: {enabled: true}            # the BMI088's figures are the defaults (imu.ImuConfig)
  airspeed: {enabled: true}       # sigma 0.05 m/s per sample, lag 0.01 s (assumed)
  seed: 0                         # the sensors' noise and the IMU's constant biases
