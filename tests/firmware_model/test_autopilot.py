"""The autopilot (firmware_model.autopilot), flown in-process against the rigid-body simulator.

Lockstep at 400 Hz with two 1/800 s physics steps per tick, no noise, a fake wall clock that advances with the
simulation: every flight here is deterministic. Frames are NWU (x north, y west, z up).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import pytest

import firmware_model.autopilot as autopilot
from firmware_model.airframe import load_fc_airframe
from firmware_model.autopilot import Autopilot, BlendedController, Landed, Mode, Result
from firmware_model.control.controllers import PidController, Setpoint, SlidingModeController
from firmware_model.control.gains import load_preset
from firmware_model.params import ParamError, ParamStore, parameter_table
from firmware_model.settings import load_flight_settings
from hexlink.link.state import EulerState, SensorFrame
from hexlink.link.wire import frame_time_us
from sim.disturbances import DisturbanceSpec, ForceTorque, Wind
from sim.params import load_vehicle
from sim.simulator import Simulator
from tests.states import moved

RATE = 400.0
VEHICLE = load_vehicle()             # the simulated vehicle the rig flies
AIRFRAME = load_fc_airframe()        # the controller's own configuration of it
PRESET = load_preset("default")
SETTINGS = load_flight_settings()
HOVER_U1 = VEHICLE.body.mass_kg * VEHICLE.body.gravity_mps2
LEVEL = SensorFrame(*([0.0] * 12))


class Sample(NamedTuple):
    t: float
    f: tuple[float, ...]          # true state after the tick: x, y, z, vx, vy, vz, roll, pitch, yaw, p, q, r
    landed: Landed
    armed: bool
    mode: Mode
    u1: float                     # the controller's thrust U1 of the tick [N]
    u: tuple[float, ...]          # the whole wrench (U1, U2, U3, U4) of the tick


class Rig:
    """An autopilot and a simulator in lockstep, with the fake wall clock at simulation time."""

    def __init__(self, controller: str = "smc", **params: float):
        self.store = ParamStore(parameter_table(PRESET.smc, PRESET.pid, SETTINGS, controller, RATE, 1))
        self.clock = [0.0]
        self.ap = Autopilot(AIRFRAME, PRESET.smc, PRESET.pid, self.store, RATE, wall_clock=lambda: self.clock[0])
        for name, value in params.items():
            self.store.set(name, value)
        self.sim = Simulator(VEHICLE, "rigid_body", 1 / 800)
        self.k = 0

    def tick(self, n: int = 1, until=None) -> list[Sample]:
        out = []
        ap, sim = self.ap, self.sim
        for _ in range(n):
            self.clock[0] = self.k / RATE
            pwm = ap.step(frame_time_us(self.k, RATE), sim.sensor_frame())
            sim.set_pwm(pwm)
            sim.advance(2)
            self.k += 1
            w = ap.law.last_wrench
            s = Sample(self.k / RATE, sim.true_frame(), ap.landed, ap.armed, ap.mode, w[0], tuple(w))
            out.append(s)
            if until is not None and until(s):
                break
        return out

    def run(self, seconds: float, until=None) -> list[Sample]:
        return self.tick(int(round(seconds * RATE)), until)

    @property
    def f(self) -> tuple[float, ...]:
        return self.sim.true_frame()

    def take_off(self, alt: float = 5.0, seconds: float = 8.0) -> list[Sample]:
        self.tick()
        assert self.ap.set_mode(Mode.GUIDED) == Result("accepted")
        assert self.ap.arm() == Result("accepted")
        assert self.ap.takeoff(alt) == Result("accepted")
        return self.run(seconds)


def snapshot(ap: Autopilot) -> tuple:
    return (ap.armed, ap.mode, ap.landed, tuple(ap.target), ap.z_ref, ap.takeoff_alt, ap.rtl_phase, ap.kind,
            ap.law.controller, ap.changed)


def max_step(values: list[float]) -> float:
    return max(abs(b - a) for a, b in zip(values, values[1:]))


def xy_dist(f: tuple[float, ...], x: float, y: float) -> float:
    return math.hypot(f[0] - x, f[1] - y)


def landed_sequence(samples: list[Sample]) -> list[Landed]:
    seq = []
    for s in samples:
        if not seq or seq[-1] != s.landed:
            seq.append(s.landed)
    return seq


def crafted(**kw: float) -> SensorFrame:
    return SensorFrame(**{k: float(kw.get(k, 0.0)) for k in SensorFrame._fields})


# --- takeoff and GUIDED ----------------------------------------------------------------------------------

CLIMB_MARGIN_MPS = 0.5     # the z law lags the moving reference at first and catches up a little faster


@pytest.mark.parametrize("controller", ["smc", "pid"])
def test_guided_takeoff_to_5_m(controller):
    rig = Rig(controller)
    samples = rig.take_off(5.0, seconds=8.0)
    assert abs(rig.f[2] - 5.0) < 0.3
    assert all(abs(s.f[2] - 5.0) < 0.3 for s in samples[-400:])             # and it stays there
    assert landed_sequence(samples) == [Landed.TAKEOFF, Landed.IN_AIR]
    up = rig.store.get("WPNAV_SPEED_UP") / 100.0
    assert max(s.f[5] for s in samples) <= up + CLIMB_MARGIN_MPS
    # the reference climbs on a trapezoid (PILOT_ACCEL_Z, then WPNAV_SPEED_UP): IN_AIR once it has reached
    # 5 m, 5 / v + v / a after the takeoff
    acc = rig.store.get("PILOT_ACCEL_Z") / 100.0
    t_in_air = next(s.t for s in samples if s.landed == Landed.IN_AIR) - samples[0].t
    assert t_in_air == pytest.approx(5.0 / up + up / acc, abs=0.1)
    mid = [s.f[5] for s in samples if 1.5 < s.f[2] < 3.5]
    assert sum(mid) / len(mid) == pytest.approx(up, abs=0.25)
    assert max(abs(s.f[0]) + abs(s.f[1]) for s in samples) < 0.01         # straight up
    assert min(s.f[2] for s in samples) >= 0.0
    msgs = rig.ap.drain_messages()
    assert (6, "Arming motors") in msgs and (6, "Takeoff to 5 m") in msgs


def test_takeoff_climb_rate_follows_wpnav_speed_up():
    rig = Rig(WPNAV_SPEED_UP=100)
    samples = rig.take_off(3.0, seconds=6.0)
    assert max(s.f[5] for s in samples) <= 1.0 + CLIMB_MARGIN_MPS
    mid = [s.f[5] for s in samples if 1.0 < s.f[2] < 2.0]
    assert sum(mid) / len(mid) == pytest.approx(1.0, abs=0.15)
    assert abs(rig.f[2] - 3.0) < 0.3


def test_takeoff_altitude_is_at_least_pilot_tkoff_alt():
    rig = Rig(PILOT_TKOFF_ALT=400)
    rig.tick()
    rig.ap.set_mode(Mode.GUIDED)
    rig.ap.arm()
    assert rig.ap.takeoff(2.0) == Result("accepted")
    assert rig.ap.target[2] == 4.0
    assert rig.ap.drain_messages()[-1] == (6, "Takeoff to 4 m")
    assert rig.ap.takeoff(2.0) == Result("accepted")                       # a retry of the same takeoff
    assert rig.ap.takeoff(3.0).result == "failed"                          # a different one is not


@pytest.mark.parametrize("controller", ["smc", "pid"])
def test_position_target_reached_and_held(controller):
    rig = Rig(controller)
    rig.take_off(5.0, seconds=8.0)
    assert rig.ap.set_position_target(3.0, -2.0, 5.0) == Result("accepted")
    assert rig.ap.status().target == (3.0, -2.0, 5.0)
    samples = rig.run(8.0)
    assert xy_dist(rig.f, 3.0, -2.0) < 0.3 and abs(rig.f[2] - 5.0) < 0.3
    speed = rig.store.get("WPNAV_SPEED") / 100.0
    assert max(math.hypot(s.f[3], s.f[4]) for s in samples) <= speed + 0.5
    assert all(abs(s.f[2] - 5.0) < 0.3 for s in samples)                    # level flight
    assert all(abs(s.f[6]) < math.radians(25) and abs(s.f[7]) < math.radians(25) for s in samples)
    hold = rig.run(3.0)
    assert all(xy_dist(s.f, 3.0, -2.0) < 0.3 and abs(s.f[2] - 5.0) < 0.3 for s in hold)
    assert max(math.hypot(s.f[3], s.f[4]) for s in hold) < 0.2
    assert rig.ap.landed == Landed.IN_AIR and rig.ap.mode == Mode.GUIDED


def test_position_target_keeps_the_coordinates_given_as_none():
    rig = Rig()
    rig.take_off(3.0, seconds=5.0)
    assert rig.ap.set_position_target(None, None, 4.0) == Result("accepted")
    rig.run(4.0)
    assert abs(rig.f[2] - 4.0) < 0.2 and xy_dist(rig.f, 0.0, 0.0) < 0.1
    assert rig.ap.set_position_target(None, 1.5, None) == Result("accepted")
    assert rig.ap.target == [0.0, 1.5, 4.0]
    rig.run(5.0)
    assert xy_dist(rig.f, 0.0, 1.5) < 0.3 and abs(rig.f[2] - 4.0) < 0.3


@pytest.mark.parametrize("target, result", [
    ((math.nan, 0.0, 5.0), "denied"),
    ((0.0, math.inf, 5.0), "denied"),
    ((0.0, 0.0, -1.0), "denied"),
    ((0.0, 0.0, 1000.5), "denied"),
    ((0.0, 0.0, math.nan), "denied"),
])
def test_bad_position_target_is_denied(target, result):
    rig = Rig()
    rig.take_off(2.0, seconds=2.0)
    before = snapshot(rig.ap)
    assert rig.ap.set_position_target(*target).result == result
    assert snapshot(rig.ap) == before


def test_position_target_before_takeoff_is_temporarily_rejected():
    rig = Rig()
    rig.tick()
    rig.ap.set_mode(Mode.GUIDED)
    assert rig.ap.set_position_target(1.0, 1.0, 2.0).result == "temporarily_rejected"
    rig.ap.arm()
    before = snapshot(rig.ap)
    assert rig.ap.set_position_target(1.0, 1.0, 2.0).result == "temporarily_rejected"
    assert snapshot(rig.ap) == before


# --- LAND, RTL, LOITER -----------------------------------------------------------------------------------

@pytest.mark.parametrize("controller", ["smc", "pid"])
def test_land_descends_at_land_speed_touches_down_and_disarms(controller):
    rig = Rig(controller)
    rig.take_off(3.0, seconds=5.0)
    rig.ap.drain_messages()
    rig.ap.take_changed()
    assert rig.ap.land() == Result("accepted")
    assert rig.ap.mode == Mode.LAND and rig.ap.changed
    t0 = rig.k / RATE
    samples = rig.run(12.0, until=lambda s: not s.armed)
    assert not rig.ap.armed, "LAND did not disarm"
    assert rig.ap.landed == Landed.ON_GROUND and rig.ap.mode == Mode.LAND
    assert landed_sequence(samples) == [Landed.LANDING, Landed.ON_GROUND]
    land_speed = rig.store.get("LAND_SPEED") / 100.0
    mid = [s.f[5] for s in samples if 0.7 < s.f[2] < 2.3]
    assert sum(mid) / len(mid) == pytest.approx(-land_speed, abs=0.05)
    assert min(s.f[5] for s in samples) > -land_speed - 0.2
    assert xy_dist(rig.f, 0.0, 0.0) < 0.1
    # 3 m at LAND_SPEED, then still on the ground for HX_LAND_DET_S
    t_land = rig.k / RATE - t0
    assert t_land == pytest.approx(3.0 / land_speed + rig.store.get("HX_LAND_DET_S"), abs=0.7)
    assert rig.ap.drain_messages() == [(6, "Land complete: disarming")]
    assert rig.ap.changed
    assert rig.ap.status().pwm == (int(VEHICLE.esc.pwm_min_us),) * 6
    assert rig.ap.arm().result == "failed"                                  # LAND is not armable
    # a second flight from where it landed
    assert rig.ap.set_mode(Mode.GUIDED) == Result("accepted")
    assert rig.ap.arm() == Result("accepted")
    assert rig.ap.takeoff(2.0) == Result("accepted")
    rig.run(4.0)
    assert abs(rig.f[2] - 2.0) < 0.3 and rig.ap.landed == Landed.IN_AIR


def test_land_speed_parameter_is_used():
    rig = Rig(LAND_SPEED=100)
    rig.take_off(3.0, seconds=5.0)
    rig.ap.land()
    samples = rig.run(8.0, until=lambda s: not s.armed)
    mid = [s.f[5] for s in samples if 0.7 < s.f[2] < 2.3]
    assert sum(mid) / len(mid) == pytest.approx(-1.0, abs=0.08)
    assert not rig.ap.armed


def test_rtl_climbs_returns_lands_and_disarms():
    rig = Rig(RTL_ALT=800)
    rig.take_off(3.0, seconds=4.0)
    assert rig.ap.set_position_target(4.0, -3.0, 3.0) == Result("accepted")
    rig.run(6.0)
    start = rig.f
    assert xy_dist(start, 4.0, -3.0) < 0.3
    rig.ap.drain_messages()
    assert rig.ap.rtl() == Result("accepted")
    assert rig.ap.mode == Mode.RTL
    samples = rig.run(40.0, until=lambda s: not s.armed)
    assert not rig.ap.armed, "RTL did not disarm"
    assert rig.ap.landed == Landed.ON_GROUND
    assert max(s.f[2] for s in samples) >= 8.0 - 0.05                       # at least RTL_ALT
    i_top = next(i for i, s in enumerate(samples) if s.f[2] >= 7.5)
    assert all(xy_dist(s.f, start[0], start[1]) < 0.3 for s in samples[:i_top])   # climb first, then go home
    assert xy_dist(rig.f, 0.0, 0.0) < 0.3
    assert [t for _, t in rig.ap.drain_messages()] == ["RTL: returning home", "RTL: landing",
                                                        "Land complete: disarming"]
    assert landed_sequence(samples) == [Landed.IN_AIR, Landed.LANDING, Landed.ON_GROUND]
    # it descends only once home
    i_land = next(i for i, s in enumerate(samples) if s.landed == Landed.LANDING)
    assert xy_dist(samples[i_land].f, 0.0, 0.0) < 0.5
    assert all(s.f[2] > 7.0 for s in samples[i_top:i_land])


def test_rtl_above_rtl_alt_returns_at_its_altitude():
    rig = Rig(RTL_ALT=200)
    rig.take_off(3.0, seconds=4.0)
    rig.ap.set_position_target(2.0, 2.0, 3.0)
    rig.run(4.0)
    rig.ap.rtl()
    assert rig.ap.target[2] == pytest.approx(rig.f[2], abs=0.05)
    samples = rig.run(10.0, until=lambda s: s.landed == Landed.LANDING)
    assert rig.ap.landed == Landed.LANDING
    assert all(2.7 < s.f[2] < 3.3 for s in samples)
    assert xy_dist(rig.f, 0.0, 0.0) < 0.5


def test_loiter_holds_the_position_where_it_was_entered():
    rig = Rig()
    rig.take_off(3.0, seconds=4.0)
    assert rig.ap.set_mode(Mode.LOITER) == Result("accepted")
    entry = rig.ap.status().target
    hold = rig.run(3.0)
    assert all(xy_dist(s.f, entry[0], entry[1]) < 0.05 and abs(s.f[2] - entry[2]) < 0.1 for s in hold)


def test_loiter_entered_while_moving_comes_back_and_holds():
    rig = Rig()
    rig.take_off(3.0, seconds=4.0)
    rig.ap.set_position_target(10.0, 0.0, 3.0)
    rig.run(1.5)
    assert rig.f[3] > 1.0                                                     # flying north
    assert rig.ap.set_mode(Mode.LOITER) == Result("accepted")
    entry = rig.ap.status().target
    assert entry[0] < 5.0
    samples = rig.run(6.0)
    assert all(abs(s.f[2] - 3.0) < 0.3 for s in samples)
    assert all(xy_dist(s.f, entry[0], entry[1]) < 0.3 for s in samples[-800:])
    assert math.hypot(rig.f[3], rig.f[4]) < 0.1
    assert rig.ap.set_position_target(0.0, 0.0, 3.0).result == "temporarily_rejected"   # GUIDED only


@pytest.mark.parametrize("mode", [Mode.ALT_HOLD, Mode.STABILIZE])
def test_alt_hold_and_stabilize_hold_altitude_level(mode):
    rig = Rig()
    rig.take_off(3.0, seconds=4.0)
    assert rig.ap.set_mode(mode) == Result("accepted")
    samples = rig.run(3.0)
    assert all(abs(s.f[2] - 3.0) < 0.2 for s in samples)
    assert all(abs(s.f[6]) < 0.02 and abs(s.f[7]) < 0.02 for s in samples)
    assert rig.ap.landed == Landed.IN_AIR


# --- refusals: nothing changes ---------------------------------------------------------------------------

def _ready(mode: Mode = Mode.GUIDED, arm: bool = True) -> Rig:
    rig = Rig()
    rig.tick()
    rig.ap.set_mode(mode)
    if arm:
        assert rig.ap.arm() == Result("accepted")
    rig.tick()
    rig.ap.drain_messages()
    rig.ap.take_changed()
    return rig


def _refused(rig: Rig, call, result: str, text: str) -> None:
    before = snapshot(rig.ap)
    r = call()
    assert r.result == result
    assert text in r.text
    assert snapshot(rig.ap) == before
    assert rig.ap.drain_messages() == [(4, r.text)]                         # a warning saying why


def test_takeoff_while_disarmed_fails():
    rig = _ready(arm=False)
    _refused(rig, lambda: rig.ap.takeoff(5.0), "failed", "not armed")


@pytest.mark.parametrize("mode", [Mode.LOITER, Mode.STABILIZE, Mode.ALT_HOLD])
def test_takeoff_outside_guided_fails(mode):
    rig = _ready(mode)
    _refused(rig, lambda: rig.ap.takeoff(5.0), "failed", "needs GUIDED")


@pytest.mark.parametrize("alt", [math.nan, math.inf, -math.inf, -1.0, 0.0, 1000.001, 1e9, "5", None])
def test_takeoff_altitude_out_of_range_is_denied(alt):
    rig = _ready()
    _refused(rig, lambda: rig.ap.takeoff(alt), "denied", "Takeoff: altitude")
    rig2 = _ready(arm=False)                                                 # denied before anything else
    assert rig2.ap.takeoff(alt).result == "denied"


def test_takeoff_while_flying_fails():
    rig = Rig()
    rig.take_off(2.0, seconds=3.0)
    rig.ap.drain_messages()
    rig.ap.take_changed()
    _refused(rig, lambda: rig.ap.takeoff(4.0), "failed", "already flying")


@pytest.mark.parametrize("number", [1, 7, 8, 13, 99, -1, 2 ** 32])
def test_unknown_mode_fails_and_keeps_the_mode(number):
    rig = _ready(Mode.LOITER)
    _refused(rig, lambda: rig.ap.set_mode(number), "failed", "unknown mode")
    assert rig.ap.mode == Mode.LOITER


def test_same_mode_is_accepted_without_change():
    rig = _ready(Mode.GUIDED)
    before = snapshot(rig.ap)
    assert rig.ap.set_mode(Mode.GUIDED) == Result("accepted")
    assert snapshot(rig.ap) == before and not rig.ap.changed
    assert rig.ap.set_mode(4.0) == Result("accepted")


@pytest.mark.parametrize("mode", [Mode.LAND, Mode.RTL])
def test_arm_in_land_or_rtl_fails(mode):
    rig = _ready(mode, arm=False)
    _refused(rig, rig.ap.arm, "failed", "not armable")
    assert not rig.ap.armed


def test_arm_before_any_frame_fails():
    rig = Rig()
    rig.ap.set_mode(Mode.GUIDED)
    rig.ap.drain_messages()
    rig.ap.take_changed()
    _refused(rig, rig.ap.arm, "failed", "PreArm: no sensor frames")
    st = rig.ap.status()
    assert st.frame is None and not st.sim_link_ok and not st.prearm_ok
    assert rig.ap.arm(force=True).result == "failed"                        # not even forced


def test_arm_fails_once_the_simulator_link_has_timed_out():
    rig = _ready(arm=False)
    timeout = rig.store.get("HX_SIM_TIMEOUT")
    last = rig.clock[0]
    rig.clock[0] = last + timeout                                            # just within
    assert rig.ap.status().sim_link_ok
    rig.clock[0] = last + timeout + 0.01                                     # past it
    assert not rig.ap.status().sim_link_ok and not rig.ap.status().prearm_ok
    _refused(rig, rig.ap.arm, "failed", "PreArm: no sensor frames")
    _refused(rig, lambda: rig.ap.arm(force=True), "failed", "no sensor frames")
    rig.store.set("ARMING_CHECK", 0)                                         # never skips the link check
    _refused(rig, rig.ap.arm, "failed", "PreArm: no sensor frames")
    rig.store.set("HX_SIM_TIMEOUT", 2.0)                                     # a longer timeout: fine again
    assert rig.ap.arm() == Result("accepted")


def test_arm_fails_while_leaning_in_the_simulator():
    rig = Rig()
    a = math.radians(20.0)
    rig.sim.x = moved(rig.sim.x, slice(6, 8), (math.cos(a / 2), math.sin(a / 2)))   # rolled 20 deg on the ground
    rig.tick()
    assert rig.ap.frame[6] > math.radians(15)
    rig.ap.set_mode(Mode.GUIDED)
    rig.ap.drain_messages()
    rig.ap.take_changed()
    assert rig.ap.status().sim_link_ok and not rig.ap.status().prearm_ok
    _refused(rig, rig.ap.arm, "failed", "PreArm: leaning more than 10 deg")


@pytest.mark.parametrize("lean", [dict(roll=0.2), dict(roll=-0.2), dict(pitch=0.2), dict(pitch=-0.2)])
def test_arm_fails_while_leaning_on_a_crafted_frame(lean):
    rig = Rig()
    rig.ap.step(0, crafted(**lean))
    rig.ap.set_mode(Mode.GUIDED)
    rig.ap.drain_messages()
    rig.ap.take_changed()
    _refused(rig, rig.ap.arm, "failed", "leaning")
    rig.store.set("HX_ARM_TILT", 15)                                         # 0.2 rad = 11.5 deg < 15
    assert rig.ap.arm() == Result("accepted")


@pytest.mark.parametrize("frame", [crafted(z=1.0), crafted(vx=0.5), crafted(vz=-0.4)])
def test_arm_fails_when_not_landed_and_still(frame):
    rig = Rig()
    rig.ap.step(0, frame)
    rig.ap.drain_messages()
    _refused(rig, rig.ap.arm, "failed", "not landed and still")


def test_arming_check_0_skips_the_lean_check_only():
    rig = Rig()
    rig.ap.step(0, crafted(roll=0.5))
    rig.ap.set_mode(Mode.GUIDED)
    assert rig.ap.arm().result == "failed"
    rig.store.set("ARMING_CHECK", 0)
    assert rig.ap.status().prearm_ok
    assert rig.ap.arm() == Result("accepted")


def test_force_arm_skips_the_lean_check_and_the_mode():
    rig = Rig()
    rig.ap.step(0, crafted(pitch=0.5))
    rig.ap.set_mode(Mode.RTL)
    assert rig.ap.arm(force=True) == Result("accepted")


def test_disarm_in_flight_needs_force():
    rig = Rig()
    rig.take_off(2.0, seconds=3.0)
    rig.ap.drain_messages()
    rig.ap.take_changed()
    _refused(rig, rig.ap.disarm, "failed", "flying")
    assert rig.ap.armed
    assert rig.ap.disarm(force=True) == Result("accepted")
    assert not rig.ap.armed and rig.ap.changed
    assert rig.ap.drain_messages() == [(6, "Disarming motors")]
    rig.tick()
    assert rig.ap.status().pwm == (int(VEHICLE.esc.pwm_min_us),) * 6
    assert rig.ap.disarm() == Result("accepted")                             # already disarmed


def test_landed_state_returns_to_on_ground_after_a_forced_disarm_and_fall():
    rig = Rig()
    rig.take_off(2.0, seconds=3.0)
    assert rig.ap.disarm(force=True) == Result("accepted")
    rig.run(3.0)
    assert rig.f[2] == 0.0 and abs(rig.f[5]) < 0.01                           # lying on the ground
    assert rig.ap.status().landed == Landed.ON_GROUND


# --- auto-disarm -----------------------------------------------------------------------------------------

def test_auto_disarm_after_disarm_delay_on_the_ground():
    rig = _ready(arm=False)
    rig.store.set("DISARM_DELAY", 2)
    assert rig.ap.arm() == Result("accepted")
    t_arm = rig.ap.armed_at
    samples = rig.run(3.0, until=lambda s: not s.armed)
    assert not rig.ap.armed
    assert rig.ap.t - t_arm == pytest.approx(2.0, abs=1.5 / RATE)
    assert rig.ap.landed == Landed.ON_GROUND and rig.ap.changed
    assert (6, "Disarming: armed on the ground without takeoff") in rig.ap.drain_messages()
    assert all(s.landed == Landed.ON_GROUND for s in samples)
    assert max(s.f[2] for s in samples) == 0.0                               # idle spin: no lift-off


def test_idle_pwm_while_armed_on_the_ground():
    rig = _ready()
    rig.tick()
    assert rig.ap.status().pwm == (1100,) * 6                               # MOT_SPIN_ARM 0.1 of 1000..2000


def test_no_auto_disarm_when_disarm_delay_is_0():
    rig = _ready(arm=False)
    rig.store.set("DISARM_DELAY", 0)
    rig.ap.arm()
    rig.run(4.0)
    assert rig.ap.armed and rig.ap.landed == Landed.ON_GROUND


def test_no_auto_disarm_after_takeoff():
    rig = Rig(DISARM_DELAY=2)
    samples = rig.take_off(2.0, seconds=4.0)
    assert all(s.armed for s in samples)


def test_land_mode_on_the_ground_disarms_at_once():
    rig = _ready()
    rig.ap.land()
    rig.tick()
    assert not rig.ap.armed
    assert (6, "Land complete: disarming") in rig.ap.drain_messages()


# --- status, messages, changed ---------------------------------------------------------------------------

def test_status_fields():
    rig = Rig()
    st = rig.ap.status()
    assert (st.armed, st.mode, st.landed, st.frame, st.t_s) == (False, Mode.STABILIZE, Landed.ON_GROUND, None, 0.0)
    assert st.pwm == (1000,) * 6 and st.controller == "smc" and st.target == (0.0, 0.0, 0.0)
    assert not st.sim_link_ok and not st.prearm_ok
    rig.tick()
    st = rig.ap.status()
    assert st.sim_link_ok and st.prearm_ok and st.frame == rig.ap.frame
    rig.take_off(2.0, seconds=1.0)
    st = rig.ap.status()
    assert st.armed and st.mode == Mode.GUIDED and st.landed == Landed.TAKEOFF
    assert st.t_s == pytest.approx((rig.k - 1) / RATE, abs=1e-6)              # the last frame's time
    assert st.frame == rig.ap.frame and len(st.frame) == 12
    assert len(st.pwm) == 6 and all(1000 < p < 2000 for p in st.pwm)
    assert st.sim_link_ok
    assert not st.prearm_ok                                                  # airborne: not "landed and still"
    assert st.target == (0.0, 0.0, 2.0)
    assert Rig("pid").ap.status().controller == "pid"


def test_messages_are_drained_once():
    rig = _ready(arm=False)
    rig.ap.arm()
    rig.ap.takeoff(math.nan)
    msgs = rig.ap.drain_messages()
    assert msgs[0] == (6, "Arming motors")
    assert msgs[1][0] == 4 and "Takeoff" in msgs[1][1]
    assert rig.ap.drain_messages() == []


def test_changed_is_set_on_arm_disarm_and_mode_change_only():
    rig = _ready(arm=False)
    rig.ap.takeoff(5.0)                                                      # refused
    rig.ap.set_mode(77)                                                      # refused
    rig.tick(10)
    assert not rig.ap.changed
    rig.ap.arm()
    assert rig.ap.changed
    rig.ap.take_changed()
    rig.ap.set_mode(Mode.LOITER)
    assert rig.ap.changed
    rig.ap.take_changed()
    rig.ap.disarm()
    assert rig.ap.changed


# --- controller switching and live gains -----------------------------------------------------------------

BUMP_N = 0.1      # bound on the extra tick-to-tick change of U1 a controller switch may cause (hover U1 ~ 17.9 N)


@pytest.mark.parametrize("blend_s", [0.5, 0.0])
def test_bumpless_switch_smc_to_pid_and_back(blend_s):
    rig = Rig("smc", HX_BLEND_S=blend_s)
    rig.take_off(5.0, seconds=8.0)
    steady = rig.run(1.0)
    steady_step = max_step([s.u1 for s in steady])
    rig.ap.drain_messages()

    rig.store.set("HX_CTRL", 1)
    assert rig.ap.kind == "pid" and rig.ap.status().controller == "pid"
    assert isinstance(rig.ap.law.controller, BlendedController) is (blend_s > 0)
    assert rig.ap.drain_messages() == [(6, f"Controller: PID (cross-fade {blend_s:g} s)")]
    to_pid = rig.run(2.0)
    assert isinstance(rig.ap.law.controller, PidController)                  # the cross-fade has ended
    rig.store.set("HX_CTRL", 0)
    assert rig.ap.kind == "smc"
    to_smc = rig.run(2.0)
    assert isinstance(rig.ap.law.controller, SlidingModeController)

    for window in (to_pid, to_smc):
        u1 = [steady[-1].u1] + [s.u1 for s in window]
        assert max_step(u1) <= steady_step + BUMP_N
        assert all(abs(s.f[2] - 5.0) < 0.2 for s in window)
        assert all(abs(s.u1 - HOVER_U1) < 1.0 for s in window)


MANOEUVRE_BUMP_N = 0.05   # the same, on every wrench component, switching in the middle of a horizontal move


@pytest.mark.parametrize("first, blend_s", [("smc", 0.5), ("smc", 0.0), ("pid", 0.5)])
def test_bumpless_switch_in_the_middle_of_a_manoeuvre(first, blend_s):
    """Flying to a target 7 m away, banked: the PID's integrator preset (SMC -> PID) and the cross-fade
    (PID -> SMC) keep every component of the wrench continuous. (PID -> SMC with HX_BLEND_S = 0 is a plain
    switch to a stateless law and may jump: docs/autopilot.md.)"""
    rig = Rig(first, HX_BLEND_S=blend_s)
    rig.take_off(5.0, seconds=6.0)
    rig.ap.set_position_target(6.0, -4.0, 5.0)
    before = rig.run(1.0)
    assert math.hypot(rig.f[3], rig.f[4]) > 1.0                              # well under way
    rig.store.set("HX_CTRL", 1 if first == "smc" else 0)
    after = rig.run(1.0)
    for i in range(4):
        steady = max_step([s.u[i] for s in before[-200:]])
        assert max_step([before[-1].u[i]] + [s.u[i] for s in after]) <= steady + MANOEUVRE_BUMP_N, f"U{i + 1}"
    assert all(abs(s.f[2] - 5.0) < 0.2 for s in after)
    rig.run(7.0)
    assert xy_dist(rig.f, 6.0, -4.0) < 0.3                                   # and it still gets there


def test_cross_fade_lasts_hx_blend_s():
    rig = Rig("smc", HX_BLEND_S=0.5)
    rig.take_off(3.0, seconds=4.0)
    rig.store.set("HX_CTRL", 1)
    blend = rig.ap.law.controller
    assert isinstance(blend, BlendedController) and blend.steps == 200
    rig.tick(200)
    assert blend.done and rig.ap.law.controller is blend
    rig.tick()
    assert rig.ap.law.controller is blend.new


def test_switch_while_disarmed_is_immediate():
    rig = _ready(arm=False)
    rig.store.set("HX_CTRL", 1)
    assert isinstance(rig.ap.law.controller, PidController)
    assert rig.ap.arm() == Result("accepted")
    assert rig.ap.law.controller.state == [0.0] * 8                          # reset on arming
    rig.store.set("HX_CTRL", 1)                                              # same controller: nothing
    assert isinstance(rig.ap.law.controller, PidController)


def test_live_smc_gain_change_takes_effect():
    rig = Rig("smc")
    rig.take_off(5.0, seconds=8.0)
    old_ctrl = rig.ap.law.controller
    meas, sp = EulerState(*((0.0, 0.0, 4.0) + (0.0,) * 9)), Setpoint(z=5.0)    # 1 m below the reference
    s_old = old_ctrl.sliding_variables(meas, sp)[0]
    assert rig.store.set("SMC_Z_LAMBDA", 3.0) == 3.0
    ctrl = rig.ap.law.controller
    assert ctrl is not old_ctrl and isinstance(ctrl, SlidingModeController)
    assert rig.ap.smc.z.lam == 3.0 and ctrl.gains.z.lam == 3.0
    assert ctrl.sliding_variables(meas, sp)[0] == pytest.approx(2.0 * s_old)
    assert ctrl.gains.roll == PRESET.smc.roll
    samples = rig.run(2.0)
    assert all(abs(s.f[2] - 5.0) < 0.1 for s in samples)


@pytest.mark.parametrize("name, value", [("SMC_Z_LAMBDA", 0.0), ("SMC_Z_LAMBDA", math.nan), ("SMC_Z_LAMBDA", -3.0),
                                         ("PID_Z_N", 0.0), ("SMC_RLL_DELTA", math.inf), ("LAND_SPEED", 0)])
def test_invalid_gain_is_refused_and_the_old_value_kept(name, value):
    rig = Rig("smc")
    rig.take_off(2.0, seconds=1.0)
    ctrl, smc, pid, settings = rig.ap.law.controller, rig.ap.smc, rig.ap.pid, rig.ap.settings
    old = rig.store.get(name)
    with pytest.raises(ParamError):
        rig.store.set(name, value)
    assert rig.store.get(name) == old
    assert rig.ap.law.controller is ctrl and rig.ap.smc is smc and rig.ap.pid is pid
    assert rig.ap.settings is settings


def test_gain_the_controller_refuses_keeps_the_old_value(monkeypatch):
    """A value in range that the gains' own validation refuses: the store puts the old value back."""

    rig = Rig("smc")
    rig.tick()
    ctrl = rig.ap.law.controller

    def refuse(*args):
        raise ValueError("gain refused")

    monkeypatch.setattr(autopilot, "gains_from", refuse)
    with pytest.raises(ValueError, match="gain refused"):
        rig.store.set("SMC_Z_KD", 30.0)
    assert rig.store.get("SMC_Z_KD") == PRESET.smc.z.k_d
    assert rig.ap.law.controller is ctrl


def test_live_pid_gain_change_is_bumpless():
    """New PID gains in flight: the integrators are re-preset so the output carries on where it was."""
    rig = Rig("pid")
    rig.take_off(5.0, seconds=8.0)
    before = rig.ap.law.last_wrench
    rig.store.set("PID_Z_KP", 9.0)
    rig.store.set("PID_Z_KI", 3.0)
    ctrl = rig.ap.law.controller
    assert isinstance(ctrl, PidController) and ctrl.gains.z.kp == 9.0 and ctrl.gains.z.ki == 3.0
    samples = rig.run(2.0)
    assert abs(samples[0].u1 - before[0]) < 0.1
    assert all(abs(s.f[2] - 5.0) < 0.2 for s in samples)


def test_flight_setting_change_takes_effect():
    rig = Rig()
    rig.store.set("LAND_SPEED", 100)
    rig.store.set("ANGLE_MAX", 1000)
    assert rig.ap.settings.land_speed_mps == pytest.approx(1.0)
    assert rig.ap.settings.angle_max_deg == pytest.approx(10.0)
    rig.take_off(3.0, seconds=4.0)
    rig.ap.set_position_target(20.0, 0.0, 3.0)
    samples = rig.run(3.0)
    assert max(abs(s.f[7]) for s in samples) < math.radians(12)             # ANGLE_MAX limits the lean


def test_hover_feedforward_toggle_in_flight_is_bumpless():
    rig = Rig("pid")
    rig.take_off(5.0, seconds=8.0)
    steady = rig.run(0.5)
    rig.store.set("HX_PID_FF", 0)
    after = rig.run(3.0)
    u1 = [steady[-1].u1] + [s.u1 for s in after]
    assert max_step(u1) <= max_step([s.u1 for s in steady]) + 0.5
    assert all(abs(s.f[2] - 5.0) < 0.2 for s in after)


# --- the z reference at the end of an altitude change ----------------------------------------------------

def _thrust_during_takeoff(controller: str) -> list[float]:
    rig = Rig(controller)
    samples = rig.take_off(5.0, seconds=6.0)
    return [s.u1 for s in samples if s.f[2] > 0.5]                          # airborne


def test_pid_thrust_stays_smooth_through_the_end_of_the_climb():
    u1 = _thrust_during_takeoff("pid")
    assert min(u1) > 0.25 * HOVER_U1
    assert max_step(u1) < 2.0


def test_smc_thrust_stays_smooth_through_the_end_of_the_climb():
    u1 = _thrust_during_takeoff("smc")
    assert min(u1) > 0.25 * HOVER_U1                                         # no motor cut in a 1.5 m/s climb
    assert max_step(u1) < 2.0


@pytest.mark.parametrize("controller", ["smc", "pid"])
def test_position_hold_against_wind_and_a_push(controller):
    """The outer loop holds station: 3 m/s steady wind with gusts, and a 2 N sideways push for 1 s."""
    rig = Rig(controller)
    rig.sim = Simulator(VEHICLE, "rigid_body", 1 / 800, DisturbanceSpec(
        forces=(ForceTorque(12.0, 13.0, force_N=(0.0, 2.0, 0.0)),),
        wind=Wind(steady_mps=(3.0, 0.0, 0.0), gust_amplitude_mps=(1.0, 1.0, 0.0), seed=3)))
    rig.take_off(5.0, seconds=8.0)
    samples = rig.run(12.0)
    drift = max(xy_dist(s.f, 0.0, 0.0) for s in samples)
    assert drift < 0.6
    assert xy_dist(samples[-1].f, 0.0, 0.0) < 0.25
    assert all(abs(s.f[2] - 5.0) < 0.3 for s in samples)


# --- the crash check (FS_CRASH_CHECK) ------------------------------------------------------------------------------

def _texts(ap: Autopilot) -> list[tuple[int, str]]:
    return ap.drain_messages()


def test_absurd_gains_crash_the_vehicle_and_the_crash_check_disarms_it():
    """SMC_RLL_KD 10000 and SMC_RLL_LAMBDA 1000 are accepted (in range) but cannot fly: the vehicle flips and
    falls; the crash check disarms it 2 s after it is 30 degrees off its demand and not climbing."""
    rig = Rig()
    rig.take_off(5.0, 8.0)
    _texts(rig.ap)
    assert rig.store.set("SMC_RLL_KD", 10000) and rig.store.set("SMC_RLL_LAMBDA", 1000)
    samples = rig.run(10.0, until=lambda s: not s.armed)
    texts = _texts(rig.ap)
    assert not rig.ap.armed and (0, "Crash: disarming") in texts, texts
    assert rig.ap.crashes == 1 and rig.ap.pwm == (rig.ap.esc_min,) * 6
    tilted = [s for s in samples if max(abs(s.f[6]), abs(s.f[7])) > math.radians(30)]
    assert tilted and samples[-1].t - tilted[0].t >= 2.0 - 1e-9        # not before 2 s of the condition
    assert samples[-1].t - tilted[0].t < 6.0


def test_no_crash_check_when_it_is_off_and_none_in_an_ordinary_flight():
    rig = Rig(FS_CRASH_CHECK=0)
    rig.take_off(5.0, 8.0)
    assert rig.store.set("SMC_RLL_KD", 10000) and rig.store.set("SMC_RLL_LAMBDA", 1000)
    rig.run(6.0)
    assert rig.ap.armed and rig.ap.crashes == 0                         # lying on the ground, armed: as before
    calm = Rig()
    calm.take_off(5.0, 8.0)
    assert calm.ap.set_mode(Mode.LAND) == Result("accepted")
    calm.run(15.0, until=lambda s: not s.armed)
    assert calm.ap.crashes == 0 and not calm.ap.armed


def test_a_motor_signal_blackout_that_drops_the_vehicle_level_is_no_crash():
    """The ESCs stop (no motor signal) for 1.5 s while the vehicle is rolled 40 degrees: it falls from 2 m and the
    ground levels it; that is a hard landing, not a crash (never 2 s off its demand), so it stays armed and climbs
    back once the signal returns. (On a vehicle that stays on its side, the check fires: the absurd-gains test.)"""
    rig = Rig()
    rig.take_off(2.0, 6.0)
    _texts(rig.ap)
    rig.sim.x = rig.sim.plant.apply_jump(rig.sim.x, (0.0, 0.0, 0.0), (math.radians(40), 0.0, 0.0))
    lowest = math.inf
    for _ in range(int(1.5 * RATE)):                                   # 1.5 s with the motors stopped
        rig.clock[0] = rig.k / RATE
        rig.ap.step(frame_time_us(rig.k, RATE), rig.sim.sensor_frame())
        rig.sim.set_pwm([1000] * 6)
        rig.sim.advance(2)
        rig.k += 1
        lowest = min(lowest, rig.f[2])
    rig.run(8.0)
    assert lowest == 0.0 and rig.ap.armed and rig.ap.crashes == 0
    assert abs(rig.f[2] - 2.0) < 0.05 and not any("Crash" in t for _, t in _texts(rig.ap))


# --- the GCS failsafe: ArduCopter's numbers and default ----------------------------------------------------------

def test_the_gcs_failsafe_is_off_by_default_as_in_arducopter():
    rig = Rig()
    assert rig.store.get("FS_GCS_ENABLE") == 0
    rig.take_off()
    rig.ap.gcs_lost()                                   # `hexlink watch` closed in flight: nothing happens
    assert rig.ap.mode == Mode.GUIDED and rig.ap.armed
    assert not any("GCS" in text for _, text in rig.ap.drain_messages())


@pytest.mark.parametrize("action, mode", [(1, Mode.RTL), (2, Mode.RTL), (3, Mode.RTL), (6, Mode.RTL),
                                          (4, Mode.LAND), (5, Mode.LAND), (7, Mode.LAND)])
def test_a_lost_ground_station_does_what_fs_gcs_enable_says(action, mode):
    rig = Rig(FS_GCS_ENABLE=action)
    rig.take_off()
    rig.ap.gcs_lost()
    assert rig.ap.mode == mode
    said = "landing" if mode == Mode.LAND else "returning home"
    assert f"Failsafe: GCS heartbeat lost, {said}" in [text for _, text in rig.ap.drain_messages()]
