"""The bottom layer: the link and what both sides of it share.

Everything the simulator and the flight controller have in common lives here, and nothing here knows
either of them (import-linter checks it):

- the sim link: ``wire`` (its MAVLink messages and frame identity), ``frames`` (NWU/FLU <-> NED/FRD),
  ``udp`` and ``endpoints`` (sockets, ports per instance), ``linkstats`` (loss from sequence numbers),
  ``faults`` (the seeded fault models), ``clock`` (stop signals, lockstep pacing, absolute deadlines),
  ``looptiming`` and ``logs`` (.tlog, state and loop logs, JSON);
- the records that cross it: ``state`` (``SensorFrame``, ``EulerState``);
- the description both sides read: ``airframe`` (body, rotor table, ESC curve, the allocation matrix),
  ``kinematics`` (angles and quaternions), ``rates`` (the loop rates);
- configuration: ``config`` (dataclasses from TOML), ``options`` (process options declared once),
  ``console`` (how the processes log), ``stats``.
"""
