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


class SensorNoise:
    """Draw k is always the same for a given seed, whatever the chunking (numpy default_rng)."""

    CHUNK = 4096

    def __init__(self, spec: NoiseSpec):
        self.spec = spec
        self._rng = np.random.default_rng(spec.seed)
        self._rows: list[list[float]] = []
        self._next = 0
        self._sig = np.asarray(spec.sigmas, dtype=float)

    def draw(self) -> list[float]:
        if self._next >= len(self._rows):
            block = self._rng.standard_normal((self.CHUNK, 12)) * self._sig
            self._rows = block.tolist()
            self._next = 0
        row = self._rows[self._next]
        self._next += 1
        return row
