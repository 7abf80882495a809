# Gaussian noise on the attitude and body rates the controller sees: both together at 0.1, 0.25, 0.5, 1, 2
# and 4 deg on roll, pitch and yaw with 10 times as many deg/s on the rates; the attitude alone at 0.1,
# 0.25 and 0.5 deg; the rates alone at 1, 2.5 and 5 deg/s; five noise seeds each (the noise-free flight is
# flown once). Values in radians and rad/s. 61 flights of 4 s.
base_scenario: ../scenarios/banking_turn_10hz.yaml  # the flight docs/campaigns.md's results are of
fidelity: paper                  # as they were flown (campaigns fly "fast" unless told)
duration: 4.0
variations:
  cases:
    - {sensor_noise.attitude_std: 0.0, sensor_noise.rate_std: 0.0}
    - {sensor_noise.attitude_std: 0.001745329, sensor_noise.rate_std: 0.01745329}   # 0.1 deg, 1 deg/s
    - {sensor_noise.attitude_std: 0.004363323, sensor_noise.rate_std: 0.04363323}   # 0.25 deg, 2.5 deg/s
    - {sensor_noise.attitude_std: 0.008726646, sensor_noise.rate_std: 0.08726646}   # 0.5 deg, 5 deg/s
    - {sensor_noise.attitude_std: 0.017453293, sensor_noise.rate_std: 0.17453293}   # 1 deg, 10 deg/s
    - {sensor_noise.attitude_std: 0.034906585, sensor_noise.rate_std: 0.34906585}   # 2 deg, 20 deg/s
    - {sensor_noise.attitude_std: 0.069813170, sensor_noise.rate_std: 0.69813170}   # 4 deg, 40 deg/s
    - {sensor_noise.attitude_std: 0.001745329, sensor_noise.rate_std: 0.0}          # 0.1 deg alone
    - {sensor_noise.attitude_std: 0.004363323, sensor_noise.rate_std: 0.0}          # 0.25 deg alone
    - {sensor_noise.attitude_std: 0.008726646, sensor_noise.rate_std: 0.0}          # 0.5 deg alone
    - {sensor_noise.attitude_std: 0.0, sensor_noise.rate_std: 0.01745329}           # 1 deg/s alone
    - {sensor_noise.attitude_std: 0.0, sensor_noise.rate_std: 0.04363323}           # 2.5 deg/s alone
    - {sensor_noise.attitude_std: 0.0, sensor_noise.rate_std: 0.08726646}           # 5 deg/s alone
seeds: 5
