"""hexlink: a software-in-the-loop bridge over MAVLink for a hexacopter flight controller.

The path of one controller tick, and where each part lives:

    sim (the vehicle)  --sensor frame-->  hexlink.link (MAVLink 2 over UDP)  -->  firmware_model (the controller:
    autopilot -> SMC | PID -> mixer -> six PWMs)  --SERVO_OUTPUT_RAW-->  hexlink.link  -->  sim (ESCs, motors,
    rigid body, ground, disturbances, noise)

    ground stations (MAVProxy, QGroundControl, MAVSDK, pymavlink)  <-->  firmware_model.gcs

Layers, imports pointing down only (import-linter checks them in the test command):
- top, this package: the launcher (``launcher``, ``hexlink sitl``), the command (``cli``), the fault-injecting
  relay (``relay``), the ground-station client and its commands (``client``, ``gcs_cli``), ``demo``,
  ``report``, the experiments (``experiments``) and the benchmarks (``bench``);
- middle: ``sim`` and ``firmware_model``, two programs that never import each other;
- bottom: ``hexlink.link``, the link and what both sides share.
"""

__version__ = "0.1.0"
