"""hexlink: a SITL flight-controller bridge over MAVLink for a hexacopter."""

__version__ = "0.1.0"
