"""Minimal external flight controller for `hexlink sim`, written only against the sim-link contract of docs/sitl.md.

It uses raw pymavlink and the standard library, nothing of hexlink, so it shows what your own controller
process must do to fly the simulator's hexacopter:

- bind 127.0.0.1:9002 + 10 N (the controller's sim-link port of instance N; system id N + 1);
- each datagram from the simulator is one sensor frame: SYSTEM_TIME (time_unix_usec = simulation time in
  whole us: the frame's identity), ATTITUDE and LOCAL_POSITION_NED (NED / FRD), all with the same
  time_boot_ms; without SYSTEM_TIME the frame's time is time_boot_ms * 1000. Parse each datagram on its own;
- answer every new frame, to the address it came from, with one SERVO_OUTPUT_RAW: port 0, servo1..6 the
  six motor PWMs [us], time_usec = the frame's time modulo 2**32;
- a duplicate (same time: the simulator resent it because an answer was lost) gets the same answer again;
  a frame up to 1 s older than the last is a late copy and gets no answer; a frame more than 1 s older
  is a simulator reset: start afresh. NaN frames, junk and other system ids are ignored;
- the simulator is the first sender of a valid frame; another sender is heard once it has been silent 2 s,
  and a frame after such a silence (or from a new sender) starts a new run whatever its time.

The controller: PD on altitude around the hover thrust, PD on roll, pitch (to level) and yaw (held at its
first value), mixed onto the six rotors of sim/data/hexacopter.toml and turned into PWM by inverting the
ESC curve of docs/sitl.md "PWM and the motors". It has no integrators, so it needs no dt: in lockstep and
in realtime it simply answers each frame as it arrives.

    python tools/minimal_fc.py --instance 0 --alt 5      # then, in another terminal: hexlink sim
"""

from __future__ import annotations

import argparse
import math
import socket
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

# The vehicle (sim/data/hexacopter.toml) and its ESC curve (docs/sitl.md "PWM and the motors").
MASS_KG, GRAVITY = 1.83, 9.8
INERTIA = (0.0216, 0.0216, 0.0432)                 # Ixx, Iyy, Izz [kg m^2]
ARM_M, THRUST_COEFF, YAW_DRAG_COEFF = 0.30, 2.98e-6, 2.98e-6
AZIMUTH_DEG = (180.0, 120.0, 60.0, 0.0, -60.0, -120.0)   # from +x forward towards +y left
SPIN = (1, -1, 1, -1, 1, -1)                       # +1 counter-clockwise seen from above
OMEGA_MAX, THRUST_EXPO, PWM_MIN, PWM_MAX = 1500.0, 0.65, 1000, 2000
ROTOR_MAX_N = THRUST_COEFF * OMEGA_MAX ** 2        # 6.7 N per rotor at full throttle

# Gains: altitude wn 2 rad/s, attitude wn 8 rad/s, both about critically damped.
KP_Z, KD_Z, MAX_Z_ERROR_M = 4.0, 4.0, 1.5
KP_ATT, KD_ATT = 64.0, 14.0
RESET_BACK_US, PEER_RELEASE_S = 1_000_000, 2.0


class Controller:
    def __init__(self, alt_m: float):
        self.alt_m = alt_m
        self.yaw_hold: float | None = None           # the only state: cleared by a simulator reset

    def pwm(self, att, pos) -> list[int]:
        if self.yaw_hold is None:
            self.yaw_hold = att.yaw
        # NED: altitude is -z; FRD torques: roll right-wing-down, pitch nose-up, yaw clockwise from above.
        error = max(-MAX_Z_ERROR_M, min(MAX_Z_ERROR_M, self.alt_m + pos.z))
        accel = KP_Z * error + KD_Z * pos.vz
        tilt = max(0.5, math.cos(att.roll) * math.cos(att.pitch))
        thrust = MASS_KG * (GRAVITY + accel) / tilt
        yaw_error = math.remainder(self.yaw_hold - att.yaw, math.tau)
        torque = [INERTIA[0] * (KP_ATT * -att.roll - KD_ATT * att.rollspeed),
                  INERTIA[1] * (KP_ATT * -att.pitch - KD_ATT * att.pitchspeed),
                  INERTIA[2] * (KP_ATT * yaw_error - KD_ATT * att.yawspeed)]
        out = []
        for az, spin in zip(AZIMUTH_DEG, SPIN):
            a = math.radians(az)
            # rotor thrust T gives roll torque l sin(a) T, pitch l cos(a) T, yaw spin (d / b) T; over the six
            # rotors sin^2 and cos^2 sum to 3, so these shares add up to exactly the wanted thrust and torques
            rotor = (thrust / 6 + torque[0] * math.sin(a) / (3 * ARM_M) + torque[1] * math.cos(a) / (3 * ARM_M)
                     + torque[2] * spin * THRUST_COEFF / (6 * YAW_DRAG_COEFF))
            t = max(0.0, min(1.0, rotor / ROTOR_MAX_N))
            e = THRUST_EXPO                          # solve t = (1 - e) x + e x^2 for the throttle x
            x = (-(1 - e) + math.sqrt((1 - e) ** 2 + 4 * e * t)) / (2 * e)
            out.append(round(PWM_MIN + (PWM_MAX - PWM_MIN) * x))
        return out


def read_frame(data: bytes, system_id: int):
    """(time_us, ATTITUDE, LOCAL_POSITION_NED) of one datagram, or None if it holds no whole, finite frame."""
    parser = mavlink.MAVLink(None)                   # a fresh parser: nothing carries over between datagrams
    parser.robust_parsing = True
    try:
        msgs = parser.parse_buffer(data) or []
    except Exception:
        return None
    times, atts, poss = {}, {}, {}
    for m in msgs:
        if m.get_srcSystem() != system_id or m.get_msgbuf()[0] != mavlink.PROTOCOL_MARKER_V2:
            continue
        kind = m.get_type()
        if kind == "SYSTEM_TIME":
            times[m.time_boot_ms] = m.time_unix_usec
        elif kind == "ATTITUDE":
            atts[m.time_boot_ms] = m
        elif kind == "LOCAL_POSITION_NED":
            poss[m.time_boot_ms] = m
    for ms in atts.keys() & poss.keys():
        att, pos = atts[ms], poss[ms]
        values = (att.roll, att.pitch, att.yaw, att.rollspeed, att.pitchspeed, att.yawspeed,
                  pos.x, pos.y, pos.z, pos.vx, pos.vy, pos.vz)
        if all(math.isfinite(v) and abs(v) < 1e6 for v in values):
            return times.get(ms, ms * 1000), att, pos
    return None


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="Minimal external flight controller for hexlink sim: takes off to "
                                            "--alt and holds (docs/sitl.md)")
    p.add_argument("--instance", type=int, default=0, help="instance N: binds 127.0.0.1:9002 + 10 N, system id N + 1")
    p.add_argument("--alt", type=float, default=5.0, help="altitude to take off to and hold [m] (default 5)")
    args = p.parse_args(argv)
    system_id = args.instance + 1
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 9002 + 10 * args.instance))
    out = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=mavlink.MAV_COMP_ID_AUTOPILOT1)
    controller = Controller(args.alt)
    last_us, answer, peer, peer_heard = None, b"", None, 0.0
    print(f"minimal_fc ready: 127.0.0.1:{9002 + 10 * args.instance}, system {system_id}, alt {args.alt} m", flush=True)
    try:
        while True:
            data, sender = sock.recvfrom(65535)
            now = time.monotonic()
            if peer is not None and sender != peer and now - peer_heard < PEER_RELEASE_S:
                continue                             # not our simulator
            frame = read_frame(data, system_id)
            if frame is None:
                continue
            t_us, att, pos = frame
            back = last_us is not None and t_us < last_us
            new_run = back and (sender != peer or now - peer_heard > PEER_RELEASE_S)
            peer, peer_heard = sender, now
            if t_us == last_us:                      # a resend: the same answer, no new tick
                sock.sendto(answer, sender)
                continue
            if back and not new_run and t_us > last_us - RESET_BACK_US:
                continue                             # a late copy of a frame already answered
            if back:
                controller = Controller(args.alt)    # time went back: a new simulator
            pwm = controller.pwm(att, pos)
            answer = mavlink.MAVLink_servo_output_raw_message(t_us & 0xFFFFFFFF, 0, *pwm, *[0] * 10).pack(out)
            last_us = t_us
            sock.sendto(answer, sender)
    except KeyboardInterrupt:
        return 0
    finally:
        sock.close()


if __name__ == "__main__":
    raise SystemExit(main())
