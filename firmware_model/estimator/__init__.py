"""The flight controller's state estimator: attitude, velocity and position from raw sensors (IMU, magnetometer,
barometer, GPS) with an error-state EKF, and its health as ArduCopter reports it (docs/estimator.md).

- ``readings``: the inputs, one frozen dataclass per sensor.
- ``estimator``: ``Estimator`` (readings in; ``estimate()`` and ``health()`` out) and ``Estimate``.
- ``ekf``: the 15-state error-state filter; ``rotation``: its quaternion helpers.
- ``health``: EKF_STATUS_REPORT's flags and variances, convergence, the pre-arm texts.
- ``failsafe``: ArduCopter's EKF check (FS_EKF_THRESH) and action (FS_EKF_ACTION).
- ``config`` and ``params``: the settings and the parameters they come from.
"""
