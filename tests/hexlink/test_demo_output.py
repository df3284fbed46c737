"""`hexlink demo`'s two takeoff figures say what each measures: "reached" is the telemetry's first altitude above
the target less the band, timed from the takeoff's acceptance; the settle time is the simulator's true altitude,
from lift-off until it is within the band and stays there SETTLE_HOLD_S (checked against the computation)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hexlink.demo import SETTLE_HOLD_S, _print_summary, _summary, reached_line
from hexlink.sitl.processes import Flight


def test_the_reached_line_names_the_band_the_target_and_the_clock():
    assert reached_line(4.912, 3.71) == ("reached 4.91 m (the first telemetry above 4.9 m = 5 m - 0.1 m) 3.7 s "
                                         "after the takeoff was accepted (simulated time)")


def _states(z: np.ndarray, dt: float) -> np.ndarray:
    s = np.zeros((len(z), 13))
    s[:, 0] = np.arange(len(z)) * dt
    s[:, 3] = z
    return s


def test_the_settle_time_is_what_its_line_says(capsys):
    dt = 0.01
    t = np.arange(0, 12, dt)
    z = np.where(t < 1.0, 0.0, np.minimum(5.0, 5.0 * (t - 1.0) / 2.0))     # lift-off just after 1 s, 5 m at 3 s
    z = np.where((t >= 3.3) & (t < 3.5), 5.3, z)                            # a bounce out of the band: not settled
    z = np.where(t > 11.0, 0.0, z)
    s = _summary(Flight(summary={}, log_dir=None, states=_states(z, dt)), {}, 0, 0.0)
    liftoff = t[np.nonzero(z > 0.2)[0][0]]
    assert SETTLE_HOLD_S == 1.0
    assert s["settle_time_s"] == pytest.approx(3.5 - liftoff, abs=1.5 * dt)    # after the bounce, not at 2.96 s
    s["result"] = "ok"
    _print_summary(s, Path("out/demo"))
    out = capsys.readouterr().out
    assert (f"takeoff to 5 m: settle time {s['settle_time_s']:.3g} s (from lift-off above 0.2 m until the true "
            "altitude is within 0.1 m of 5 m and stays there 1 s), max altitude") in out
