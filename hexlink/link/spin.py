"""How long a lockstep wait polls its socket before it sleeps (``--spin-wait-us``).

In lockstep each process waits for the other twice a tick. On a quiet machine the peer answers within tens of
microseconds from another CPU, but a process asleep in the kernel pays the wake-up, and in a virtual machine,
whose idle virtual CPU halts, that costs about 30 us each way: on a 2-core VM a blocking round trip of raw
datagrams takes about 70 us, one that polls about 11 us. So a wait first polls for up to the budget.

A poll that runs out found the peer slow (descheduled on a busy machine, or a long tick): its budget is spent
for nothing. After one, the next ``skip`` waits sleep at once, and ``skip`` doubles with each poll that runs out
(up to ``MAX_SKIP``) and halves with each that catches its datagram. On a machine whose CPUs are all taken,
polling all but stops; on a quiet one nearly every wait is caught polling. What arrives is the same either way:
only the wall time changes, never a trajectory.
"""

from __future__ import annotations

import time

MAX_SKIP = 64                 # a poll at least every 65 waits: back within about 130 waits of the peer turning quick


class SpinWait:
    def __init__(self, budget_s: float):
        self.budget_s = budget_s
        self.skip = 0                  # waits left to sleep at once
        self.next_skip = 0             # the skip after the next poll that runs out
        self.caught = self.missed = self.skipped = 0

    def budget(self) -> float:
        """The time this wait may poll (0: sleep at once)."""
        if self.budget_s <= 0.0:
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

    def summary(self) -> dict:
        polled = self.caught + self.missed
        return {"budget_us": round(self.budget_s * 1e6, 1), "caught": self.caught, "missed": self.missed,
                "slept_at_once": self.skipped,
                "caught_fraction": round(self.caught / polled, 4) if polled else None}


def poll(sock, budget_s: float, bufsize: int):
    """``sock.recvfrom`` polled without sleeping for up to ``budget_s``; None if nothing came. The socket is left
    non-blocking (timeout 0)."""
    sock.settimeout(0.0)
    end = time.monotonic() + budget_s
    while True:
        try:
            return sock.recvfrom(bufsize)
        except (BlockingIOError, ConnectionRefusedError):   # nothing yet; an old send's refusal, reported once
            if time.monotonic() >= end:
                return None
