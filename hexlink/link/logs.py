"""Flight logs: MAVLink telemetry logs (.tlog), the simulator's state log, JSON summaries.

- ``.tlog``: the standard MAVLink telemetry log, as MAVProxy and QGroundControl write it: each message
  preceded by its receive/send time as a big-endian uint64 of Unix microseconds. pymavlink's
  ``mavlogdump.py`` and ``mavutil.mavlink_connection(path)`` read it.
- ``sim_states.f64``: one row per physics step of little-endian float64, the columns of ``STATE_COLUMNS``
  (true state, NWU / ZYX Euler as ``sim.plants`` reports it). Exact, so two runs compare bit for bit.

Writers buffer and flush at least once a second and on close, so a SIGTERM loses nothing.
"""

from __future__ import annotations

import json
import math
import os
import struct
import sys
import time
from array import array
from pathlib import Path

import numpy as np

STATE_COLUMNS = ("t", "x", "y", "z", "vx", "vy", "vz", "roll", "pitch", "yaw", "droll", "dpitch", "dyaw")
FLUSH_EVERY_S = 1.0
_STAMP = struct.Struct(">Q")


class TlogWriter:
    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.path, "wb", buffering=1 << 16)
        self._last_flush = time.monotonic()
        self.messages = 0

    def write(self, msgbuf: bytes, t_unix_us: int | None = None) -> None:
        if t_unix_us is None:
            t_unix_us = time.time_ns() // 1000
        self._fh.write(_STAMP.pack(t_unix_us))
        self._fh.write(msgbuf)
        self.messages += 1

    def write_many(self, msgbufs: list[bytes]) -> None:
        t = time.time_ns() // 1000
        stamp = _STAMP.pack(t)
        fh = self._fh
        for b in msgbufs:
            fh.write(stamp)
            fh.write(b)
        self.messages += len(msgbufs)

    def maybe_flush(self) -> None:
        now = time.monotonic()
        if now - self._last_flush >= FLUSH_EVERY_S:
            self._fh.flush()
            self._last_flush = now

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.flush()
            self._fh.close()


class StateLog:
    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.path, "wb")
        self._buf = array("d")
        self._last_flush = time.monotonic()
        self.rows = 0

    def append(self, t: float, euler_state: tuple[float, ...]) -> None:
        self._buf.append(t)
        self._buf.extend(euler_state)
        self.rows += 1

    def maybe_flush(self) -> None:
        now = time.monotonic()
        if now - self._last_flush >= FLUSH_EVERY_S:
            self.flush()
            self._last_flush = now

    def flush(self) -> None:
        if self._buf:
            if sys.byteorder != "little":
                self._buf.byteswap()
            self._fh.write(self._buf.tobytes())
            self._buf = array("d")
        self._fh.flush()

    def close(self) -> None:
        if not self._fh.closed:
            self.flush()
            self._fh.close()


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


def write_json(path: str | Path, data: dict) -> None:
    """Atomically: a reader never sees half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(json_safe(data), indent=1, allow_nan=False))
    os.replace(tmp, path)
