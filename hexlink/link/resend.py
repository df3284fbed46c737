"""How long a lockstep simulator waits for the answer to a frame before it resends it.

Fixed (``--answer-timeout S``, the default 0.1 s), or adaptive (``--answer-timeout-min S``; the launcher turns it
on when it puts a fault relay in the sim link), as TCP times its retransmissions (RFC 6298): a smoothed round trip
and its mean deviation, learnt from the frames answered on their first send only (a resent frame's round trip is
ambiguous), give the wait ``srtt + 4 rttvar``, never under the floor. Each resend of the same frame doubles it,
within the cap (``--answer-timeout``). A frame counts as dropped after the same silence as with fixed waits,
(retries + 1) x the cap: the last wait makes up the rest, so a machine that stalls for a moment costs a resend,
not a dropped frame.

On a clean loopback link a resend is almost always a late answer, not a lost one, so waits stay fixed there. Through
a lossy link a lost frame costs the floor of wall clock rather than the 0.1 s a fixed wait costs: a flight through
10 % loss runs about twice as fast.
"""

from __future__ import annotations


class ResendTimer:
    """``wait_s(attempt)``: how long to wait for an answer after send ``attempt`` of a frame (0: its first);
    ``observe(rtt_s)``: the round trip of a frame answered on its first send."""

    _ALPHA, _BETA, _K = 0.125, 0.25, 4.0      # RFC 6298's gains and deviation factor

    def __init__(self, timeout_s: float, floor_s: float | None = None, retries: int = 3):
        """``floor_s`` None: every wait is ``timeout_s``; else adaptive within [``floor_s``, ``timeout_s``] (the cap
        is at least twice the floor)."""
        self.adaptive = floor_s is not None
        self.floor_s = floor_s if floor_s is not None else timeout_s
        self.cap_s = max(timeout_s, 2.0 * self.floor_s) if self.adaptive else timeout_s
        self.retries = retries
        self.srtt: float | None = None
        self.rttvar = 0.0
        self._base = self.floor_s if self.adaptive else timeout_s

    def observe(self, rtt_s: float) -> None:
        if not self.adaptive:
            return
        if self.srtt is None:
            self.srtt, self.rttvar = rtt_s, 0.5 * rtt_s
        else:
            self.rttvar += self._BETA * (abs(self.srtt - rtt_s) - self.rttvar)
            self.srtt += self._ALPHA * (rtt_s - self.srtt)
        base = self.srtt + self._K * self.rttvar
        self._base = base if base > self.floor_s else self.floor_s

    def _wait(self, attempt: int) -> float:
        wait = self._base * (1 << min(attempt, 30))
        return wait if wait < self.cap_s else self.cap_s

    def wait_s(self, attempt: int = 0, linked: bool = True) -> float:
        """The wait after send ``attempt``; before the link is up (``linked`` False) the sends are the wait for the
        controller to come up, the cap apart (each one it finds queued it answers)."""
        if not self.adaptive or not linked:
            return self.cap_s
        if attempt < self.retries:
            return self._wait(attempt)
        spent = sum(self._wait(k) for k in range(self.retries))
        return max(self.cap_s, (self.retries + 1) * self.cap_s - spent)

    def summary(self) -> dict:
        """For the simulator's summary: the wait chosen and what it was learnt from."""
        if not self.adaptive:
            return {"mode": "fixed", "wait_ms": self.cap_s * 1e3}
        return {"mode": "adaptive", "wait_ms": self._base * 1e3, "floor_ms": self.floor_s * 1e3,
                "cap_ms": self.cap_s * 1e3, "srtt_ms": None if self.srtt is None else self.srtt * 1e3,
                "rttvar_ms": None if self.srtt is None else self.rttvar * 1e3}
