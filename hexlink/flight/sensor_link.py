"""Faults on the sensor frames of the sampled closed loop (``RunSpec.link``): when each tick's frame arrives.

The fates come from the link's own seeded model (``hexlink.link.faults.FaultModel``, direction 0, keyed by the
frame's time as on the sim link), so a flight sees the same losses and delays in-process, in the batch kernel
and over the link. The controller ticks on the newest frame delivered by its tick and holds the last one while
frames are lost or late, as ``link_sweep`` flies it.
"""

from __future__ import annotations

import math

import numpy as np

from firmware_model.flight import frame_time_s
from hexlink.link.faults import FaultModel, FaultSpec
from hexlink.link.wire import frame_time_us

SENSOR_DIRECTION = 0             # the fault model's direction of the sensor frames (sim -> controller)
ANSWER_DIRECTION = 1             # ... and of the answers (controller -> sim)
READY_SLACK_S = 1e-12            # a frame or answer due at a tick's time is there at that tick


def sensor_deliveries(spec: FaultSpec, ticks: int, rate_hz: float) -> np.ndarray:
    """The arrival time [s] of the sensor frame of each tick (inf when it is lost)."""
    if spec.empty:               # a clean link: each frame arrives when it is sent, no fate to draw
        return np.array([frame_time_s(frame_time_us(tick, rate_hz)) for tick in range(ticks)])
    model = FaultModel(spec, SENSOR_DIRECTION)
    out = np.full(ticks, math.inf)
    for tick in range(ticks):
        t_us = frame_time_us(tick, rate_hz)
        t = frame_time_s(t_us)
        copies = model.decide(b"", t, t, t_us).copies
        if copies:
            out[tick] = t + min(delay for delay, _ in copies)
    return out


def frame_sources(deliveries: np.ndarray, rate_hz: float) -> np.ndarray:
    """For each tick, the tick whose frame the controller flies on (-1 before the first arrives): the newest frame
    delivered by then, held while none newer arrives."""
    ticks = len(deliveries)
    times = np.array([frame_time_s(frame_time_us(k, rate_hz)) for k in range(ticks)])
    ready_at = np.searchsorted(times + READY_SLACK_S, deliveries, side="left")   # first tick with t + slack >= due
    newest = np.full(ticks, -1, dtype=np.int64)
    arrived = ready_at < ticks
    np.maximum.at(newest, ready_at[arrived], np.nonzero(arrived)[0])
    return np.maximum.accumulate(newest)
