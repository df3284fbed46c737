"""Clocks: lockstep pacing and absolute-deadline loops (hexlink.link.clock)."""

from __future__ import annotations

import math
import time

import pytest

from hexlink.link import clock


class FakeTime:
    """A stand-in for the ``time`` module inside hexlink.link.clock: sleeping advances the clock."""

    def __init__(self, now: float = 100.0, allow_sleep: bool = True):
        self.now = now
        self.sleeps: list[float] = []
        self.allow_sleep = allow_sleep

    def monotonic(self) -> float:
        return self.now

    def sleep(self, dt: float) -> None:
        if not self.allow_sleep:
            raise AssertionError(f"slept {dt}")
        assert dt >= 0
        self.sleeps.append(dt)
        self.now += dt


@pytest.mark.parametrize("bad", [-1.0, math.inf, math.nan, -1e-9])
def test_pacer_rejects_bad_speedup(bad):
    with pytest.raises(ValueError):
        clock.Pacer(bad)


def test_pacer_speedup_zero_never_sleeps(monkeypatch):
    fake = FakeTime(allow_sleep=False)
    monkeypatch.setattr(clock, "time", fake)
    p = clock.Pacer(0)
    p.start(0.0)
    for k in range(10_000):
        p.wait(k * 0.0025)
    p.wait(1e9)
    assert p.resyncs == 0


def test_pacer_speedup_zero_never_sleeps_real_clock(monkeypatch):
    def no_sleep(dt):
        raise AssertionError(f"slept {dt}")

    monkeypatch.setattr(clock.time, "sleep", no_sleep)
    p = clock.Pacer(0.0)
    for k in range(20_000):
        p.wait(k * 1.0)                       # 20000 s of simulated time, no wall time to wait for


def test_pacer_paces_at_speedup(monkeypatch):
    fake = FakeTime()
    monkeypatch.setattr(clock, "time", fake)
    p = clock.Pacer(2.0)
    p.wait(10.0)                              # the first wait starts the schedule
    assert fake.sleeps == []
    p.wait(11.0)                              # 1 s of simulated time = 0.5 s of wall time at 2x
    assert fake.sleeps == [pytest.approx(0.5)]
    fake.now += 0.25                          # work took half of the next period
    p.wait(11.5)                              # exactly on schedule: nothing to wait for
    assert len(fake.sleeps) == 1
    fake.now += 0.1                           # a bit behind, not a stall: no sleep, no resync
    n = len(fake.sleeps)
    p.wait(11.6)
    assert len(fake.sleeps) == n and p.resyncs == 0


def test_pacer_resyncs_after_stall(monkeypatch):
    fake = FakeTime()
    monkeypatch.setattr(clock, "time", fake)
    p = clock.Pacer(1.0)
    p.start(0.0)
    fake.now += 5.0                           # a 5 s stall
    p.wait(1.0)
    assert p.resyncs == 1 and fake.sleeps == []
    p.wait(1.5)                               # the schedule restarted from the stall: 0.5 s to wait
    assert fake.sleeps == [pytest.approx(0.5)]


def test_deadline_loop_overrun_skips_fake_clock(monkeypatch):
    fake = FakeTime(now=0.0)
    monkeypatch.setattr(clock, "time", fake)
    period = 0.125
    loop = clock.DeadlineLoop(period)
    assert loop.wait() == 0 and fake.sleeps == []
    assert loop.wait() == 1 and fake.sleeps == [0.125]
    fake.now += 3.5 * period                  # work 3.5 periods long after tick 1
    assert loop.wait() == 4                   # ticks 2 and 3 are skipped, tick 4 started half a period late
    assert (loop.overruns, loop.skipped) == (1, 2)
    assert loop.lateness_s.max == pytest.approx(0.5 * period)
    n = len(fake.sleeps)
    assert loop.wait() == 5                   # no burst: tick 5 waits for its own deadline
    assert len(fake.sleeps) == n + 1 and fake.now == pytest.approx(loop.now_tick_time(5))
    assert (loop.overruns, loop.skipped) == (1, 2)
    fake.now += 1.5 * period                  # tick 6 half a period late, less than a period: not an overrun
    assert loop.wait() == 6
    assert (loop.overruns, loop.skipped) == (1, 2)
    assert loop.lateness_s.max == pytest.approx(0.5 * period)


def test_deadline_loop_overrun_real_clock():
    period = 0.01
    loop = clock.DeadlineLoop(period)
    ticks = [loop.wait() for _ in range(3)]
    # a noisy VM may itself overrun: whatever it did, every deadline was either waited for or skipped, in order
    assert ticks[0] == 0 and ticks == sorted(set(ticks)) and ticks[-1] == len(ticks) - 1 + loop.skipped
    assert loop.overruns <= loop.skipped and (loop.overruns == 0) == (loop.skipped == 0)
    before = loop.overruns, loop.skipped
    k_before = ticks[-1]
    time.sleep(6 * period)                   # work longer than a period inside the loop
    k = loop.wait()
    assert loop.overruns >= before[0] + 1
    assert loop.skipped >= before[1] + 4
    assert k >= k_before + 5                 # missed ticks skipped, not run in a burst
    assert loop.now_tick_time(k) <= time.monotonic()
    assert -1e-9 <= loop.lateness_s.min and loop.lateness_s.max <= period + 1e-9   # late by less than a period
    k2 = loop.wait()
    assert k2 > k
    assert len(loop.lateness_s) == len(ticks) + 2
    assert loop.lateness_s.min >= -1e-3
