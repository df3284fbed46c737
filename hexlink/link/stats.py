"""Summary statistics for timing samples: from a finished array (reports, benchmarks), or streamed into a
histogram of bounded size (the processes' own figures, which must not grow with the length of a flight)."""

from __future__ import annotations

import math
from array import array
from collections.abc import Sequence

import numpy as np

_NAN_SUMMARY = {"p50": math.nan, "p99": math.nan, "max": math.nan, "n": 0}


def percentiles_ms(samples_s: Sequence[float] | Histogram) -> dict[str, float]:
    """p50 / p99 / max of samples in seconds, reported in milliseconds (NaN when there are none)."""
    if isinstance(samples_s, Histogram):
        return samples_s.summary_ms()
    if len(samples_s) == 0:
        return dict(_NAN_SUMMARY)
    a = np.asarray(samples_s, dtype=float)
    p50, p99 = np.percentile(a, [50, 99])
    return {"p50": float(p50) * 1e3, "p99": float(p99) * 1e3, "max": float(a.max()) * 1e3, "n": int(a.size)}


class Histogram:
    """Durations (seconds, of either sign) counted in log-spaced bins 1% wide from 0.1 us to 1000 s, plus the
    exact count, maximum and minimum: percentiles to 1% in a fixed 33 KiB, whatever the number of samples.
    Magnitudes below 0.1 us count as zero; above 1000 s in the top bin (the maximum stays exact)."""

    LOW_S = 1e-7
    RATIO = 1.01
    BINS = int(math.ceil(math.log(1e3 / LOW_S) / math.log(RATIO))) + 1

    def __init__(self) -> None:
        self._pos = array("Q", bytes(8 * self.BINS))
        self._neg = array("Q", bytes(8 * self.BINS))
        self._zero = 0
        self.n = 0
        self.max = -math.inf
        self.min = math.inf
        self._scale = 1.0 / math.log(self.RATIO)

    def add(self, v: float) -> None:
        if v != v:                                   # NaN is not a duration
            return
        self.n += 1
        if v > self.max:
            self.max = v
        if v < self.min:
            self.min = v
        m = v if v >= 0.0 else -v
        if m < self.LOW_S:
            self._zero += 1
            return
        i = int(math.log(m / self.LOW_S) * self._scale)
        if i >= self.BINS:
            i = self.BINS - 1
        (self._pos if v > 0.0 else self._neg)[i] += 1

    def _value(self, i: int, sign: float) -> float:
        return sign * self.LOW_S * self.RATIO ** (i + 0.5)    # the middle of bin i

    def quantile(self, q: float) -> float:
        """The q-quantile (0..1) to within the bins' 1% (NaN without samples)."""
        if self.n == 0:
            return math.nan
        rank = q * (self.n - 1)
        seen = 0
        for i in range(self.BINS - 1, -1, -1):          # most negative first
            c = self._neg[i]
            if c and seen + c > rank:
                return max(self.min, self._value(i, -1.0))
            seen += c
        if seen + self._zero > rank:
            return 0.0
        seen += self._zero
        for i in range(self.BINS):
            c = self._pos[i]
            if c and seen + c > rank:
                return min(self.max, self._value(i, 1.0))
            seen += c
        return self.max

    def summary_ms(self) -> dict[str, float]:
        if self.n == 0:
            return dict(_NAN_SUMMARY)
        return {"p50": self.quantile(0.5) * 1e3, "p99": self.quantile(0.99) * 1e3, "max": self.max * 1e3,
                "n": self.n}

    def __len__(self) -> int:
        return self.n
