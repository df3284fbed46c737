"""The magnetometer: the Earth's field at home, rotated into the body, plus the vehicle's hard-iron offset and
white noise. Body FRD, tesla.

The field from its declination D (east of true north), inclination I (below the horizontal) and intensity F:
north F cos I cos D, east F cos I sin D, down F sin I (NED), so world NWU (F cos I cos D, -F cos I sin D,
-F sin I). Home's values are WMM2025's (``[sensors.mag]`` of the vehicle file says so). The field does not change
over the few kilometres a flight covers. Soft iron and the motors' currents are not modelled.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hexlink.link.frames import flu_to_frd
from hexlink.link.kinematics import rotation_matrix
from sim.params import MagParams
from sim.sensors.base import Truth, Vec3, streams
from sim.sensors.faults import SensorFaultSpec, active


@dataclass(frozen=True)
class MagReading:
    t_s: float                # sample time [s]
    field_T: Vec3             # body FRD


def earth_field_nwu(p: MagParams) -> Vec3:
    """The Earth's field at home [T, world NWU]."""
    d, i, f = math.radians(p.declination_deg), math.radians(p.inclination_deg), p.intensity_T
    return (f * math.cos(i) * math.cos(d), -f * math.cos(i) * math.sin(d), -f * math.sin(i))


class MagModel:
    def __init__(self, params: MagParams, seed: int = 0, faults: SensorFaultSpec | None = None):
        self.p = params
        self.faults = faults or SensorFaultSpec()
        self.field = earth_field_nwu(params)
        self.noise, _ = streams(seed, "mag", 3)
        self._last: Vec3 | None = None      # the last reading's field, what a stuck magnetometer repeats

    def sample(self, truth: Truth) -> MagReading:
        t, p = truth.t_s, self.p
        n = self.noise.draw()
        if self._last is not None and active(self.faults.mag_stuck, t):
            return MagReading(t, self._last)
        r = rotation_matrix(*truth.quat)
        m = self.field
        body = flu_to_frd((r[0] * m[0] + r[3] * m[1] + r[6] * m[2], r[1] * m[0] + r[4] * m[1] + r[7] * m[2],
                           r[2] * m[0] + r[5] * m[1] + r[8] * m[2]))          # R^T m, then FLU -> FRD
        off = list(p.hard_iron_T)
        for ev in active(self.faults.mag_offset, t):
            off = [a + b for a, b in zip(off, ev.offset_T)]
        s = p.noise_T
        out = (body[0] + off[0] + s * n[0], body[1] + off[1] + s * n[1], body[2] + off[2] + s * n[2])
        self._last = out
        return MagReading(t, out)
