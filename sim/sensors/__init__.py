"""The raw sensors: an IMU, a magnetometer, a barometer and a GPS, each seeded, each with its own rate and latency.

``base`` holds the true state the sensors measure (``Truth``) and the seeded streams; ``imu``, ``mag``, ``baro``
and ``gps`` are the models, each a plain frozen reading in SI units out of a true state in; ``faults`` the sensor
faults in simulated time; ``suite`` the scheduler that samples each sensor on its own grid and delivers the
readings after their latency. Parameters: ``[sensors]`` of the vehicle file (``sim.params.SensorParams``).
docs/sensors.md has the models and their defaults.
"""
