"""The lockstep simulator's resend wait (hexlink.link.resend): fixed by default, adaptive through a fault relay."""

from __future__ import annotations

import pytest

from hexlink.link.resend import ResendTimer
from hexlink.sitl.options import RELAY_RESEND_FLOOR_S, PairOptions


def test_a_fixed_wait_ignores_round_trips():
    t = ResendTimer(0.1)
    t.observe(0.001)
    assert [t.wait_s(k) for k in range(5)] == [0.1] * 5
    assert t.summary() == {"mode": "fixed", "wait_ms": 100.0}


def test_the_adaptive_wait_follows_the_round_trip_above_its_floor_and_backs_off_to_the_cap():
    t = ResendTimer(0.1, floor_s=0.002, retries=3)
    assert t.wait_s(0) == 0.002                          # nothing measured yet: the floor
    for _ in range(200):
        t.observe(0.004)                                 # a steady 4 ms round trip: srtt 4 ms, deviation -> 0
    assert t.srtt == pytest.approx(0.004) and t.wait_s(0) == pytest.approx(0.004, rel=0.01)
    t.observe(0.0001)
    for _ in range(200):
        t.observe(0.0001)
    assert t.wait_s(0) == 0.002                          # a round trip under the floor: the floor
    assert t.wait_s(1) == pytest.approx(2 * t.wait_s(0)) and t.wait_s(2) == pytest.approx(4 * t.wait_s(0))
    for rtt in (0.004, 0.02) * 50:                        # a jittery one: the deviation widens the wait
        t.observe(rtt)
    assert t.wait_s(0) > 0.02
    t.observe(1.0)
    assert t.wait_s(0) == t.wait_s(1) == 0.1             # never over the cap


def test_a_frame_is_dropped_after_the_silence_fixed_waits_give_however_quick_its_resends():
    t = ResendTimer(0.1, floor_s=0.005, retries=3)
    waits = [t.wait_s(k) for k in range(4)]
    assert waits[:3] == [0.005, 0.01, 0.02]
    assert sum(waits) == pytest.approx(4 * 0.1)
    assert ResendTimer(0.3, floor_s=0.005, retries=0).wait_s(0) == 0.3
    assert ResendTimer(0.1, floor_s=0.005).wait_s(5, linked=False) == 0.1   # waiting for the link to come up


def test_the_cap_is_at_least_twice_the_floor():
    assert ResendTimer(0.1, floor_s=0.2).cap_s == 0.4


def test_the_launcher_makes_resends_adaptive_only_through_a_fault_relay():
    assert PairOptions.of(instance=3).sim_options().answer_timeout_min is None
    lossy = PairOptions.of(instance=3, faults="loss=0.1").sim_options()
    assert lossy.answer_timeout_min == RELAY_RESEND_FLOOR_S and lossy.answer_timeout == 0.1
    slow = PairOptions.of(instance=3, faults="delay=20ms,jitter=5ms").sim_options()
    assert slow.answer_timeout_min == pytest.approx(RELAY_RESEND_FLOOR_S + 2 * (0.02 + 2 * 0.005))
    mine = PairOptions.of(instance=3, faults="loss=0.1", answer_timeout_min=0.05).sim_options()
    assert mine.answer_timeout_min == 0.05
