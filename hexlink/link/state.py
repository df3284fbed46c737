"""The state records that cross from the simulator, over the link, to the flight controller.

Both are plain named tuples (unpack them, or read ``frame.z``): cheap to build and read on the per-tick
path, and immutable, so a frame cannot change after it was sent.

- ``SensorFrame``: what the sensors report each tick, and what one sim-link frame carries. Inside the code
  it is world NWU (x north, y west, z up) and body FLU (x forward, y left, z up) with ZYX Euler angles and
  body rates; ``hexlink.link.frames`` gives the same record in MAVLink's NED / FRD for the wire.
- ``EulerState``: the paper's state vector s, with Euler-angle rates in place of body rates: what the
  paper's controllers measure and what the simulator's state log records.
- ``BatteryReport``: what the flight pack's monitor reports (a sim-link BATTERY_STATUS, a few times a second).
"""

from __future__ import annotations

from typing import NamedTuple


class SensorFrame(NamedTuple):
    x: float        # position [m]
    y: float
    z: float
    vx: float       # velocity [m/s]
    vy: float
    vz: float
    roll: float     # ZYX Euler angles [rad]
    pitch: float
    yaw: float
    p: float        # body rates [rad/s]
    q: float
    r: float


class EulerState(NamedTuple):
    x: float        # position [m]
    y: float
    z: float
    vx: float       # velocity [m/s]
    vy: float
    vz: float
    roll: float     # ZYX Euler angles [rad]
    pitch: float
    yaw: float
    droll: float    # Euler-angle rates [rad/s]
    dpitch: float
    dyaw: float


class BatteryReport(NamedTuple):
    voltage_v: float                 # pack voltage under load [V]
    current_a: float | None          # current drawn [A]; None: not measured
    consumed_mah: float | None       # charge drawn since the start [mAh]; None: not measured
    remaining_pct: int | None        # state of charge [%] as the pack knows it; None: not known


ZERO_FRAME = SensorFrame(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

# On the per-tick path the records are built with ``new_record(SensorFrame, (x, y, ...))``: tuple.__new__ skips
# the NamedTuple's Python-level __new__, which costs twice as much as the tuple itself.
new_record = tuple.__new__
