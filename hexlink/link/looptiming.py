"""The flight controller's loop timing: per tick, the period error (start-to-start interval minus the
period), the compute time (frame in to answer out) and the sensor age (frame arrival to its use), kept for
percentiles, a recent window for live display, and optionally written to ``fc_loop.f64`` (float64 rows of
tick start [s since start], period error [s], compute [s], sensor age [s]) so `hexlink report` can redo it.
"""

from __future__ import annotations

import time
from array import array
from collections import deque
from pathlib import Path

from hexlink.link.stats import percentiles_ms

COLUMNS = ("t_s", "period_error_s", "compute_s", "sensor_age_s")
RECENT = 400


class LoopTiming:
    def __init__(self, period_s: float, log_path: Path | None = None):
        self.period = period_s
        self.t0 = time.monotonic()
        self.last_start: float | None = None
        self.period_error = array("d")
        self.compute = array("d")
        self.sensor_age = array("d")
        self.recent = deque(maxlen=RECENT)
        self.overruns = 0
        if log_path:
            Path(log_path).parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(log_path, "wb") if log_path else None
        self._buf = array("d")
        self._last_flush = self.t0

    def tick(self, start: float, end: float, frame_arrival: float | None) -> None:
        err = 0.0 if self.last_start is None else (start - self.last_start) - self.period
        self.last_start = start
        comp = end - start
        age = start - frame_arrival if frame_arrival is not None else 0.0
        self.period_error.append(err)
        self.compute.append(comp)
        self.sensor_age.append(age)
        if err > self.period:
            self.overruns += 1
        self.recent.append((err, comp, age))
        if self._fh:
            self._buf.extend((start - self.t0, err, comp, age))
            if end - self._last_flush > 1.0:
                self.flush()
                self._last_flush = end

    def live(self) -> dict[str, float]:
        """p99 of the recent window, in ms: for the ground station's NAMED_VALUE stream."""
        if not self.recent:
            return {}
        cols = list(zip(*self.recent))
        return {name: percentiles_ms(array("d", col))["p99"] for name, col in zip(("LOOP_ERR", "LOOP_CPU", "SENS_AGE"),
                                                                                  cols)}

    def summary(self) -> dict:
        n = len(self.period_error)
        return {"ticks": n, "period_error_ms": percentiles_ms(self.period_error),
                "compute_ms": percentiles_ms(self.compute), "sensor_age_ms": percentiles_ms(self.sensor_age),
                "late_by_a_period": self.overruns, "late_by_a_period_pct": 100.0 * self.overruns / n if n else 0.0}

    def flush(self) -> None:
        if self._fh and self._buf:
            self._fh.write(self._buf.tobytes())
            self._fh.flush()
            self._buf = array("d")

    def close(self) -> None:
        if self._fh:
            self.flush()
            self._fh.close()
            self._fh = None
