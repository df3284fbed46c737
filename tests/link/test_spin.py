"""Lockstep waits that poll before they sleep (hexlink.link.spin, ``--spin-wait-us``): the back-off when polls run
out, and UdpLink.recv with polling: what it returns and how long it waits are those of a plain receive."""

from __future__ import annotations

import time

import pytest

from hexlink.link import spin
from hexlink.link.options import ProcessOptions
from hexlink.link.spin import MAX_SKIP, RunDelay, SpinWait
from hexlink.link.udp import UdpLink


def test_each_poll_that_runs_out_doubles_the_waits_that_sleep_at_once_and_each_catch_halves_them(tmp_path):
    s = SpinWait(0.0005, RunDelay(str(tmp_path / "none")))     # never crowded
    assert s.budget() == 0.0005
    s.outcome(False)                                    # ran out: the next wait sleeps at once
    assert [s.budget() for _ in range(2)] == [0.0, 0.0005]
    s.outcome(False)                                    # again: two waits
    assert [s.budget() for _ in range(3)] == [0.0, 0.0, 0.0005]
    for _ in range(20):
        s.outcome(False)
        while s.budget() == 0.0:
            pass
    assert s.next_skip == MAX_SKIP                      # a slow peer: a poll every MAX_SKIP + 1 waits, no fewer
    for _ in range(7):                                  # a quick one again: back to polling every wait
        s.outcome(True)
        while s.budget() == 0.0:
            pass
    assert s.next_skip == 0 and s.budget() == 0.0005
    out = s.summary()
    assert out["caught"] == 7 and out["missed"] == 22 and out["slept_at_once"] > 22 * 30


def test_no_budget_never_polls_and_realtime_waits_never_spin():
    s = SpinWait(0.0)
    assert s.budget() == 0.0 and s.summary()["caught_fraction"] is None
    assert ProcessOptions(spin_wait_us=0.0).spin_wait().budget() == 0.0
    assert ProcessOptions(clock="realtime").spin_wait() is None
    assert ProcessOptions().spin_wait().budget_s == pytest.approx(500e-6)
    for bad in (-1.0, float("nan"), 1e9):
        with pytest.raises(ValueError, match="--spin-wait-us"):
            ProcessOptions(spin_wait_us=bad)


@pytest.fixture
def pair_of_links():
    a = UdpLink(("127.0.0.1", 0))
    b = UdpLink(("127.0.0.1", 0), peer=a.local)
    a.peer = b.local
    yield a, b
    a.close()
    b.close()


def test_a_datagram_sent_while_polling_is_caught_polling_and_read_as_a_plain_receive_reads_it(pair_of_links):
    a, b = pair_of_links
    a.spin = SpinWait(0.5)                              # long enough that the send below always lands in it
    a.spin.run_delay = None
    b.send(b"frame 1")
    assert a.recv(1.0) == b"frame 1" and a.last_sender == b.local and a.datagrams_in == 1 and a.bytes_in == 7
    assert a.spin.caught == 1 and a.spin.missed == 0
    b.send(b"frame 2")                                  # the socket's timeout is put back for the sleeping wait
    a.spin = None
    assert a.recv(1.0) == b"frame 2"


def test_a_poll_that_runs_out_sleeps_only_for_the_rest_of_the_timeout(pair_of_links):
    a, _ = pair_of_links
    a.spin = SpinWait(0.05)
    t = time.monotonic()
    assert a.recv(0.2) is None
    waited = time.monotonic() - t
    assert a.spin.missed == 1
    assert 0.19 <= waited < 0.2 + 0.04, waited          # not 0.2 + 0.05: the poll counts towards the timeout
    a.spin = SpinWait(0.05)
    t = time.monotonic()
    assert a.recv(0.01) is None                         # a timeout shorter than the budget: polled, never slept
    assert a.spin.missed == 1 and time.monotonic() - t < 0.05
    assert a.recv(0.0) is None and a.spin.missed == 1   # a drain never polls



class _Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_two_windows_spent_waiting_for_a_cpu_stop_polling_for_a_hold_that_doubles_while_it_stays_crowded(
        tmp_path, monkeypatch):
    clock = _Clock()
    monkeypatch.setattr(spin.time, "monotonic", clock)
    stat = tmp_path / "schedstat"
    stat.write_text("5000000 0 10\n")                  # cpu time, run delay [ns], timeslices: as Linux writes it
    s = SpinWait(0.0005, RunDelay(str(stat)))
    delay_ns = 0

    def window(fraction: float, length_s: float = spin.WINDOW_S * 1.001) -> float:
        nonlocal delay_ns
        delay_ns += int(fraction * length_s * 1e9)
        stat.write_text(f"5000000 {delay_ns} 10\n")
        clock.t += length_s
        return s.budget()

    assert s.budget() == 0.0005                         # within the first window: polls
    assert window(0.01) == 0.0005                       # 1 % of the window waiting for a CPU: polls
    assert window(0.5) == 0.0005                        # one window crowded (a burst): still polls
    assert window(0.01) == 0.0005 and window(0.5) == 0.0005
    assert window(0.5) == 0.0                           # two running: the hold begins
    assert s.holds == 1 and s.hold_s == 2 * spin.HOLD_S
    assert window(0.5, spin.HOLD_S - 0.01) == 0.0       # still held, crowded all along
    assert window(0.5) == 0.0 and s.holds == 2 and s.hold_s == 4 * spin.HOLD_S   # crowded at its end: longer
    assert window(0.0, 2 * spin.HOLD_S) == 0.0005       # a quiet window after the hold: polling again
    assert s.hold_s == 2 * spin.HOLD_S
    assert s.summary()["crowded_holds"] == 2 and s.summary()["slept_crowded"] >= 3


def test_where_the_kernel_does_not_say_the_machine_is_never_crowded(tmp_path):
    d = RunDelay(str(tmp_path / "absent"))
    assert d.fd is None and d.crowded(1e9) is None
    assert SpinWait(0.0005, d).budget() == 0.0005
