"""hexlink: a software-in-the-loop bridge over MAVLink for a hexacopter flight controller.

The path of one controller tick, and where each part lives:

    sim (the vehicle)  --sensor frame-->  hexlink.link (MAVLink 2 over UDP)  -->  firmware_model (the controller:
    autopilot -> SMC | PID -> mixer -> six PWMs)  --SERVO_OUTPUT_RAW-->  hexlink.link  -->  sim (ESCs, motors,
    rigid body, ground, disturbances, noise)

    ground stations (MAVProxy, QGroundControl, MAVSDK, pymavlink)  <-->  firmware_model.gcs

Layers, imports pointing down only (import-linter checks them in the test command; docs/architecture.md):
- top, this package, itself in layers: the command (``cli``); the applications (``bench``, ``experiments``,
  ``demo``, ``testing``); campaigns (``campaign``); scenario files (``scenario``); the process pairs and the
  ground-station client (``sitl``, ``gcs``); flight in-process (``flight``);
- middle: ``sim`` and ``firmware_model``, two programs that never import each other;
- bottom: ``hexlink.link``, the link and what both sides share.
"""

__version__ = "0.1.0"
