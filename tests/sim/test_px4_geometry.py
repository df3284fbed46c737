"""The vehicle's geometry as PX4's control allocation needs it (``sim.links.px4.px4_rotor_params``): output k's
rotor where PX4's CA_ROTORk says, spinning the way its KM says, in the order the PX4 link drives the motors."""

from __future__ import annotations

import math
import re

import pytest

from sim.ardupilot_json import motor_map
from sim.links.px4 import px4_rotor_params
from sim.params import load_vehicle


def _table(lines: list[str]) -> dict[str, float]:
    return {m[1]: float(m[2]) for m in (re.fullmatch(r"param set-default (\w+) (\S+)", line) for line in lines)}


def test_each_output_is_the_rotor_where_ca_rotor_puts_it():
    rotors = load_vehicle().rotors
    p = _table(px4_rotor_params(rotors))
    m = motor_map(rotors)
    assert p["CA_ROTOR_COUNT"] == 6 and p["MAV_TYPE"] == 13
    for k, i in enumerate(m.rotor_of):
        az = math.radians(rotors.azimuth_deg[i])                       # counter-clockwise from the nose, FLU
        px, py = p[f"CA_ROTOR{k}_PX"], p[f"CA_ROTOR{k}_PY"]
        assert (px, -py) == pytest.approx((0.3 * math.cos(az), 0.3 * math.sin(az)), abs=1e-4)   # FRD: y right
        assert math.copysign(1, p[f"CA_ROTOR{k}_KM"]) == rotors.spin[i]                        # + counter-clockwise
    assert sum(p[f"CA_ROTOR{k}_KM"] for k in range(6)) == pytest.approx(0.0)                  # no net yaw
    assert not any(v == 0.0 and math.copysign(1, v) < 0 for v in p.values())                 # no "-0.0000"
