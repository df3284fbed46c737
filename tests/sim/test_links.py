"""The physics-link registry (sim.links): --protocol's choices and help come from it, and every registered link
has every member of the serve loop's ``PhysicsLink``. The toy link in tests/e2e/test_physics_link.py flies one."""

from __future__ import annotations

import dataclasses

import pytest

from sim import links
from sim.options import SimOptions
from sim.serve import PhysicsLink

MEMBERS = sorted(set(PhysicsLink.__annotations__) | {
    name for name, value in vars(PhysicsLink).items() if callable(value) or isinstance(value, property)}
    - {name for name in vars(PhysicsLink) if name.startswith("_")})


def test_the_protocol_has_the_members_the_loop_uses():
    assert {"flush_every", "sim", "states", "ticks", "ready", "start", "step", "finished", "linked", "never_heard",
            "fell_silent", "done", "summary", "flush", "close"} == set(MEMBERS)


@pytest.mark.parametrize("protocol", list(links.LINKS))
def test_each_registered_link_has_every_member(protocol):
    cls = links.link_class(protocol)
    missing = [m for m in MEMBERS if not hasattr(cls, m) and m not in ("sim", "states", "ticks")]
    assert not missing, (protocol, missing)
    assert isinstance(cls.flush_every, int) and cls.flush_every >= 1


def test_the_protocol_option_derives_from_the_registry(monkeypatch):
    field = next(f for f in dataclasses.fields(SimOptions) if f.name == "protocol")
    assert field.metadata["choices"] == tuple(links.LINKS) == ("mavlink", "ardupilot-json")
    assert field.metadata["help"] == ("the sim link: mavlink (hexlink's flight controller, docs/sitl.md) or "
                                      "ardupilot-json (a real ArduPilot SITL, docs/ardupilot.md)")
    with pytest.raises(ValueError, match="--protocol must be one of"):
        SimOptions(protocol="toy")
    monkeypatch.setitem(links.LINKS, "toy", links.LinkEntry("tests.e2e.test_physics_link", "a toy"))
    assert SimOptions(protocol="toy").protocol == "toy"
    assert links.protocols_help().endswith(", ardupilot-json (a real ArduPilot SITL, docs/ardupilot.md) or toy (a toy)")
    assert links.link_class("toy").__name__ == "ToyTcpLink"
