"""Gaussian sensor noise, seeded: one draw per measurement, held until the next one."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Sensor-frame order: x, y, z, vx, vy, vz, roll, pitch, yaw, p, q, r.
PAPER_NOISE_SIGMAS = (0.02, 0.02, 0.02, 0.05, 0.05, 0.05, 1e-3, 1e-3, 1e-3, 1e-2, 1e-2, 1e-2)


@dataclass(frozen=True)
class NoiseSpec:
    """Standard deviations per sensor-frame element (docs/paper.md section 4 for z and the angles)."""

    sigmas: tuple[float, ...] = PAPER_NOISE_SIGMAS
    seed: int = 0

    def __post_init__(self) -> None:
        if len(self.sigmas) != 12 or any(not (s >= 0) for s in self.sigmas):
            raise ValueError("noise needs 12 non-negative standard deviations")


def add_noise(frame, draw) -> tuple[float, ...]:
    """A sensor frame with one draw of noise added, element by element (12 of each)."""
    return (frame[0] + draw[0], frame[1] + draw[1], frame[2] + draw[2], frame[3] + draw[3], frame[4] + draw[4],
            frame[5] + draw[5], frame[6] + draw[6], frame[7] + draw[7], frame[8] + draw[8], frame[9] + draw[9],
            frame[10] + draw[10], frame[11] + draw[11])


class SensorNoise:
    """Draw k is always the same for a given seed, whatever the chunking (numpy default_rng)."""

    CHUNK = 4096

    def __init__(self, spec: NoiseSpec):
        self.spec = spec
        self._rng = np.random.default_rng(spec.seed)
        self._block = np.empty((0, 12))
        self._rows: list[list[float]] | None = None     # the block as floats, made when ``draw`` first needs it
        self._next = 0
        self._sig = np.asarray(spec.sigmas, dtype=float)

    def _refill(self) -> None:
        self._block = self._rng.standard_normal((self.CHUNK, 12)) * self._sig
        self._rows = None
        self._next = 0

    def draw(self) -> list[float]:
        if self._next >= len(self._block):
            self._refill()
        if self._rows is None:
            self._rows = self._block.tolist()
        row = self._rows[self._next]
        self._next += 1
        return row

    def draw_rows(self, n: int) -> np.ndarray:
        """The next ``n`` draws as an (n, 12) array: the numbers ``n`` calls of ``draw`` would give (the batch
        kernel takes its noise this way)."""
        take = min(n, len(self._block) - self._next)
        head = self._block[self._next:self._next + take]
        self._next += take
        if take == n:
            return head.copy()
        # The generator's stream does not depend on how it is chunked: draw the rest directly (no spare block).
        rest = self._rng.standard_normal((n - take, 12)) * self._sig
        self._block, self._rows, self._next = np.empty((0, 12)), None, 0
        return np.concatenate((head, rest))


class NoiseStream:
    """Seeded Gaussian draws for any sensor of ``len(sigmas)`` channels, drawn in chunks like ``SensorNoise``
    (draw k is the same for a given seed whatever the chunking). ``stream`` keeps sensors apart: the IMU's
    accelerometer (``sim.imu``) draws from stream 1 of the same seed, so it is independent of the sensor frame's
    noise (stream 0 is ``SensorNoise``'s own generator, ``default_rng(seed)``)."""

    CHUNK = 4096

    def __init__(self, sigmas: tuple[float, ...], seed: int = 0, stream: int = 1):
        if not sigmas or any(not (s >= 0) for s in sigmas):
            raise ValueError("noise needs non-negative standard deviations")
        self._rng = np.random.default_rng([seed, stream])
        self._sig = np.asarray(sigmas, dtype=float)
        self._rows: list[list[float]] = []
        self._next = 0

    def draw(self) -> list[float]:
        if self._next >= len(self._rows):
            self._rows = (self._rng.standard_normal((self.CHUNK, len(self._sig))) * self._sig).tolist()
            self._next = 0
        row = self._rows[self._next]
        self._next += 1
        return row
