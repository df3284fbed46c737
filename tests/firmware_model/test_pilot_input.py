"""Flying by hand (firmware_model.pilot and the autopilot's sticks), in-process against the rigid-body simulator
in lockstep, the fake wall clock at simulation time: the stick maths, STABILIZE's collective, ALT_HOLD's climb
rate, LOITER moved by the sticks, GUIDED ignoring them, the arming check, and the RC failsafe."""

from __future__ import annotations

import math

import pytest

from firmware_model.autopilot import Landed, Mode, Result
from firmware_model.interface import RC_LOST, RC_NONE, RC_OK
from firmware_model.pilot import (
    CENTRED,
    IGNORED,
    RELEASED,
    climb_rate,
    collective_fraction,
    lean_angles,
    loiter_velocity,
    manual_control_pwm,
    sticks_from_pwm,
    yaw_rate,
)
from tests.firmware_model.test_autopilot import AIRFRAME, Rig

ACCEPTED = Result("accepted")
HOVER_N = AIRFRAME.body.mass_kg * AIRFRAME.body.gravity_mps2
MAX_N = 6 * AIRFRAME.rotors.thrust_coeff * AIRFRAME.rotors.omega_max_radps ** 2


def sticks(roll=1500, pitch=1500, throttle=1500, yaw=1500) -> tuple[int, int, int, int]:
    return roll, pitch, throttle, yaw


class Pilot:
    """A rig with a pilot who re-sends the sticks every tick (a ground station's 10-50 Hz, here 400 Hz)."""

    def __init__(self, controller: str = "smc", **params: float):
        self.rig = Rig(controller, **params)
        self.ap = self.rig.ap
        self.pwm: tuple[int, int, int, int] | None = None

    def fly(self, seconds: float, until=None):
        out = []
        for _ in range(int(round(seconds * 400))):
            if self.pwm is not None:
                self.ap.rc_input(self.pwm)
            self.ap.rc_check()
            out += self.rig.tick()
            if until is not None and until(out[-1]):
                break
        return out

    def hand(self, **channels: int) -> None:
        self.pwm = sticks(**channels)

    def hover_by_hand(self, z: float, seconds: float, **channels: int):
        """STABILIZE: a pilot holding a height with the throttle, watching height and climb rate."""
        out = []
        for _ in range(int(seconds * 10)):                          # the hand moves ten times a second
            f = self.rig.f
            thr = 1500 + 60 * (z - f[2]) - 120 * f[5]
            self.hand(throttle=int(min(1800, max(1200, thr))), **channels)
            out += self.fly(0.1)
        return out


# --- the stick maths ---------------------------------------------------------------------------------------

def test_released_centres_and_ignored_keeps_a_channel():
    s = sticks_from_pwm((1600, 1400, 1200, 1700))
    assert s.pwm == (1600, 1400, 1200, 1700)
    s = sticks_from_pwm((IGNORED, RELEASED, 1900, IGNORED), s)
    assert s.pwm == (1600, 1500, 1900, 1700)
    assert s.roll == pytest.approx(0.2) and s.pitch == 0.0 and s.throttle == pytest.approx(0.9)
    assert s.yaw == pytest.approx(0.4)


def test_manual_control_maps_as_arducopter_reads_it():
    assert manual_control_pwm(0, 0, 500, 0) == (1500, 1500, 1500, 1500)
    assert manual_control_pwm(1000, -1000, 1000, 1000) == (1000, 1000, 2000, 2000)   # x forward: pitch PWM low
    assert manual_control_pwm(32767, 0, 0, 32767) == (1500, RELEASED, 1000, RELEASED)


def test_mid_throttle_is_hover_thrust_and_the_curve_rises():
    hover = HOVER_N / MAX_N
    assert collective_fraction(0.5, hover) == pytest.approx(hover)
    values = [collective_fraction(t / 100, hover) for t in range(101)]
    assert values[0] == 0.0 and values[-1] == pytest.approx(1.0)
    assert all(b > a for a, b in zip(values, values[1:]))


def test_climb_rate_dead_zone_and_ends():
    assert climb_rate(0.5, 0.1, 2.5, 1.5) == 0.0 and climb_rate(0.59, 0.1, 2.5, 1.5) == 0.0
    assert climb_rate(1.0, 0.1, 2.5, 1.5) == pytest.approx(2.5)
    assert climb_rate(0.0, 0.1, 2.5, 1.5) == pytest.approx(-1.5)
    assert climb_rate(0.8, 0.1, 2.5, 1.5) == pytest.approx(2.5 * 0.2 / 0.4)


def test_stick_directions_in_the_controllers_frame():
    a = math.radians(20)
    right = sticks_from_pwm(sticks(roll=2000))
    forward = sticks_from_pwm(sticks(pitch=1000))
    assert lean_angles(right, a) == pytest.approx((a, 0.0))              # FLU: roll right positive
    assert lean_angles(forward, a) == pytest.approx((0.0, a))            # FLU: nose down positive
    both = lean_angles(sticks_from_pwm(sticks(roll=2000, pitch=1000)), a)
    assert math.hypot(*both) == pytest.approx(a)                          # the circular limit
    assert yaw_rate(sticks_from_pwm(sticks(yaw=2000)), 1.0) == -1.0        # clockwise from above
    vx, vy = loiter_velocity(forward, 5.0, math.pi / 2)                   # heading west: forward is +y (NWU)
    assert (vx, vy) == pytest.approx((0.0, 5.0))
    assert loiter_velocity(CENTRED, 5.0, 0.3) == (0.0, 0.0)


# --- flying by hand ---------------------------------------------------------------------------------------

def _armed(p: Pilot, mode: Mode, throttle: int = 1000) -> None:
    p.rig.tick()
    assert p.ap.set_mode(mode) == ACCEPTED
    p.hand(throttle=throttle)
    p.fly(0.1)
    assert p.ap.arm() == ACCEPTED


@pytest.mark.parametrize("controller", ["smc", "pid"])
def test_stabilize_climb_hover_and_land_by_hand(controller):
    p = Pilot(controller, DISARM_DELAY=2)
    _armed(p, Mode.STABILIZE)
    assert p.fly(1.0)[-1].f[2] < 0.05 and p.ap.landed == Landed.ON_GROUND      # throttle down: stays down
    p.hand(throttle=1650)
    climb = p.fly(6.0, until=lambda s: s.f[2] > 4.0)
    assert climb[-1].f[2] > 4.0 and p.ap.landed == Landed.IN_AIR
    assert climb[-1].u1 > HOVER_N                                           # the pilot's thrust, above hover
    p.hand(throttle=1500)                                                   # mid stick: the hover thrust
    p.fly(0.5)
    assert abs(p.ap.thrust_n - HOVER_N) < 0.01 * HOVER_N
    hold = p.hover_by_hand(5.0, 8.0)
    assert abs(hold[-1].f[2] - 5.0) < 0.3 and abs(hold[-1].f[5]) < 0.2  # the pilot holds it there
    assert max(abs(s.f[6]) + abs(s.f[7]) for s in hold) < math.radians(2)  # level
    p.hand(throttle=1420)                                                   # a little under hover: down
    p.fly(30.0, until=lambda s: s.landed == Landed.ON_GROUND)
    assert p.ap.landed == Landed.ON_GROUND and p.ap.armed
    p.hand(throttle=1000)
    p.fly(3.0)
    assert not p.ap.armed and "Disarming: landed" in [t for _, t in p.ap.drain_messages()]


def test_stabilize_roll_stick_leans_the_vehicle():
    p = Pilot()
    _armed(p, Mode.STABILIZE)
    p.hand(throttle=1650)
    p.fly(6.0, until=lambda s: s.f[2] > 3.0)
    lean = p.hover_by_hand(4.0, 2.0, roll=1750)                            # half right: ANGLE_MAX / 2 = 10 deg
    assert lean[-1].f[6] == pytest.approx(math.radians(10), abs=math.radians(0.5))
    assert lean[-1].f[4] < -0.5                                            # moving right: west is +y, so -y


def test_alt_hold_throttle_is_a_climb_rate_and_mid_stick_holds():
    p = Pilot()
    _armed(p, Mode.ALT_HOLD)
    p.hand(throttle=2000)                                                   # full stick: PILOT_SPEED_UP 2.5 m/s
    climb = p.fly(3.0)
    assert climb[-1].f[5] == pytest.approx(2.5, abs=0.25) and p.ap.landed == Landed.IN_AIR
    p.hand(throttle=1560)                                                   # inside THR_DZ: hold
    p.fly(2.0)
    z = p.rig.f[2]
    hold = p.fly(3.0)
    assert max(abs(s.f[2] - z) for s in hold) < 0.05
    p.hand(throttle=1000)                                                   # down at PILOT_SPEED_DN (= UP)
    p.fly(30.0, until=lambda s: s.landed == Landed.ON_GROUND)
    assert p.ap.landed == Landed.ON_GROUND and p.ap.armed


def test_alt_hold_flown_up_and_landed_by_stick_disarms_saying_it_landed():
    """DISARM_DELAY after a stick landing: the text says it landed, not that it never took off (which it says
    only when the vehicle stayed on the ground since arming)."""
    p = Pilot(DISARM_DELAY=2)
    _armed(p, Mode.ALT_HOLD)
    p.hand(throttle=2000)
    assert p.fly(6.0, until=lambda s: s.f[2] > 2.0)[-1].f[2] > 2.0
    p.hand(throttle=1000)
    p.fly(30.0, until=lambda s: s.landed == Landed.ON_GROUND)
    assert p.ap.landed == Landed.ON_GROUND and p.ap.armed
    p.ap.drain_messages()
    p.fly(3.0)
    assert not p.ap.armed and [t for _, t in p.ap.drain_messages()] == ["Disarming: landed"]
    assert p.ap.arm() == ACCEPTED                                          # armed again and left on the ground
    p.fly(3.0)
    assert not p.ap.armed and "Disarming: armed on the ground without takeoff" in [t for _, t in
                                                                                    p.ap.drain_messages()]


def test_loiter_sticks_move_it_and_it_holds_when_released():
    p = Pilot(LOIT_SPEED=200)
    p.rig.take_off(3.0, seconds=6.0)
    assert p.ap.set_mode(Mode.LOITER) == ACCEPTED
    p.hand(pitch=1000)                                                     # full forward: 2 m/s north
    fwd = p.fly(4.0)
    assert fwd[-1].f[3] == pytest.approx(2.0, abs=0.3)
    p.hand()
    p.fly(4.0)
    x = p.rig.f[0]
    hold = p.fly(3.0)
    assert max(abs(s.f[0] - x) for s in hold) < 0.1 and abs(hold[-1].f[2] - 3.0) < 0.1


def test_guided_ignores_the_sticks():
    p = Pilot()
    p.rig.take_off(3.0, seconds=6.0)
    p.hand(roll=2000, throttle=2000, yaw=2000)
    p.fly(3.0)
    f = p.rig.f
    assert abs(f[2] - 3.0) < 0.05 and math.hypot(f[0], f[1]) < 0.05 and abs(f[8]) < 0.01


@pytest.mark.parametrize("controller", ["smc", "pid"])
def test_sticks_timed_out_in_stabilize_hand_over_to_the_altitude_law(controller):
    """FS_THR_ENABLE 0: the input runs out (RC_OVERRIDE_TIME) in a STABILIZE hover and the altitude law takes over
    from the pilot's collective without a thrust step, holding the altitude it was at."""
    p = Pilot(controller, FS_THR_ENABLE=0)
    _armed(p, Mode.STABILIZE)
    p.hand(throttle=1650)
    p.fly(6.0, until=lambda s: s.f[2] > 3.0)
    p.hover_by_hand(4.0, 6.0)
    p.pwm = None
    out = p.fly(4.0)
    assert p.ap.sticks is None and p.ap.mode == Mode.STABILIZE
    handover = [s.u1 for s in out[int(2.9 * 400):int(3.2 * 400)]]
    # the PID's integrators are preset to the pilot's thrust; the SMC has no state to preset (measured 2.1%)
    limit = 0.005 if controller == "pid" else 0.03
    assert max(abs(b - a) for a, b in zip(handover, handover[1:])) < limit * HOVER_N
    z = p.rig.f[2]
    assert max(abs(s.f[2] - z) for s in p.fly(3.0)) < 0.1


# --- arming ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("mode, throttle, ok", [(Mode.STABILIZE, 1100, False), (Mode.STABILIZE, 1010, True),
                                                (Mode.ALT_HOLD, 1700, False), (Mode.ALT_HOLD, 1500, True),
                                                (Mode.GUIDED, 2000, True)])
def test_arming_needs_the_throttle_down(mode, throttle, ok):
    p = Pilot()
    p.rig.tick()
    p.ap.set_mode(mode)
    p.hand(throttle=throttle)
    p.fly(0.1)
    result = p.ap.arm()
    assert (result == ACCEPTED) == ok
    if not ok:
        assert result == Result("failed", "Arm: Throttle too high")
        assert p.ap.arm(force=True) == ACCEPTED


def test_arming_without_pilot_input_needs_no_throttle():
    p = Pilot()
    p.rig.tick()
    assert p.ap.status().rc == RC_NONE and p.ap.arm() == ACCEPTED


# --- the RC failsafe ------------------------------------------------------------------------------------

@pytest.mark.parametrize("fs_thr_enable, mode", [(3, Mode.LAND), (1, Mode.RTL)])
def test_losing_the_sticks_in_alt_hold_is_the_rc_failsafe(fs_thr_enable, mode):
    p = Pilot(FS_THR_ENABLE=fs_thr_enable)
    _armed(p, Mode.ALT_HOLD)
    p.hand(throttle=2000)
    p.fly(2.0)
    p.hand(throttle=1500)
    p.fly(1.0)
    assert p.ap.status().rc == RC_OK
    p.ap.drain_messages()
    p.pwm = None                                                            # the ground station's overrides stop
    p.fly(0.9)
    assert p.ap.mode == Mode.ALT_HOLD                                      # within RC_FS_TIMEOUT (1 s)
    p.fly(0.2)
    assert p.ap.mode == mode and p.ap.rc_failsafe
    st = p.ap.status()
    assert st.rc == RC_LOST and st.failsafe == "radio"
    texts = [t for _, t in p.ap.drain_messages()]
    assert ("Radio Failsafe: landing" if mode == Mode.LAND else "Radio Failsafe: returning home") in texts
    p.hand(throttle=1500)                                                   # back: cleared, the mode stays
    p.fly(0.1)
    assert not p.ap.rc_failsafe and p.ap.mode == mode
    assert "Radio Failsafe Cleared" in [t for _, t in p.ap.drain_messages()]


def test_rc_failsafe_disabled_only_reports_and_the_vehicle_holds():
    p = Pilot(FS_THR_ENABLE=0)
    _armed(p, Mode.ALT_HOLD)
    p.hand(throttle=2000)
    p.fly(1.5)
    p.hand(throttle=1500)
    p.fly(1.5)
    p.pwm = None
    p.fly(4.0)                                                             # past RC_OVERRIDE_TIME (3 s) too
    assert p.ap.mode == Mode.ALT_HOLD and p.ap.sticks is None and p.ap.status().failsafe == ""
    z = p.rig.f[2]
    assert max(abs(s.f[2] - z) for s in p.fly(2.0)) < 0.05


def test_rc_failsafe_on_the_ground_disarms():
    p = Pilot()
    _armed(p, Mode.STABILIZE)
    p.pwm = None
    p.fly(1.2)
    assert not p.ap.armed


def test_rc_failsafe_in_guided_carries_on():
    p = Pilot()
    p.rig.tick()
    p.hand()
    p.fly(0.1)
    p.rig.take_off(3.0, seconds=6.0)                                      # (the rig ticks without the pilot)
    p.pwm = None
    p.fly(0.1)
    assert p.ap.mode == Mode.GUIDED and p.ap.rc_failsafe and p.ap.armed
