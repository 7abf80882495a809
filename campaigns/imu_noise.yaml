# The banking turn flown on sensors (scenarios/banking_turn_imu.yaml) with the IMU's white noise, constant
# biases and bias random walks all scaled by 0.5, 1, 2 and 4 from the BMI088 figures (aerobat_drake/sensing/imu.py:
# gyroscope 0.014 deg/s/sqrt(Hz), zero-rate offset 1 deg/s, 10 deg/h; accelerometer 190 ug/sqrt(Hz), calibrated
# bias 2 mg, 0.1 mg), ten seeds each (the seed draws the noise and the constant biases). The estimator is tuned to
# the IMU it flies with. Values in rad/s/sqrt(Hz), rad/s, rad/s/sqrt(s), m/s^2/sqrt(Hz), m/s^2, m/s^2/sqrt(s).
# 40 flights of 4 s.
base_scenario: ../scenarios/banking_turn_imu.yaml
fidelity: paper                  # as docs/sensors.md's results were flown (campaigns fly "fast" unless told)
duration: 4.0
variations:
  cases:
    - {sensing.imu.gyro_noise_density: 1.2217305e-04, sensing.imu.gyro_bias_std: 8.7266463e-03,     # x0.5
       sensing.imu.gyro_bias_random_walk: 2.4240684e-06, sensing.imu.accel_noise_density: 9.3163175e-04,
       sensing.imu.accel_bias_std: 9.80665e-03, sensing.imu.accel_bias_random_walk: 4.903325e-05}
    - {sensing.imu.gyro_noise_density: 2.4434610e-04, sensing.imu.gyro_bias_std: 1.7453293e-02,     # x1, the datasheet
       sensing.imu.gyro_bias_random_walk: 4.8481368e-06, sensing.imu.accel_noise_density: 1.8632635e-03,
       sensing.imu.accel_bias_std: 1.96133e-02, sensing.imu.accel_bias_random_walk: 9.80665e-05}
    - {sensing.imu.gyro_noise_density: 4.8869219e-04, sensing.imu.gyro_bias_std: 3.4906585e-02,     # x2
       sensing.imu.gyro_bias_random_walk: 9.6962736e-06, sensing.imu.accel_noise_density: 3.7265270e-03,
       sensing.imu.accel_bias_std: 3.92266e-02, sensing.imu.accel_bias_random_walk: 1.96133e-04}
    - {sensing.imu.gyro_noise_density: 9.7738438e-04, sensing.imu.gyro_bias_std: 6.9813170e-02,     # x4
       sensing.imu.gyro_bias_random_walk: 1.9392547e-05, sensing.imu.accel_noise_density: 7.4530540e-03,
       sensing.imu.accel_bias_std: 7.84532e-02, sensing.imu.accel_bias_random_walk: 3.92266e-04}
seeds: 10
