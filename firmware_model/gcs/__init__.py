"""The flight controller's side towards ground stations: the UDP and TCP links (``links``), the protocol
(``server``: heartbeats, streams, commands and acks, parameters, missions, FTP, time), and the autopilot's
status as MAVLink messages (``telemetry``). It drives the flight software only through
``firmware_model.interface.FlightSoftware``."""
