"""The flight controller's ground-station link (UDP out to 127.0.0.1:14550 + 10 N by default).

What is sent here is the minimum a ground station needs to see the vehicle: HEARTBEAT at 1 Hz and
ATTITUDE / LOCAL_POSITION_NED at 10 Hz, on the wall clock, so a ground station sees real time whatever
the lockstep speed-up. Incoming messages are logged and counted; commands and the parameter protocol
are the ArduCopter-compatible autopilot's job (issue 4).
"""

from __future__ import annotations

import time
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from hexlink.endpoints import LOOPBACK
from hexlink.frames import frame_to_ned
from hexlink.logs import TlogWriter
from hexlink.udp import UdpLink
from hexlink.wire import Codec

HEARTBEAT_PERIOD_S = 1.0
TELEMETRY_PERIOD_S = 0.1
COPTER_MODE_STABILIZE = 0
COPTER_MODE_GUIDED = 4


class GcsLink:
    def __init__(self, codec: Codec, target: tuple[str, int], log_path: Path | None = None):
        self.codec = codec
        self.target = target
        bind_host = LOOPBACK if target[0].startswith("127.") else "0.0.0.0"  # another host only when asked
        self.link = UdpLink((bind_host, 0), target, what="GCS link")
        self.tlog = TlogWriter(log_path) if log_path else None
        self._next_heartbeat = 0.0
        self._next_telemetry = 0.0
        self.messages_in = 0

    def _send(self, msg) -> None:
        buf = self.codec.pack(msg)
        self.link.send(buf)
        if self.tlog:
            self.tlog.write(buf)

    def service(self, armed: bool, flying_mode: int, t_boot_ms: int, frame: tuple[float, ...] | None) -> None:
        """Send what is due and read what arrived; cheap when nothing is due."""
        now = time.monotonic()
        if now >= self._next_heartbeat:
            self._next_heartbeat = now + HEARTBEAT_PERIOD_S
            base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
            status = mavlink.MAV_STATE_ACTIVE if armed else mavlink.MAV_STATE_STANDBY
            self._send(mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_HEXAROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, base,
                flying_mode if armed else COPTER_MODE_STABILIZE, status, 3))
            for data in self.link.drain():
                msgs = self.codec.parse(data)
                self.messages_in += len(msgs)
                if self.tlog:
                    for m in msgs:
                        self.tlog.write(m.get_msgbuf())
            if self.tlog:
                self.tlog.maybe_flush()
        if frame is not None and now >= self._next_telemetry:
            self._next_telemetry = now + TELEMETRY_PERIOD_S
            x, y, z, vx, vy, vz, roll, pitch, yaw, p, q, r = frame_to_ned(frame)
            ms = t_boot_ms & 0xFFFFFFFF
            self._send(mavlink.MAVLink_attitude_message(ms, roll, pitch, yaw, p, q, r))
            self._send(mavlink.MAVLink_local_position_ned_message(ms, x, y, z, vx, vy, vz))

    def close(self) -> None:
        if self.tlog:
            self.tlog.close()
        self.link.close()
