"""What the controllers see: the perfect-state body sensor, the IMU and air-data probe, the estimators.

- ``body_sensor.py``: the body's attitude, rates and air velocity from the plant's state, with seeded noise
  and bias, and the flap-cycle-mean filter.
- ``imu.py``: Drake's Gyroscope and Accelerometer on the body with noise and biases, the air-data probe, the
  position fix; the scenario's ``sensing`` section and its wiring.
- ``estimator.py``: the multiplicative EKF and the cycle-start estimator on the flap-cycle map.
"""
