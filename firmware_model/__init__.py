"""The flight controller: the firmware on the other end of the sim link (``python -m firmware_model``, ``hexlink fc``).

A sensor frame in -> the autopilot (``autopilot``: modes, arming, takeoff, landing, RTL, the position loop,
failsafes; or ``flight``: a scripted reference) -> ``control``: the paper's SMC or PID, the mixer and the ESC
output -> six PWMs out, at a fixed rate. ``gcs`` is its side towards ground stations (links, streams,
commands, parameters) behind the ``interface.FlightSoftware`` protocol; ``params`` and ``settings`` are its
MAVLink parameters. It knows the vehicle only through its own configuration (``airframe``,
``data/airframe.toml``) and the link, as real firmware does: it never imports the simulator.
"""
