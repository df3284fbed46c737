"""How long a lockstep wait polls its socket before it sleeps (``--spin-wait-us``).

In lockstep each process waits for the other twice a tick. On a quiet machine the peer answers within tens of
microseconds from another CPU, but a process asleep in the kernel pays the wake-up, and in a virtual machine,
whose idle virtual CPU halts, that costs about 30 us each way: on a 2-core VM a blocking round trip of raw
datagrams takes 70-80 us, one that polls 10-15 us. So a wait first polls for up to the budget.

A poll that runs out found the peer slow (descheduled on a busy machine, or a long tick): its budget is spent
for nothing. After one, the next ``skip`` waits sleep at once, and ``skip`` doubles with each poll that runs out
(up to ``MAX_SKIP``) and halves with each that catches its datagram. On a machine whose CPUs are all taken,
polling all but stops; on a quiet one nearly every wait is caught polling.

Polling needs a CPU for each process that polls. Where the CPUs are taken (a CPU-bound job beside the pair, as on
a shared CI runner), a poller holds a CPU its peer is waiting for, and the pair runs slower than asleep. The
kernel says so: the time this process spent runnable but waiting for a CPU (its run delay, Linux's
/proc/self/schedstat). Two windows of ``WINDOW_S`` running with a run delay above ``CROWDED`` stop polling
for a hold (``HOLD_S``, doubling while it stays crowded, up to ``MAX_HOLD_S``); then polling is tried again.
What arrives is the same either way: only the wall time changes, never a trajectory.
"""

from __future__ import annotations

import os
import time

MAX_SKIP = 64                 # a poll at least every 65 waits: back within about 130 waits of the peer turning quick
WINDOW_S = 0.02               # how often the run delay is read (about 1 us a read)
# Of a window spent waiting for a CPU, twice running: the machine has none to spare for polling. Measured on a
# 2-core VM: a polling pair beside a CPU-bound process waits 30-40 % of each window; beside a ground station that
# parses its telemetry (a scenario flight), up to about 6 %.
CROWDED = 0.2
HOLD_S, MAX_HOLD_S = 0.5, 30.0
SCHEDSTAT = "/proc/self/schedstat"


class RunDelay:
    """This process's time waiting for a CPU, per window (None where the kernel does not say: never crowded)."""

    def __init__(self, path: str = SCHEDSTAT):
        try:
            self.fd: int | None = os.open(path, os.O_RDONLY)
        except OSError:
            self.fd = None
        self.t0 = time.monotonic()
        self.delay0 = self._delay_s()
        self.over = False              # the last window was over CROWDED

    def _delay_s(self) -> float:
        if self.fd is None:
            return 0.0
        try:
            return int(os.pread(self.fd, 128, 0).split()[1]) * 1e-9
        except (OSError, IndexError, ValueError):
            self.fd = None
            return 0.0

    def crowded(self, now: float) -> bool | None:
        """At the end of a window: whether it was crowded; None within one."""
        if self.fd is None or now - self.t0 < WINDOW_S:
            return None
        delay = self._delay_s()
        over = delay - self.delay0 > CROWDED * (now - self.t0)
        verdict, self.over = over and self.over, over
        self.t0, self.delay0 = now, delay
        return verdict

    def close(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None

    __del__ = close


class SpinWait:
    def __init__(self, budget_s: float, run_delay: RunDelay | None = None):
        self.budget_s = budget_s
        self.skip = 0                  # waits left to sleep at once
        self.next_skip = 0             # the skip after the next poll that runs out
        self.caught = self.missed = self.skipped = 0
        self.run_delay = run_delay if run_delay is not None or budget_s <= 0.0 else RunDelay()
        self.held_until = 0.0          # crowded: no polling before this (time.monotonic())
        self.hold_s = HOLD_S
        self.holds = self.held = 0

    def budget(self) -> float:
        """The time this wait may poll (0: sleep at once)."""
        if self.budget_s <= 0.0:
            return 0.0
        if self.run_delay is not None:
            now = time.monotonic()
            crowded = self.run_delay.crowded(now)
            if crowded and now >= self.held_until:
                self.held_until = now + self.hold_s
                self.hold_s = min(MAX_HOLD_S, 2.0 * self.hold_s)
                self.holds += 1
            elif crowded is False and now >= self.held_until:
                self.hold_s = max(HOLD_S, 0.5 * self.hold_s)
            if now < self.held_until:
                self.held += 1
                return 0.0
        if self.skip:
            self.skip -= 1
            self.skipped += 1
            return 0.0
        return self.budget_s

    def outcome(self, caught: bool) -> None:
        """After a wait that polled: whether its datagram came while polling."""
        if caught:
            self.caught += 1
            self.next_skip //= 2
        else:
            self.missed += 1
            self.next_skip = min(MAX_SKIP, max(1, 2 * self.next_skip))
            self.skip = self.next_skip

    def poll(self, probe, timeout: float | None):
        """``probe()`` (a look that never blocks: what it found, or None) repeated for this wait's budget, within
        ``timeout`` (None: no limit): (what it found or None, and the timeout left to sleep for)."""
        budget = self.budget()
        if budget <= 0.0:
            return None, timeout
        if timeout is not None:
            budget = min(budget, timeout)
        end = time.monotonic() + budget
        while (got := probe()) is None and time.monotonic() < end:
            pass
        self.outcome(got is not None)
        return got, (None if timeout is None else timeout - budget)

    def poll_socket(self, sock, bufsize: int, timeout: float | None):
        """``poll`` of ``sock.recvfrom``: (the datagram and its sender, or None, and the timeout left). A socket it
        polls is left non-blocking (timeout 0)."""
        return self.poll(lambda: _datagram_now(sock, bufsize), timeout)

    def summary(self) -> dict:
        polled = self.caught + self.missed
        return {"budget_us": round(self.budget_s * 1e6, 1), "caught": self.caught, "missed": self.missed,
                "slept_at_once": self.skipped, "crowded_holds": self.holds, "slept_crowded": self.held,
                "caught_fraction": round(self.caught / polled, 4) if polled else None}


def _datagram_now(sock, bufsize: int):
    """The datagram waiting on ``sock`` (made non-blocking), or None."""
    if sock.gettimeout() != 0.0:
        sock.settimeout(0.0)
    try:
        return sock.recvfrom(bufsize)
    except (BlockingIOError, ConnectionRefusedError):   # nothing yet; an old send's refusal, reported once
        return None
