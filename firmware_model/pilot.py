"""The pilot's sticks, transport-free: RC channel values in, the demands ArduCopter derives from them out.

Ground stations fly by hand with RC_CHANNELS_OVERRIDE (MAVProxy's ``rc N PWM``) or MANUAL_CONTROL
(QGroundControl's joystick); the GCS server checks the message (``firmware_model.gcs.commands``) and hands the
autopilot four pulse widths in ArduCopter's default channel order (``RCMAP_*``): 1 roll, 2 pitch, 3 throttle,
4 yaw, 1000..2000 us, 1500 centred; RELEASED (0) for a channel handed back to the radio (there is none here: it
reads centred) and IGNORED (UINT16_MAX) for one the message leaves as it was, as RC_CHANNELS_OVERRIDE defines
them. MANUAL_CONTROL becomes the same four values the way ArduCopter converts it (``manual_control_pwm``).

The demands (docs/autopilot.md, "Flying by hand"), each as ArduCopter computes it:
- roll and pitch: a lean angle, stick x ANGLE_MAX, the two together limited to ANGLE_MAX; stick right is roll
  right, stick forward (pitch PWM low) is nose down;
- yaw: a turn rate, stick x PILOT_Y_RATE, stick right turns clockwise seen from above;
- throttle, STABILIZE: collective thrust, ArduCopter's ``get_pilot_desired_throttle`` curve with the hover
  thrust of the controller's own airframe at mid stick (MOT_THST_HOVER's role), full stick the rotors' maximum;
- throttle, ALT_HOLD and LOITER: a climb rate, zero within THR_DZ of mid stick, then up to PILOT_SPEED_UP or
  PILOT_SPEED_DN (0: PILOT_SPEED_UP) at the ends (``get_pilot_desired_climb_rate``);
- roll and pitch, LOITER: a horizontal velocity, stick x LOIT_SPEED, in the vehicle's heading frame.
"""

from __future__ import annotations

import math
from typing import NamedTuple

PWM_MIN, PWM_MID, PWM_MAX = 1000, 1500, 2000
RELEASED = 0                    # a channel handed back to the (absent) radio: centred
IGNORED = 65535                 # UINT16_MAX: this message leaves the channel as it was
CHANNELS = ("roll", "pitch", "throttle", "yaw")
THROTTLE_ZERO = 0.03            # "throttle zero" up to 30 us above the bottom (ArduCopter's RC3_DZ): arming, disarming
INT16_MAX = 32767               # MANUAL_CONTROL: an axis not in use


class Sticks(NamedTuple):
    """Normalised sticks: roll, pitch, yaw in -1..1 (right, back, right positive, as the PWM grows), throttle
    0..1. ``pwm`` keeps the four pulse widths as received (RC_CHANNELS shows them)."""

    roll: float
    pitch: float
    throttle: float
    yaw: float
    pwm: tuple[int, int, int, int]


CENTRED = Sticks(0.0, 0.0, 0.5, 0.0, (PWM_MID, PWM_MID, PWM_MID, PWM_MID))


def _centred(pwm: int) -> float:
    return max(-1.0, min(1.0, (pwm - PWM_MID) / (PWM_MAX - PWM_MID)))


def sticks_from_pwm(pwm: tuple[int, int, int, int], previous: Sticks = CENTRED) -> Sticks:
    """Sticks from four checked channel values (1000..2000, RELEASED or IGNORED): IGNORED keeps the previous
    value, RELEASED centres the stick (MAVProxy's ``rc 3 1600`` sends 0 for the channels never set)."""
    merged = tuple(old if new == IGNORED else PWM_MID if new == RELEASED else new
                   for new, old in zip(pwm, previous.pwm))
    r, p, t, y = merged
    throttle = max(0.0, min(1.0, (t - PWM_MIN) / (PWM_MAX - PWM_MIN)))
    return Sticks(_centred(r), _centred(p), throttle, _centred(y), merged)


def manual_control_pwm(x: int, y: int, z: int, r: int) -> tuple[int, int, int, int]:
    """MANUAL_CONTROL as ArduCopter reads it (``GCS_MAVLINK_Copter::handle_manual_control``): y roll and r yaw
    -1000..1000 onto 1000..2000 us, x pitch the same but reversed (forward is pitch PWM low), z throttle 0..1000
    onto 1000..2000 us; an axis at INT16_MAX is not overridden."""

    def scaled(v: int, offset: int, span: int, reverse: bool = False) -> int:
        if v == INT16_MAX:
            return RELEASED
        v = -v if reverse else v
        return int(PWM_MIN + (PWM_MAX - PWM_MIN) * (v + offset) / span)

    return scaled(y, 1000, 2000), scaled(x, 1000, 2000, reverse=True), scaled(z, 0, 1000), scaled(r, 1000, 2000)


def lean_angles(s: Sticks, angle_max_rad: float) -> tuple[float, float]:
    """(roll, pitch) demands [rad] in the controller's FLU convention (roll right positive, pitch nose-down
    positive): ArduCopter's ``get_pilot_desired_lean_angles`` with its circular limit."""
    roll, pitch = s.roll, -s.pitch
    total = math.hypot(roll, pitch)
    if total > 1.0:
        roll, pitch = roll / total, pitch / total
    return roll * angle_max_rad, pitch * angle_max_rad


def yaw_rate(s: Sticks, rate_max_radps: float) -> float:
    """Yaw-rate demand [rad/s], FLU (counter-clockwise positive): stick right turns clockwise."""
    return -s.yaw * rate_max_radps


def collective_fraction(throttle: float, hover_fraction: float) -> float:
    """STABILIZE: the thrust as a fraction of the maximum for a throttle stick 0..1, ArduCopter's
    ``get_pilot_desired_throttle`` (mid stick gives ``hover_fraction``, the expo keeps the curve monotonic)."""
    thr_mid = min(max(hover_fraction, 0.125), 0.875)
    expo = min(max(-(thr_mid - 0.5) / 0.375, -0.5), 1.0)
    t = min(max(throttle, 0.0), 1.0)
    return t * (1.0 - expo) + expo * t * t * t


def climb_rate(throttle: float, dead_zone: float, up_mps: float, down_mps: float) -> float:
    """ALT_HOLD / LOITER: the climb-rate demand [m/s] for a throttle stick 0..1; ``dead_zone`` is THR_DZ as a
    fraction of the stick's travel (100 us of 1000 = 0.1)."""
    top, bottom = 0.5 + dead_zone, 0.5 - dead_zone
    if throttle > top:
        return up_mps * (throttle - top) / (1.0 - top)
    if throttle < bottom:
        return -down_mps * (bottom - throttle) / bottom
    return 0.0


def loiter_velocity(s: Sticks, speed_mps: float, yaw: float) -> tuple[float, float]:
    """LOITER: the stick's horizontal velocity demand [m/s] in the world NWU frame (forward is pitch stick
    forward, right is roll stick right, in the vehicle's heading)."""
    fwd, right = -s.pitch, s.roll
    total = math.hypot(fwd, right)
    if total > 1.0:
        fwd, right = fwd / total, right / total
    fwd, left = fwd * speed_mps, -right * speed_mps
    c, sn = math.cos(yaw), math.sin(yaw)
    return c * fwd - sn * left, sn * fwd + c * left
