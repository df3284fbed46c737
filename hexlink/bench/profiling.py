"""Where a tick's time goes: cProfile figures turned into microseconds per tick, function by function and by
part of the system (the benches' ``--profile`` and ``tools/profile_tick.py``).

cProfile slows every call by about the same factor, so read the split, not the sum; start-up (imports) is
kept apart so that a short run does not show it as tick time.
"""

from __future__ import annotations

import pstats

CATEGORIES = (
    ("socket calls, incl. waiting for the peer", ("method 'sendto'", "method 'recvfrom'", "method 'settimeout'",
                                                  "method 'recv'", "method 'poll'", "select", "time.sleep")),
    ("codec (pymavlink)", ("pymavlink",)),
    ("codec (precompiled)", ("hexlink/link/fastcodec.py", "<string>:", "fastcrc", "method 'pack' of",
                             "method 'unpack")),
    ("sim link layer (hexlink.link.wire)", ("hexlink/link/wire.py", "hexlink/link/frames.py")),
    ("physics", ("sim/rigid_body.py", "sim/compiled.py", "sim/paper_model.py", "sim/plants.py", "sim/simulator.py",
                 "sim/integrator.py", "sim/disturbances.py", "sim/noise.py")),
    ("ESC curve and kinematics", ("hexlink/link/airframe.py", "hexlink/link/kinematics.py")),
    ("control", ("firmware_model/control/", "firmware_model/flight.py", "firmware_model/autopilot.py",
                 "firmware_model/modes/", "firmware_model/blending.py", "firmware_model/reference.py")),
    ("ground-station side", ("firmware_model/gcs/",)),
    ("statistics and timing", ("hexlink/link/linkstats.py", "hexlink/link/stats.py", "hexlink/link/looptiming.py",
                               "hexlink/link/clock.py")),
    ("logging", ("hexlink/link/logs.py",)),
)
START_UP = "start-up (imports)"
OTHER = "the process loops and the rest"


def short(path: str) -> str:
    for root in ("/hexlink/", "/sim/", "/firmware_model/", "/pymavlink/", "/tools/"):
        i = path.rfind(root)
        if i >= 0:
            return path[i + 1:]
    return path.rsplit("/", 1)[-1]


def _is_start_up(filename: str, func: str) -> bool:
    return func == "<module>" or "importlib" in filename or "<frozen" in filename


def rows(stats: pstats.Stats, ticks: int) -> list[tuple[float, float, float, str]]:
    """(own us/tick, cumulative us/tick, calls/tick, function), most own time first, start-up left out."""
    out = []
    for (filename, line, func), (_cc, ncalls, tottime, cumtime, _callers) in stats.stats.items():
        if _is_start_up(filename, func):
            continue
        out.append((tottime / ticks * 1e6, cumtime / ticks * 1e6, ncalls / ticks, f"{short(filename)}:{line} {func}"))
    out.sort(reverse=True)
    return out


def split(stats: pstats.Stats, ticks: int) -> list[tuple[str, float]]:
    """Own time per part of the system, in us per tick, largest first."""
    totals: dict[str, float] = {}
    for (filename, _line, func), (_cc, _nc, tottime, _ct, _callers) in stats.stats.items():
        key = f"{filename}:{func}"
        cat = START_UP if _is_start_up(filename, func) else next(
            (name for name, needles in CATEGORIES if any(n in key for n in needles)), OTHER)
        totals[cat] = totals.get(cat, 0.0) + tottime
    return sorted(((k, v / ticks * 1e6) for k, v in totals.items()), key=lambda kv: -kv[1])


def report(stats: pstats.Stats, ticks: int, top: int = 12, indent: str = "  ") -> list[str]:
    """The split by part, then the ``top`` functions, as lines."""
    lines = [indent + "by part (us per tick): " + ", ".join(f"{k} {v:.1f}" for k, v in split(stats, ticks)
                                                         if v >= 0.05)]
    lines.append(f"{indent}{'own us/tick':>12}{'cum us/tick':>13}{'calls/tick':>12}  function")
    for own, cum, calls, name in rows(stats, ticks)[:top]:
        lines.append(f"{indent}{own:>12.2f}{cum:>13.2f}{calls:>12.1f}  {name}")
    return lines
