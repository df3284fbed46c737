"""The flight controller's loop timing: per tick, the period error (start-to-start interval minus the
period), the compute time (frame in to answer out) and the sensor age (frame arrival to its use), counted in
histograms for percentiles (bounded memory, however long the flight), a recent window for live display, and
optionally written to ``fc_loop.f64`` (float64 rows of tick start [s since start], period error [s], compute
[s], sensor age [s]) so `hexlink report` can redo it.
"""

from __future__ import annotations

import time
from array import array
from collections import deque
from pathlib import Path

from hexlink.link.logs import Float64Log
from hexlink.link.stats import Histogram, percentiles_ms

COLUMNS = ("t_s", "period_error_s", "compute_s", "sensor_age_s")
RECENT = 400


class LoopTiming:
    def __init__(self, period_s: float, log_path: Path | None = None):
        self.period = period_s
        self.t0 = time.monotonic()
        self.last_start: float | None = None
        self.period_error = Histogram()
        self.compute = Histogram()
        self.sensor_age = Histogram()
        self.recent = deque(maxlen=RECENT)
        self.overruns = 0
        self.log = Float64Log(log_path, len(COLUMNS)) if log_path else None

    def tick(self, start: float, end: float, frame_arrival: float | None) -> None:
        err = 0.0 if self.last_start is None else (start - self.last_start) - self.period
        self.last_start = start
        comp = end - start
        age = start - frame_arrival if frame_arrival is not None else 0.0
        self.period_error.add(err)
        self.compute.add(comp)
        self.sensor_age.add(age)
        if err > self.period:
            self.overruns += 1
        self.recent.append((err, comp, age))
        if self.log is not None:
            self.log.append_row((start - self.t0, err, comp, age))
            self.log.maybe_flush(end)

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
        if self.log is not None:
            self.log.flush()

    def close(self) -> None:
        if self.log is not None:
            self.log.close()
