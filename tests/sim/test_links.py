"""The physics-link registry (sim.links): the parsers take --protocol's choices from it, the process serves the one
it names and refuses an unknown one, and every registered link has every member of the serve loop's
``PhysicsLink``. The toy link in tests/e2e/test_physics_link.py flies one."""

from __future__ import annotations

import pytest

from hexlink.cli import build_parser as hexlink_parser
from sim.links import LINKS
from sim.options import SimOptions
from sim.process import build_parser, run
from sim.serve import PhysicsLink

MEMBERS = sorted(set(PhysicsLink.__annotations__) | {
    name for name, value in vars(PhysicsLink).items() if callable(value) or isinstance(value, property)}
    - {name for name in vars(PhysicsLink) if name.startswith("_")})


def _choices(parser, flag: str) -> tuple[str, ...]:
    for action in parser._actions:
        if flag in action.option_strings:
            return tuple(action.choices)
        sub = getattr(action, "choices", None)
        if isinstance(sub, dict):
            for child in sub.values():
                found = _choices(child, flag)
                if found:
                    return found
    return ()


def test_the_protocol_has_the_members_the_loop_uses():
    assert {"flush_every", "sim", "states", "ticks", "ready", "start", "step", "finished", "linked", "never_heard",
            "fell_silent", "done", "summary", "flush", "close"} == set(MEMBERS)


@pytest.mark.parametrize("protocol", list(LINKS))
def test_each_registered_link_has_every_member(protocol):
    cls = LINKS[protocol]
    missing = [m for m in MEMBERS if not hasattr(cls, m) and m not in ("sim", "states", "ticks")]
    assert not missing, (protocol, missing)
    assert isinstance(cls.flush_every, int) and cls.flush_every >= 1


def test_the_protocol_option_derives_from_the_registry(monkeypatch):
    assert tuple(LINKS) == ("mavlink", "ardupilot-json", "px4")
    assert _choices(build_parser(), "--protocol") == tuple(LINKS)
    assert _choices(hexlink_parser(), "--protocol") == tuple(LINKS)          # hexlink sim and hexlink sitl

    class Toy:
        pass

    monkeypatch.setitem(LINKS, "toy", Toy)
    assert _choices(build_parser(), "--protocol") == ("mavlink", "ardupilot-json", "px4", "toy")


def test_an_unknown_protocol_is_refused_naming_the_registered_ones(capsys):
    assert run(SimOptions(protocol="toy", quiet=True)) == 2
    assert "'toy': expected one of mavlink, ardupilot-json, px4" in capsys.readouterr().err
