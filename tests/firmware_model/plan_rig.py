"""Flying plans with the in-process ``Rig`` (tests/firmware_model/test_autopilot.py): PlanItems written short, and
a flight that records what ground stations would see on the way (STATUSTEXTs, MISSION_ITEM_REACHED) with the
simulation time and the vehicle's true state at that tick."""

from __future__ import annotations

import math
from typing import NamedTuple

from firmware_model.interface import Mode, Result
from firmware_model.mission.items import FENCE, MISSION, NAV_TAKEOFF, NAV_WAYPOINT, PlanItem
from tests.firmware_model.test_autopilot import Rig, Sample

HOME = PlanItem(0, NAV_WAYPOINT, (0.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, True)
ACCEPTED = Result("accepted")


def item(seq: int, command: int, x: float | None = None, y: float | None = None, z: float = 0.0,
         p: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)) -> PlanItem:
    """An item; with x and y None it has no position ("where the vehicle is")."""
    has = x is not None and y is not None
    params = tuple(float(v) for v in p) + (0.0,) * (4 - len(p))
    return PlanItem(seq, command, params, float(x or 0.0), float(y or 0.0), float(z), has)


def mission(*items: tuple) -> tuple[PlanItem, ...]:
    """Home, then ``(command, x, y, z, params)`` tuples numbered from 1 (x, y None: no position)."""
    out = [HOME]
    for seq, spec in enumerate(items, start=1):
        command, *rest = spec
        out.append(item(seq, command, *rest))
    return tuple(out)


class Event(NamedTuple):
    t: float
    what: str | int               # a STATUSTEXT's text, or a reached item's seq
    f: tuple[float, ...]          # the true state at that tick


class Flight(NamedTuple):
    samples: list[Sample]
    texts: list[Event]
    reached: list[Event]
    seqs: list[int]               # Status.mission_seq each time it changed

    def said(self, text: str) -> list[Event]:
        return [e for e in self.texts if e.what == text]

    def first(self, text: str) -> Event:
        hits = self.said(text)
        assert hits, f"never said {text!r}: {[e.what for e in self.texts]}"
        return hits[0]

    @property
    def reached_seqs(self) -> list[int]:
        return [e.what for e in self.reached]


def fly(rig: Rig, seconds: float, until=None, until_reached: int | None = None) -> Flight:
    """Tick for ``seconds`` (or until ``until(sample)``, or until item ``until_reached`` is reached), collecting
    the texts and reached items of each tick."""
    samples, texts, reached, seqs = [], [], [], [rig.ap.status().mission_seq]
    for _ in range(int(round(seconds * 400))):
        s = rig.tick()[0]
        samples.append(s)
        texts += [Event(s.t, text, s.f) for _, text in rig.ap.drain_messages()]
        reached += [Event(s.t, seq, s.f) for seq in rig.ap.drain_reached()]
        seq = rig.ap.status().mission_seq
        if seq != seqs[-1]:
            seqs.append(seq)
        if until is not None and until(s) or until_reached is not None and reached and \
                reached[-1].what == until_reached:
            break
    return Flight(samples, texts, reached, seqs)


def auto_rig(plan: tuple[PlanItem, ...], fence: tuple[PlanItem, ...] = (), **params: float) -> Rig:
    """A rig on the ground with ``plan`` (and the FENCE plan ``fence``) loaded, in AUTO and armed (AUTO_OPTIONS 1:
    arming in AUTO allowed)."""
    rig = Rig(AUTO_OPTIONS=1, **params)
    rig.ap.set_plan(FENCE, fence)
    rig.tick()
    rig.ap.set_plan(MISSION, plan)
    assert rig.ap.set_mode(Mode.AUTO) == ACCEPTED
    assert rig.ap.arm() == ACCEPTED
    return rig


def takeoff(z: float = 5.0) -> tuple:
    return (NAV_TAKEOFF, None, None, z)


def dist3(f: tuple[float, ...], x: float, y: float, z: float) -> float:
    return math.dist(f[:3], (x, y, z))


def disarmed(s: Sample) -> bool:
    return not s.armed
