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
    Magnitudes below 0.1 us count as zero; above 1000 s in the top bin (the maximum stays exact).

    ``add`` is on the hot path (several per controller tick): it only stores the sample in a fixed buffer,
    and the buffer is counted into the bins with numpy when it is full or when a figure is asked for."""

    LOW_S = 1e-7
    RATIO = 1.01
    BINS = int(math.ceil(math.log(1e3 / LOW_S) / math.log(RATIO))) + 1
    PENDING = 1024

    def __init__(self) -> None:
        self._pos = np.zeros(self.BINS, dtype=np.int64)
        self._neg = np.zeros(self.BINS, dtype=np.int64)
        self._zero = 0
        self._n = 0
        self._max = -math.inf
        self._min = math.inf
        self._pending = array("d", bytes(8 * self.PENDING))
        self._k = 0

    def add(self, v: float) -> None:
        if v != v:                                   # NaN is not a duration
            return
        k = self._k
        self._pending[k] = v
        self._k = k + 1
        if k + 1 == self.PENDING:
            self._fold()

    def _fold(self) -> None:
        k = self._k
        if not k:
            return
        v = np.frombuffer(self._pending, dtype=np.float64, count=k)
        self._k = 0
        self._n += k
        self._max = max(self._max, float(v.max()))
        self._min = min(self._min, float(v.min()))
        m = np.abs(v)
        small = m < self.LOW_S
        self._zero += int(small.sum())
        with np.errstate(divide="ignore"):
            i = np.minimum((np.log(np.where(small, self.LOW_S, m) / self.LOW_S) / math.log(self.RATIO)).astype(
                np.int64), self.BINS - 1)
        big = ~small
        self._pos += np.bincount(i[big & (v > 0.0)], minlength=self.BINS)
        self._neg += np.bincount(i[big & (v < 0.0)], minlength=self.BINS)

    @property
    def n(self) -> int:
        return self._n + self._k

    @property
    def max(self) -> float:
        self._fold()
        return self._max

    @property
    def min(self) -> float:
        self._fold()
        return self._min

    def _value(self, i: int, sign: float) -> float:
        return sign * self.LOW_S * self.RATIO ** (i + 0.5)    # the middle of bin i

    def quantile(self, q: float) -> float:
        """The q-quantile (0..1) to within the bins' 1% (NaN without samples)."""
        self._fold()
        if self.n == 0:
            return math.nan
        rank = q * (self.n - 1)
        # the bins in value order: most negative first, then zero, then the positive ones
        counts = np.concatenate((self._neg[::-1], [self._zero], self._pos))
        j = int(np.searchsorted(np.cumsum(counts), rank, side="right"))
        if j < self.BINS:
            return max(self._min, self._value(self.BINS - 1 - j, -1.0))
        if j == self.BINS:
            return 0.0
        if j > 2 * self.BINS:
            return self._max
        return min(self._max, self._value(j - self.BINS - 1, 1.0))

    def summary_ms(self) -> dict[str, float]:
        if self.n == 0:
            return dict(_NAN_SUMMARY)
        return {"p50": self.quantile(0.5) * 1e3, "p99": self.quantile(0.99) * 1e3, "max": self.max * 1e3,
                "n": self.n}

    def __len__(self) -> int:
        return self.n
