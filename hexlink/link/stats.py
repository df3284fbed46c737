"""Summary statistics for timing samples."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def percentiles_ms(samples_s: Sequence[float]) -> dict[str, float]:
    """p50 / p99 / max of samples in seconds, reported in milliseconds (NaN when there are none)."""
    if len(samples_s) == 0:
        return {"p50": math.nan, "p99": math.nan, "max": math.nan, "n": 0}
    a = np.asarray(samples_s, dtype=float)
    p50, p99 = np.percentile(a, [50, 99])
    return {"p50": float(p50) * 1e3, "p99": float(p99) * 1e3, "max": float(a.max()) * 1e3, "n": int(a.size)}
