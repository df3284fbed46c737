"""What the stand-in peers (``ardupilot_peer``, ``px4_peer``) do on SIGINT and SIGTERM, as the programs they play do:
end their loop, naming the signal, so they can close and say so."""

from __future__ import annotations

import signal


class Stopped(Exception):
    """A signal asked the program to stop (its name is the message)."""


def _raise(signum, frame) -> None:
    raise Stopped(signal.Signals(signum).name)


def stop_on_signals() -> None:
    """From now on SIGTERM and SIGINT raise ``Stopped`` in the main thread."""
    signal.signal(signal.SIGTERM, _raise)
    signal.signal(signal.SIGINT, _raise)
