"""The battery monitor and failsafes (firmware_model.battery, Autopilot.battery_report), in-process: the autopilot
flies the rigid-body simulator, whose pack (sim.battery) reports over the sim link's BATTERY_STATUS encoding every
40 ticks (10 Hz), as the simulator process sends it; or crafted reports where a case needs exact values."""

from __future__ import annotations

import pytest

from firmware_model.battery import BatteryMonitor
from firmware_model.interface import Landed, Mode
from hexlink.link.config import apply_overrides
from hexlink.link.state import BatteryReport
from hexlink.link.wire import SIM_COMPONENT_ID, Codec, decode_battery_status, encode_battery_status, frame_time_us
from sim.simulator import Simulator
from tests.firmware_model.test_autopilot import RATE, VEHICLE
from tests.firmware_model.test_autopilot import Rig as FlightRig

# The failsafes as a setup guide sets them for the shipped 4S 5000 mAh pack (ArduCopter's defaults, hexlink's too,
# have them all off): low at 3.5 V a cell or 1000 mAh left (RTL), critical at 3.3 V a cell or 500 mAh (LAND).
SET_UP = {"BATT_LOW_VOLT": 14.0, "BATT_LOW_MAH": 1000, "BATT_CRT_VOLT": 13.2, "BATT_CRT_MAH": 500,
          "BATT_FS_LOW_ACT": 2, "BATT_FS_CRT_ACT": 1}

EVERY = 40                     # ticks between reports: sim.process.BATTERY_REPORT_HZ at 400 Hz


class Rig(FlightRig):
    """The autopilot rig with the failsafes set up (``SET_UP``; ``set_up=False``: the defaults), ``params`` over
    them."""

    def __init__(self, controller: str = "smc", set_up: bool = True, **params: float):
        super().__init__(controller, **({**SET_UP, **params} if set_up else params))


class PackRig(Rig):
    """The autopilot rig with a pack of ``capacity_mah`` in the simulator, reported over the wire encoding."""

    def __init__(self, capacity_mah: float = 5000.0, **params: float):
        super().__init__(**params)
        vehicle = apply_overrides(VEHICLE, [f"battery.capacity_mah={capacity_mah}"], "vehicle")
        self.sim = Simulator(vehicle, "rigid_body", 1 / 800)
        self.codec = Codec(1, SIM_COMPONENT_ID)
        self.texts: list[str] = []

    def tick(self, n: int = 1, until=None):
        out = []
        for _ in range(n):
            if self.k % EVERY == 0:
                b = self.sim.battery
                (msg,) = self.codec.parse(encode_battery_status(self.codec, b.voltage_v, b.current_a,
                                                                b.consumed_mah, b.energy_j, b.remaining_pct()))
                self.ap.battery_report(frame_time_us(self.k, RATE), decode_battery_status(msg))
            s = super().tick(1)[0]
            self.sim.discharge(1 / RATE)
            self.texts += [text for _, text in self.ap.drain_messages()]
            out.append(s)
            if until is not None and until(s):
                break
        return out


def _flying(rig: Rig, alt: float = 3.0) -> Rig:
    rig.tick()
    assert rig.ap.set_mode(Mode.GUIDED).result == "accepted" and rig.ap.arm().result == "accepted"
    assert rig.ap.takeoff(alt).result == "accepted"
    rig.run(6.0)
    return rig


def report(v: float = 16.0, current: float | None = 13.0, used: float | None = 100.0) -> BatteryReport:
    return BatteryReport(v, current, used, None)


def test_the_low_capacity_failsafe_lands_the_vehicle_and_it_disarms():
    rig = _flying(PackRig(capacity_mah=100, BATT_CAPACITY=100, BATT_LOW_MAH=60, BATT_CRT_MAH=0, BATT_FS_LOW_ACT=1))
    rig.run(30.0, until=lambda s: s.mode == Mode.LAND)
    assert rig.ap.mode == Mode.LAND and rig.ap.battery.level == 1
    used = rig.ap.battery.consumed_mah
    assert 40.0 <= used < 40.0 + 14.0 * EVERY / RATE / 3.6 + 1       # within a report (and the wire's 1 mAh)
    low = next(t for t in rig.texts if t.startswith("Battery 1 is low"))
    assert low == f"Battery 1 is low {rig.ap.battery.report.voltage_v:.2f}V used {used:.0f} mAh"
    assert "Battery Failsafe - LAND" in rig.texts and rig.ap.status().failsafe == "battery"
    rig.run(15.0, until=lambda s: not s.armed)
    assert not rig.ap.armed and rig.f[2] < 0.05 and "Land complete: disarming" in rig.texts


def test_the_low_voltage_failsafe_waits_batt_low_timer_then_returns_home():
    rig = _flying(PackRig(BATT_LOW_TIMER=3))
    rig.store.set("BATT_LOW_VOLT", 16.6)                 # in the hover the full pack sags to about 16.45 V
    first_below = None
    for _ in range(int(8 * RATE) // EVERY):
        rig.tick(EVERY)
        if first_below is None and rig.ap.battery.report.voltage_v < 16.6:
            first_below = rig.ap.battery.t_s
        if rig.ap.mode == Mode.RTL:
            break
    assert first_below is not None and rig.ap.mode == Mode.RTL
    assert rig.ap.battery.t_s - first_below == pytest.approx(3.0, abs=1e-6)   # reports at 10 Hz: on the timer
    assert any(t.startswith("Battery 1 is low 16.") for t in rig.texts) and "Battery Failsafe - RTL" in rig.texts


def test_a_voltage_dip_shorter_than_the_timer_sets_off_nothing():
    rig = _flying(Rig(BATT_LOW_TIMER=2))
    ap = rig.ap
    t0 = int(ap.t * 1e6)
    for k in range(15):                                   # 1.5 s below BATT_LOW_VOLT (14.0), then back up
        ap.battery_report(t0 + k * 100_000, report(v=13.9))
    ap.battery_report(t0 + 1_500_000, report(v=15.0))
    for k in range(15):                                   # and again: the timer started afresh
        ap.battery_report(t0 + 1_600_000 + k * 100_000, report(v=13.9))
    assert ap.battery.level == 0 and ap.mode == Mode.GUIDED
    ap.battery_report(t0 + 3_700_000, report(v=13.9))     # 2.1 s into the second dip
    assert ap.battery.level == 1 and ap.mode == Mode.RTL


def test_critical_after_low_escalates_rtl_to_land_and_never_back():
    rig = _flying(Rig(BATT_CAPACITY=1000, BATT_LOW_MAH=300, BATT_CRT_MAH=100))
    ap, t = rig.ap, int(rig.ap.t * 1e6)
    ap.battery_report(t, report(used=750))
    assert ap.battery.level == 1 and ap.mode == Mode.RTL                 # BATT_FS_LOW_ACT 2
    ap.battery_report(t + 100_000, report(used=950))
    assert ap.battery.level == 2 and ap.mode == Mode.LAND                # BATT_FS_CRT_ACT 1
    texts = [text for _, text in ap.drain_messages()]
    assert "Battery 1 is critical 16.00V used 950 mAh" in texts
    ap.battery_report(t + 200_000, report(used=100))                     # a failsafe stays
    assert ap.battery.level == 2 and ap.mode == Mode.LAND


def test_a_lower_priority_action_after_a_higher_one_is_announced_but_not_taken():
    rig = _flying(Rig(BATT_CAPACITY=1000, BATT_LOW_MAH=300, BATT_CRT_MAH=100, BATT_FS_LOW_ACT=1,
                      BATT_FS_CRT_ACT=2))
    ap, t = rig.ap, int(rig.ap.t * 1e6)
    ap.battery_report(t, report(used=750))
    assert ap.mode == Mode.LAND
    ap.battery_report(t + 100_000, report(used=950))
    assert ap.battery.level == 2 and ap.mode == Mode.LAND                # RTL is below LAND: not taken
    assert any(text.startswith("Battery 1 is critical") for _, text in ap.drain_messages())


def test_already_landing_the_landing_goes_on():
    rig = _flying(Rig(BATT_CAPACITY=1000, BATT_LOW_MAH=300))
    ap = rig.ap
    ap.set_mode(Mode.LAND)
    rig.run(0.5)
    ap.drain_messages()
    ap.battery_report(int(ap.t * 1e6), report(used=800))
    assert ap.mode == Mode.LAND and "Battery Failsafe - Continuing Landing" in [t for _, t in ap.drain_messages()]


def test_armed_on_the_ground_a_failsafe_disarms_and_blocks_arming():
    rig = Rig(BATT_CAPACITY=1000, BATT_LOW_MAH=300)
    rig.tick()
    ap = rig.ap
    ap.set_mode(Mode.GUIDED)
    assert ap.arm().result == "accepted"
    ap.battery_report(int(ap.t * 1e6), report(used=800))
    assert not ap.armed and "Battery Failsafe - Disarming" in [t for _, t in ap.drain_messages()]
    assert ap.arm().text == "PreArm: Battery failsafe"
    ap.simulator_reset()                                              # a new simulator: a new pack
    rig.tick()
    assert ap.battery.level == 0 and ap.battery.report is None and ap.arm().result == "accepted"


def test_arming_is_refused_below_a_threshold_and_a_terminate_stops_the_motors():
    rig = Rig()
    rig.tick()
    ap = rig.ap
    ap.set_mode(Mode.GUIDED)
    ap.battery_report(0, report(v=13.0))
    assert ap.arm().text == "PreArm: Battery 1 low voltage failsafe"
    rig = _flying(Rig(BATT_CAPACITY=1000, BATT_LOW_MAH=300, BATT_CRT_MAH=0, BATT_FS_LOW_ACT=5))
    rig.ap.battery_report(int(rig.ap.t * 1e6), report(used=800))
    assert not rig.ap.armed and rig.ap.landed != Landed.ON_GROUND          # terminated in the air


def test_without_reports_or_with_the_monitor_off_the_pack_is_unknown_and_nothing_fires():
    rig = _flying(Rig())
    assert rig.ap.status().battery is None and rig.ap.battery.prearm_failure() is None
    rig = _flying(Rig(BATT_MONITOR=0, BATT_CAPACITY=1000, BATT_LOW_MAH=300))
    rig.ap.battery_report(int(rig.ap.t * 1e6), report(v=10.0, used=999))
    assert rig.ap.status().battery is None and rig.ap.mode == Mode.GUIDED


def test_a_monitor_that_measures_only_the_current_integrates_it_and_telemetry_follows():
    rig = Rig()
    m = BatteryMonitor(rig.store)
    m.update(1.0, BatteryReport(16.0, 36.0, None, None))
    m.update(2.0, BatteryReport(15.9, 36.0, None, None))
    m.update(3.0, BatteryReport(15.8, 18.0, None, None))
    assert m.consumed_mah == pytest.approx(20.0)                         # 2 s at 36 A
    st = m.state(3.0)
    assert st.voltage_v == 15.8 and st.current_a == 18.0 and st.remaining_pct == 100 and st.healthy
    assert not m.state(9.0).healthy                                      # reports stopped 6 s ago
    m.update(4.0, BatteryReport(15.8, None, None, 42))
    assert m.state(4.0).remaining_pct == 100                             # BATT_CAPACITY and the charge drawn first


def test_at_the_defaults_a_pack_run_down_sets_off_nothing_as_on_arducopter():
    """ArduCopter's defaults: no failsafe, no pre-arm refusal, however low the pack (a 100 mAh pack emptied)."""
    rig = _flying(PackRig(capacity_mah=100, set_up=False, BATT_CAPACITY=100))
    rig.run(20.0)
    assert rig.sim.battery.remaining_pct() < 5
    assert rig.ap.mode == Mode.GUIDED and rig.ap.armed and rig.ap.battery.level == 0
    assert rig.ap.battery.prearm_failure() is None and not any("Battery" in t for t in rig.texts)
