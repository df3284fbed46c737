"""Flight logs: MAVLink telemetry logs (.tlog), the simulator's state log, JSON summaries.

- ``.tlog``: the standard MAVLink telemetry log, as MAVProxy and QGroundControl write it: each message
  preceded by its receive/send time as a big-endian uint64 of Unix microseconds. pymavlink's
  ``mavlogdump.py`` and ``mavutil.mavlink_connection(path)`` read it.
- ``sim_states.f64``: one row per physics step of little-endian float64, the columns of ``STATE_COLUMNS``
  (true state, NWU / ZYX Euler as ``sim.plants`` reports it). Exact, so two runs compare bit for bit.

Writers keep records in memory and write whole records at least once a second (``FLUSH_EVERY_S``) and on
close: a SIGTERM or SIGINT loses nothing, a SIGKILL at most the last second.
"""

from __future__ import annotations

import json
import math
import os
import struct
import sys
import time
from abc import ABC, abstractmethod
from array import array
from pathlib import Path

import numpy as np

ESTIMATE_LOG = "fc_estimate.f64"   # --sensors raw: the flight controller's estimate per tick: t, then a sensor frame
STATE_COLUMNS = ("t", "x", "y", "z", "vx", "vy", "vz", "roll", "pitch", "yaw", "droll", "dpitch", "dyaw")
FLUSH_EVERY_S = 1.0
MAX_BUFFER_BYTES = 1 << 20
_STAMP = struct.Struct(">Q")


class RecordLog(ABC):
    """An append-only file of whole records: kept in memory and written with one system call at least every
    ``FLUSH_EVERY_S`` (or when a MiB is waiting) and on close. Nothing reaches the file half-built, so after a
    SIGKILL it holds every record up to the last flush; at worst the final record is cut short if the kill
    lands inside that write (readers skip a short tail: ``load_states``, ``mavlogdump.py``)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.path, "wb", buffering=0)
        self._last_flush = time.monotonic()

    @abstractmethod
    def _take(self) -> bytes:
        """What is waiting, handed over (and forgotten here)."""

    @abstractmethod
    def _waiting(self) -> int:
        """Bytes waiting to be written."""

    def maybe_flush(self, now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        if now - self._last_flush >= FLUSH_EVERY_S or self._waiting() >= MAX_BUFFER_BYTES:
            self.flush()
            self._last_flush = now

    def flush(self) -> None:
        data = self._take()
        if data:
            view = memoryview(data)
            while view:
                view = view[self._fh.write(view):]

    def close(self) -> None:
        if not self._fh.closed:
            self.flush()
            self._fh.close()


class TlogWriter(RecordLog):
    """A MAVLink telemetry log (.tlog): each message after its time, big-endian uint64 Unix microseconds."""

    def __init__(self, path: str | Path):
        super().__init__(path)
        self._buf = bytearray()
        self.messages = 0

    def write(self, msgbuf: bytes, t_unix_us: int | None = None) -> None:
        if t_unix_us is None:
            t_unix_us = time.time_ns() // 1000
        self._buf += _STAMP.pack(t_unix_us)
        self._buf += msgbuf
        self.messages += 1

    def write_many(self, msgbufs: list[bytes]) -> None:
        stamp = _STAMP.pack(time.time_ns() // 1000)
        buf = self._buf
        for b in msgbufs:
            buf += stamp
            buf += b
        self.messages += len(msgbufs)

    def _waiting(self) -> int:
        return len(self._buf)

    def _take(self) -> bytes:
        data, self._buf = self._buf, bytearray()
        return data


class Float64Log(RecordLog):
    """Rows of little-endian float64 (``width`` columns each)."""

    def __init__(self, path: str | Path, width: int):
        super().__init__(path)
        self.width = width
        self._buf = array("d")
        self.rows = 0

    def append_row(self, values) -> None:
        self._buf.extend(values)
        self.rows += 1

    def _waiting(self) -> int:
        return 8 * len(self._buf)

    def _take(self) -> bytes:
        buf, self._buf = self._buf, array("d")
        if sys.byteorder != "little":
            buf.byteswap()
        return buf.tobytes()


class StateLog(Float64Log):
    """The simulator's true state per physics step: the columns of ``STATE_COLUMNS``."""

    def __init__(self, path: str | Path):
        super().__init__(path, len(STATE_COLUMNS))

    def append(self, t: float, euler_state: tuple[float, ...]) -> None:
        self._buf.append(t)
        self._buf.extend(euler_state)
        self.rows += 1


def close_aside(log: RecordLog, resets: int) -> Path:
    """Close ``log`` and keep its file as ``NAME.reset<resets>.EXT`` (the run before a peer's restart); the path it
    had, for the next run's log."""
    log.close()
    path = log.path
    path.rename(path.with_name(f"{path.stem}.reset{resets}{path.suffix}"))
    return path


def load_states(path: str | Path) -> np.ndarray:
    """The state log as an (n, 13) array, columns ``STATE_COLUMNS``."""
    raw = np.fromfile(path, dtype="<f8")
    n = len(STATE_COLUMNS)
    return raw[: (len(raw) // n) * n].reshape(-1, n)


def json_safe(v):
    """Plain JSON: infinities and NaN (e.g. a settling time never reached) become null."""
    if isinstance(v, dict):
        return {str(k): json_safe(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [json_safe(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, np.generic):
        return json_safe(v.item())
    return v


def write_atomically(path: str | Path, text: str, durable: bool = True) -> None:
    """Write ``text`` to ``path`` so that a reader sees the old file or the new one, never half of one: a
    temporary file beside it, renamed over it. ``durable``: the new file is on disk before the rename (fsync), so a
    crash of the machine cannot leave an empty file there either (the parameter and plan stores)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as fh:
        fh.write(text)
        if durable:
            fh.flush()
            os.fsync(fh.fileno())
    os.replace(tmp, path)


def write_json(path: str | Path, data: dict) -> None:
    """Atomically: a reader never sees half a file."""
    write_atomically(path, json.dumps(json_safe(data), indent=1, allow_nan=False), durable=False)
