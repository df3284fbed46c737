"""A busy machine on demand: ``cpu_load(n)`` runs ``n`` CPU-bound processes (a busy loop each, at normal
priority) beside whatever runs inside it, as on a shared CI runner, and stops them after (the benches' ``--load``)."""

from __future__ import annotations

import multiprocessing as mp
import signal
from collections.abc import Iterator
from contextlib import contextmanager


def _spin() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)        # a terminal's Ctrl-C reaches it too: the parent ends it
    while True:
        pass


@contextmanager
def cpu_load(n: int) -> Iterator[None]:
    if n < 0:
        raise ValueError("--load must be 0 or more processes")
    ctx = mp.get_context("fork")
    procs = [ctx.Process(target=_spin, daemon=True) for _ in range(n)]
    for p in procs:
        p.start()
    try:
        yield
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.join(5)
