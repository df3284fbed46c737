"""The flight-mode registry (firmware_model.modes): every registered mode is in the Mode enum, accepted by
DO_SET_MODE (the commands table) and by the GCS server's SET_MODE path, known by the client's table, and settable
on the autopilot; and a mode added the way docs/autopilot.md says ("Adding a flight mode": its module and its line
in registry.py) is all of that, and flies, with nothing else touched."""

from __future__ import annotations

import inspect
import math
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as m

from firmware_model.airframe import load_fc_airframe
from firmware_model.autopilot import Autopilot, Result
from firmware_model.control.gains import load_preset
from firmware_model.gcs import telemetry as tm
from firmware_model.gcs.commands import COMMANDS, MESSAGES
from firmware_model.gcs.server import GcsServer
from firmware_model.interface import ACCEPTED, Mode
from firmware_model.mission.items import MISSION, NAV_TAKEOFF, NAV_WAYPOINT, PlanItem
from firmware_model.modes import MODE_NAMES, REGISTRY, FlightMode, ModeHost, mode_enum
from firmware_model.modes.stabilize import Stabilize
from firmware_model.params import ParamStore, parameter_table
from firmware_model.settings import load_flight_settings
from hexlink.gcs import client
from hexlink.link.state import ZERO_FRAME
from hexlink.link.wire import Codec
from tests.firmware_model.test_autopilot import Rig, xy_dist
from tests.firmware_model.test_gcs_server import make_server

ROOT = Path(__file__).resolve().parents[2]
SET_MODE_RULE = next(r for r in MESSAGES if r.name == "SET_MODE")


@pytest.fixture
def server():
    pre = load_preset()
    store = ParamStore(parameter_table(pre.smc, pre.pid, load_flight_settings(), "smc", 400.0, 1))
    ap = Autopilot(load_fc_airframe(), pre.smc, pre.pid, store, 400.0, wall_clock=lambda: 0.0)
    ap.step(0, ZERO_FRAME)
    ap.set_plan(MISSION, (PlanItem(0, NAV_WAYPOINT, (0.0,) * 4, 0.0, 0.0, 0.0, True),   # AUTO needs a mission
                          PlanItem(1, NAV_TAKEOFF, (0.0,) * 4, 0.0, 0.0, 5.0, False)))
    srv = make_server(ap, store)
    yield srv, ap
    srv.close()


def do_set_mode(number: float) -> tuple[float, ...]:
    return (float(m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(number), 0.0, 0.0, 0.0, 0.0, 0.0)


def set_mode_by_message(srv: GcsServer, number: int) -> int | None:
    """A SET_MODE message from a ground station on 127.0.0.1, through the server's message path: the result of the
    COMMAND_ACK (command 11) that comes back over UDP, or None if none came within 5 s."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as gcs:
        gcs.bind(("127.0.0.1", 0))
        gcs.settimeout(0.1)
        link = srv.links[0]
        peer = link._udp_peer(gcs.getsockname())
        msg = m.MAVLink_set_mode_message(1, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number)
        (parsed,) = Codec(255, 190).parse(msg.pack(m.MAVLink(None, 255, 190)))
        srv._handle(link, peer, parsed)
        replies = Codec(255, 190)
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            srv.service(force=True)
            try:
                data = gcs.recv(65535)
            except TimeoutError:
                continue
            for reply in replies.parse(data):
                if reply.get_type() == "COMMAND_ACK" and reply.command == m.MAVLINK_MSG_ID_SET_MODE:
                    return reply.result
    return None


@pytest.mark.parametrize("cls", REGISTRY, ids=lambda cls: cls.name)
def test_every_registered_mode_is_known_everywhere_and_settable(server, cls):
    srv, ap = server
    number, name = cls.number, cls.name
    assert Mode(number).name == name and MODE_NAMES[number] == name
    assert client.MODE_NAMES[number] == name and client.MODES[name] == number
    rule = COMMANDS[m.MAV_CMD_DO_SET_MODE]
    assert rule.check(do_set_mode(number), None) is None
    assert f"{name} {number}" in SET_MODE_RULE.accepts                        # the docs' table
    other = next(c.number for c in REGISTRY if c.number != number)
    assert ap.set_mode(other) == ACCEPTED and ap.mode == other
    assert srv.decide(m.MAV_CMD_DO_SET_MODE, do_set_mode(number), None)[0] == m.MAV_RESULT_ACCEPTED
    assert ap.mode == number and type(ap.flight_mode) is cls
    assert tm.heartbeat(ap.status()).custom_mode == number
    assert ap.set_mode(other) == ACCEPTED
    assert set_mode_by_message(srv, number) == m.MAV_RESULT_ACCEPTED
    assert ap.mode == number and type(ap.flight_mode) is cls


def test_a_number_no_mode_has_is_refused_on_both_paths(server):
    srv, ap = server
    unknown = 7                                                               # ArduCopter's CIRCLE: not flown here
    assert unknown not in MODE_NAMES and client.MODES["CIRCLE"] == unknown
    assert srv.decide(m.MAV_CMD_DO_SET_MODE, do_set_mode(unknown), None)[0] == m.MAV_RESULT_FAILED
    assert any("DO_SET_MODE p2 not accepted" in text for _, text in ap.drain_messages())
    assert set_mode_by_message(srv, unknown) == m.MAV_RESULT_FAILED
    assert ap.mode == Mode.STABILIZE


def test_a_number_or_a_name_registered_twice_is_an_error():
    class Twin(Stabilize):
        name = "TWIN"                     # STABILIZE's number

    class Namesake(Stabilize):
        number = 1                        # STABILIZE's name

    with pytest.raises(ValueError, match="number 0 registered twice"):
        mode_enum((Stabilize, Twin))
    with pytest.raises(ValueError, match="name STABILIZE registered twice"):
        mode_enum((Stabilize, Namesake))
    assert [(e.name, e.value) for e in mode_enum(REGISTRY)] == [(c.name, c.number) for c in REGISTRY]


def test_every_mode_has_a_number_and_a_name_and_only_the_base_is_not_registered():
    assert all(issubclass(c, FlightMode) and isinstance(c.number, int) and c.name.isupper() for c in REGISTRY)
    assert FlightMode not in REGISTRY


def test_the_autopilot_is_the_host_modes_fly_through(server):
    """What a mode may use of the autopilot (``ModeHost``) is there, with the same parameters."""
    _, ap = server
    methods = [n for n, v in vars(ModeHost).items() if callable(v) and not n.startswith("_")]
    assert {"start_from", "z_to_target", "descend", "pilot_vertical", "position_loop", "setpoint_for"} <= set(methods)
    for name in methods:
        assert list(inspect.signature(getattr(ModeHost, name)).parameters)[1:] == \
            list(inspect.signature(getattr(ap, name)).parameters), name
    for name in inspect.get_annotations(ModeHost):
        assert hasattr(ap, name), name
    assert all(mode.host is ap for mode in ap.modes.values())


# --- a mode added as docs/autopilot.md says, in a copy of firmware_model ----------------------------------------

BRAKE = '''"""BRAKE 17: stop and hold the position and altitude where the mode was entered; the sticks are ignored."""

from __future__ import annotations

from firmware_model.modes.base import FlightMode


class Brake(FlightMode):
    number = 17
    name = "BRAKE"
    holds_xy = True
'''


def fly_the_added_mode() -> None:
    """In the copy (a subprocess): BRAKE is in the enum, the commands table and the docs' tables; it is refused for
    arming (not armable), set through DO_SET_MODE and SET_MODE, shown in the heartbeat, and it flies: entered while
    flying north, it comes back to where it was entered and holds."""
    brake = Mode["BRAKE"]
    rule = COMMANDS[m.MAV_CMD_DO_SET_MODE]
    assert brake == 17 and rule.check(do_set_mode(brake), None) is None
    assert "17 BRAKE" in rule.params[1].describe() and "BRAKE 17" in SET_MODE_RULE.accepts
    assert client.MODES["BRAKE"] == brake
    rig = Rig()
    rig.tick()
    srv = make_server(rig.ap, rig.store)
    try:
        assert srv.decide(m.MAV_CMD_DO_SET_MODE, do_set_mode(brake), None)[0] == m.MAV_RESULT_ACCEPTED
        assert rig.ap.arm() == Result("failed", "Arm: mode BRAKE not armable")
        rig.take_off(3.0, seconds=4.0)
        rig.ap.set_position_target(10.0, 0.0, 3.0)
        rig.run(1.5)
        assert rig.f[3] > 1.0                                                 # flying north
        assert set_mode_by_message(srv, brake) == m.MAV_RESULT_ACCEPTED
        assert rig.ap.mode == brake and type(rig.ap.flight_mode).__name__ == "Brake"
        assert tm.heartbeat(rig.ap.status()).custom_mode == brake
        entry = rig.ap.status().target
        samples = rig.run(6.0)
        assert all(abs(s.f[2] - 3.0) < 0.3 for s in samples)
        assert all(xy_dist(s.f, entry[0], entry[1]) < 0.3 for s in samples[-800:])
        assert math.hypot(rig.f[3], rig.f[4]) < 0.1
    finally:
        srv.close()


def test_a_mode_added_as_one_module_and_its_registry_line_is_settable_end_to_end(tmp_path):
    copy = tmp_path / "pkg"
    shutil.copytree(ROOT / "firmware_model", copy / "firmware_model", ignore=shutil.ignore_patterns("__pycache__"))
    modes = copy / "firmware_model" / "modes"
    (modes / "brake.py").write_text(BRAKE)
    registry = modes / "registry.py"
    text = registry.read_text()
    first_import = "from firmware_model.modes.alt_hold import AltHold\n"
    assert first_import in text and "    Land,\n)" in text
    text = text.replace(first_import, first_import + "from firmware_model.modes.brake import Brake\n")
    registry.write_text(text.replace("    Land,\n)", "    Land,\n    Brake,\n)"))
    script = tmp_path / "fly.py"
    script.write_text("from tests.firmware_model.test_modes import fly_the_added_mode\n\nfly_the_added_mode()\n"
                      "print('flew BRAKE')\n")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join((str(copy), str(ROOT))))
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300, cwd=tmp_path,
                       env=env)
    assert r.returncode == 0 and "flew BRAKE" in r.stdout, r.stdout + r.stderr
