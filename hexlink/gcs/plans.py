"""Plans on the ground-station side: missions, fences and rally points as a neutral item list, read from QGC WPL 110
files (pymavlink's ``mavwp`` parses them) and QGroundControl ``.plan`` files, and moved to and from a vehicle with
MAVLink's mission protocol (upload, download, clear; MISSION, FENCE and RALLY).

An ``Item`` is a MISSION_ITEM as a file writes it: x and y are latitude and longitude in degrees in a global frame,
plain numbers otherwise. A MISSION's item 0 is home (ArduPilot replaces it with its own). The protocol runs
through a ``hexlink.gcs.client.Vehicle``'s connection; every wait is bounded on the wall clock.

Upload: MISSION_COUNT, then each item as the vehicle asks for it (MISSION_REQUEST_INT or the old MISSION_REQUEST,
answered with MISSION_ITEM_INT) until its MISSION_ACK. While items are asked for, the vehicle re-asks by itself;
the count is sent again (the upload started over) when nothing answers it or the MISSION_ACK after the last item
does not come (a lost ACK: the vehicle, done, would answer a re-sent item with ERROR). Download:
MISSION_REQUEST_LIST, MISSION_COUNT, each item by MISSION_REQUEST_INT (each asked up to ``tries`` times), then
MISSION_ACK. Clear: MISSION_CLEAR_ALL until acked.
"""

from __future__ import annotations

import json
import math
import struct
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from pymavlink import mavutil, mavwp

from firmware_model.geodesy import global_to_local, local_to_global
from hexlink.link.airframe import Home


class Vehicle(Protocol):
    """What the protocol uses of a ground-station connection (``hexlink.gcs.client.Vehicle`` is one)."""

    conn: Any                       # the pymavlink connection
    latest: dict[str, object]       # the newest message of each type
    target_system: int

    def pump(self, duration_s: float = 0.0, until=None): ...

M = mavutil.mavlink
MISSION, FENCE, RALLY = M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY
TYPE_NAMES = {MISSION: "mission", FENCE: "fence", RALLY: "rally"}
TYPES_BY_NAME = {name: t for t, name in TYPE_NAMES.items()}
RESULT_NAMES = {k: v.name.removeprefix("MAV_MISSION_") for k, v in M.enums["MAV_MISSION_RESULT"].items()
                if v.name.startswith("MAV_MISSION_") and not v.name.endswith("ENUM_END")}
FENCE_COMMANDS = frozenset({M.MAV_CMD_NAV_FENCE_RETURN_POINT, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                            M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION, M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
                            M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION})
RALLY_COMMANDS = frozenset({M.MAV_CMD_NAV_RALLY_POINT})
# MISSION_ITEM_INT's x and y by frame (its definition): degrees x 1e7 in a global frame, metres x 1e4 in a local one
GLOBAL_FRAMES = frozenset({M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_INT,
                           M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_FRAME_GLOBAL_TERRAIN_ALT,
                           M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT})
LOCAL_FRAMES = frozenset({M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_ENU, M.MAV_FRAME_LOCAL_OFFSET_NED})
ABSOLUTE_FRAMES = frozenset({M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT})
MAX_FILE_BYTES = 4_000_000          # a plan file larger than this is refused before it is read
MAX_ITEMS = 5000                    # more items than this in one list is refused (ArduCopter keeps about 700)
INT32 = (-(1 << 31), (1 << 31) - 1)
FLOAT32_MAX = 3.4028234663852886e38
RETRY_S = 1.0                       # a step not answered this long is sent again (ArduPilot's own retry time)
TRIES = 5                           # sends of one step before giving up


class PlanError(ValueError):
    """A plan file or item list that cannot be uploaded as it is, said with the file and the item."""


class TransferError(RuntimeError):
    """The mission protocol stalled: a step unanswered after its retries (``Vehicle``'s methods raise it as
    ``ClientError``)."""


@dataclass(frozen=True)
class Item:
    """One item: the command (MAV_CMD), its frame (MAV_FRAME), params 1-4 (NaN: unset), x, y (degrees in a global
    frame, else plain values), z (m in the frame's sense), autocontinue and current."""

    command: int
    frame: int = M.MAV_FRAME_GLOBAL_RELATIVE_ALT
    params: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    autocontinue: bool = True
    current: int = 0

    def fields(self, seq: int, target: tuple[int, int]) -> tuple:
        """MISSION_ITEM_INT's fields for this item as number ``seq`` to ``target`` (system, component), without
        the mission type (a MAVLink 2 extension)."""
        return (target[0], target[1], seq, self.frame, self.command, self.current, int(self.autocontinue),
                *self.params, xy_int(self.frame, self.x), xy_int(self.frame, self.y), float(self.z))

    @classmethod
    def of_message(cls, msg) -> Item:
        """A MISSION_ITEM_INT (or MISSION_ITEM) as an Item."""
        x, y = msg.x, msg.y
        if msg.get_type() == "MISSION_ITEM_INT":
            x, y = xy_float(msg.frame, x), xy_float(msg.frame, y)
        return cls(int(msg.command), int(msg.frame), (float(msg.param1), float(msg.param2), float(msg.param3),
                                                      float(msg.param4)), float(x), float(y), float(msg.z),
                   bool(msg.autocontinue), int(msg.current))

    def same_as(self, other: Item) -> bool:
        """Equal as MISSION_ITEM_INT carries them (x and y rounded to its integers, z as float32), NaN equal to NaN
        (``current`` left out: the vehicle sets it)."""
        def f32(v: float) -> float:
            return struct.unpack("<f", struct.pack("<f", v))[0] if math.isfinite(v) else v

        def key(it: Item) -> tuple:
            ps = tuple("nan" if math.isnan(p) else f32(p) for p in it.params)
            return (it.command, it.frame, ps, xy_int(it.frame, it.x), xy_int(it.frame, it.y), f32(it.z),
                    it.autocontinue)
        return key(self) == key(other)


def xy_int(frame: int, v: float) -> int:
    scale = 1e7 if frame in GLOBAL_FRAMES else 1e4 if frame in LOCAL_FRAMES else 1.0
    return round(v * scale)


def xy_float(frame: int, v: int) -> float:
    scale = 1e7 if frame in GLOBAL_FRAMES else 1e4 if frame in LOCAL_FRAMES else 1.0
    return v / scale


@dataclass
class Plan:
    """What a plan file holds: a mission (item 0 home), fence items and rally points."""

    mission: list[Item] = field(default_factory=list)
    fence: list[Item] = field(default_factory=list)
    rally: list[Item] = field(default_factory=list)

    def of_type(self, mission_type: int) -> list[Item]:
        return {MISSION: self.mission, FENCE: self.fence, RALLY: self.rally}[mission_type]


# --- the local frame -------------------------------------------------------------------------------------------

def at_local(home: Home, north_m: float, east_m: float) -> tuple[float, float]:
    """The latitude and longitude ``north_m``, ``east_m`` from ``home`` (the flat earth the vehicle uses)."""
    lat, lon, _ = local_to_global(home, north_m, -east_m, 0.0)
    return lat, lon


def local_of(home: Home, item: Item) -> tuple[float, float, float] | None:
    """An item's (north, east, up) from ``home`` [m], or None if it has no position (not global, or lat and lon 0:
    "where the vehicle is")."""
    if item.frame not in GLOBAL_FRAMES or (item.x, item.y) == (0.0, 0.0):
        return None
    north, west = global_to_local(home, item.x, item.y)
    up = item.z - home.altitude_amsl_m if item.frame in ABSOLUTE_FRAMES else item.z
    return north, -west, up


# --- files -----------------------------------------------------------------------------------------------------

def load(path: str | Path) -> Plan:
    """A QGC WPL 110 file (by its first line; its items go to the mission, fence or rally by their commands) or a
    QGroundControl ``.plan`` JSON file. ``PlanError`` names the file and what is wrong."""
    p = Path(path)
    text = _read(p)
    if text.lstrip().startswith("{") or p.suffix.lower() == ".plan":
        return load_plan_text(text, str(p))
    items = load_wpl(p)
    commands = {it.command for it in items}
    if items and commands <= FENCE_COMMANDS:
        return Plan(fence=items)
    if items and commands <= RALLY_COMMANDS:
        return Plan(rally=items)
    return Plan(mission=items)


def _read(p: Path) -> str:
    try:
        size = p.stat().st_size
        if size > MAX_FILE_BYTES:
            raise PlanError(f"{p}: {size} bytes, more than a plan file's {MAX_FILE_BYTES}")
        return p.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise PlanError(f"{p}: not a text file ({exc.reason} at byte {exc.start})") from None
    except OSError as exc:
        raise PlanError(f"{p}: cannot read it: {exc.strerror or exc}") from None


def load_wpl(path: str | Path) -> list[Item]:
    """The items of a QGC WPL 110 file (tab- or space-separated: seq, current, frame, command, param1-4, x, y, z,
    autocontinue), parsed by pymavlink's ``mavwp``, which numbers the items in the file's order, as MAVProxy does."""
    p = Path(path)
    text = _read(p)
    first = text.splitlines()[0].strip() if text.strip() else ""
    if first != "QGC WPL 110":
        raise PlanError(f"{p}: not a QGC WPL 110 file (its first line is {first[:40]!r}, not 'QGC WPL 110')")
    loader = mavwp.MAVWPLoader()
    try:
        loader.load(str(p))
    except (mavwp.MAVWPError, ValueError) as exc:
        raise PlanError(f"{p}: {_line_of_error(text)}{exc}") from None
    return check_items([Item.of_message(loader.wp(i)) for i in range(loader.count())], str(p))


def _line_of_error(text: str) -> str:
    """Which line of a WPL text mavwp refused (its message does not say): the first that is not 12 numbers."""
    for n, line in enumerate(text.splitlines()[1:], start=2):
        fields = line.split()
        if not fields or line.startswith("#"):
            continue
        try:
            if len(fields) == 12 and [int(fields[k]) for k in (0, 1, 2, 3, 11)] and [float(f) for f in fields[4:11]]:
                continue
        except ValueError:
            pass
        return f"line {n}: "
    return ""


def load_plan(path: str | Path) -> Plan:
    """A QGroundControl ``.plan`` file: its mission (``plannedHomePosition`` as item 0, the simple items; a DO_JUMP's
    target given by ``doJumpId`` made a sequence number), ``geoFence`` (polygons and circles, inclusion or not; the
    breach return point) and ``rallyPoints``."""
    p = Path(path)
    return load_plan_text(_read(p), str(p))


def load_plan_text(text: str, where: str = ".plan") -> Plan:
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise PlanError(f"{where}: not JSON: {exc}") from None
    except RecursionError:
        raise PlanError(f"{where}: not JSON a plan can be: nested too deep") from None
    if not isinstance(doc, dict) or doc.get("fileType") != "Plan":
        raise PlanError(f"{where}: not a QGroundControl plan (no \"fileType\": \"Plan\")")
    return Plan(_plan_mission(doc.get("mission"), where), _plan_fence(doc.get("geoFence"), where),
                _plan_rally(doc.get("rallyPoints"), where))


def _num(v, where: str, nan_ok: bool = False) -> float:
    """A JSON number (null: NaN where allowed, as QGroundControl writes an unset param)."""
    if v is None and nan_ok:
        return math.nan
    if isinstance(v, bool) or not isinstance(v, int | float) or not (math.isfinite(v) or (nan_ok and math.isnan(v))):
        raise PlanError(f"{where}: expected a finite number, got {v!r}")
    return float(v)


def _int(v, where: str) -> int:
    if isinstance(v, bool) or not isinstance(v, int | float) or (isinstance(v, float) and not math.isfinite(v)) \
            or v != int(v) or not INT32[0] <= v <= INT32[1]:
        raise PlanError(f"{where}: expected an integer, got {v!r}")
    return int(v)


def _list(v, where: str, length: int | None = None) -> list:
    if not isinstance(v, list) or (length is not None and len(v) != length):
        raise PlanError(f"{where}: expected a list" + (f" of {length}" if length else "") + f", got {v!r}"[:200])
    if len(v) > MAX_ITEMS:
        raise PlanError(f"{where}: {len(v)} entries, more than {MAX_ITEMS}")
    return v


def _latlon(v, where: str) -> tuple[float, float]:
    pair = _list(v, where)
    if len(pair) < 2:
        raise PlanError(f"{where}: expected [latitude, longitude], got {pair!r}"[:200])
    lat, lon = _num(pair[0], where), _num(pair[1], where)
    if abs(lat) > 90 or abs(lon) > 180:
        raise PlanError(f"{where}: latitude {lat} or longitude {lon} out of range")
    return lat, lon


def _plan_mission(mission, where: str) -> list[Item]:
    if mission is None:
        return []
    w = f"{where}: mission"
    if not isinstance(mission, dict):
        raise PlanError(f"{w}: expected an object")
    home = _list(mission.get("plannedHomePosition"), f"{w}.plannedHomePosition", 3)
    lat, lon = _latlon(home[:2], f"{w}.plannedHomePosition")
    items = [Item(M.MAV_CMD_NAV_WAYPOINT, M.MAV_FRAME_GLOBAL, x=lat, y=lon,
                  z=_num(home[2], f"{w}.plannedHomePosition"))]
    jump_ids: dict[int, int] = {}
    raw = _list(mission.get("items", []), f"{w}.items")
    for i, it in enumerate(raw):
        wi = f"{w}.items[{i}]"
        if not isinstance(it, dict):
            raise PlanError(f"{wi}: expected an object")
        if it.get("type") != "SimpleItem":
            kind = it.get("complexItemType", it.get("type"))
            raise PlanError(f"{wi}: a {kind!r} item: only simple items are flown (in QGroundControl, convert "
                            f"surveys and corridors to simple waypoints first)")
        params = _list(it.get("params"), f"{wi}.params", 7)
        p = tuple(_num(v, f"{wi}.params[{k}]", nan_ok=True) for k, v in enumerate(params))
        for k in (4, 5, 6):
            if math.isnan(p[k]):
                p = p[:k] + (0.0,) + p[k + 1:]
        if "doJumpId" in it:
            jump_ids[_int(it["doJumpId"], f"{wi}.doJumpId")] = len(items)
        items.append(Item(_int(it.get("command"), f"{wi}.command"), _int(it.get("frame"), f"{wi}.frame"), p[:4],
                          p[4], p[5], p[6], bool(it.get("autoContinue", True))))
    for seq, it in enumerate(items):
        if it.command == M.MAV_CMD_DO_JUMP:
            target = jump_ids.get(int(it.params[0])) if math.isfinite(it.params[0]) else None
            if target is None:
                raise PlanError(f"{w}: item {seq} (DO_JUMP) jumps to doJumpId {it.params[0]:g}, which no item has")
            items[seq] = Item(it.command, it.frame, (float(target), *it.params[1:]), it.x, it.y, it.z,
                              it.autocontinue)
    return check_items(items, w)


def _plan_fence(fence, where: str) -> list[Item]:
    if fence is None:
        return []
    w = f"{where}: geoFence"
    if not isinstance(fence, dict):
        raise PlanError(f"{w}: expected an object")
    items: list[Item] = []
    for i, poly in enumerate(_list(fence.get("polygons", []), f"{w}.polygons")):
        wp = f"{w}.polygons[{i}]"
        if not isinstance(poly, dict):
            raise PlanError(f"{wp}: expected an object")
        vertices = [_latlon(v, f"{wp}.polygon[{k}]") for k, v in enumerate(_list(poly.get("polygon"),
                                                                                  f"{wp}.polygon"))]
        if len(vertices) < 3:
            raise PlanError(f"{wp}: a polygon needs at least 3 vertices, it has {len(vertices)}")
        cmd = (M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION if poly.get("inclusion", True)
               else M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION)
        items += [Item(cmd, M.MAV_FRAME_GLOBAL, (float(len(vertices)), 0.0, 0.0, 0.0), lat, lon) for lat, lon in
                  vertices]
    for i, c in enumerate(_list(fence.get("circles", []), f"{w}.circles")):
        wc = f"{w}.circles[{i}]"
        circle = c.get("circle") if isinstance(c, dict) else None
        if not isinstance(circle, dict):
            raise PlanError(f"{wc}: expected {{\"circle\": {{\"center\": [lat, lon], \"radius\": r}}, ...}}")
        lat, lon = _latlon(circle.get("center"), f"{wc}.circle.center")
        radius = _num(circle.get("radius"), f"{wc}.circle.radius")
        if radius <= 0:
            raise PlanError(f"{wc}: the radius must be above 0 m, got {radius:g}")
        cmd = M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION if c.get("inclusion", True) else M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
        items.append(Item(cmd, M.MAV_FRAME_GLOBAL, (radius, 0.0, 0.0, 0.0), lat, lon))
    back = fence.get("breachReturn")
    if back is not None:
        lat, lon = _latlon(back, f"{w}.breachReturn")
        alt = _num(_list(back, f"{w}.breachReturn")[2], f"{w}.breachReturn") if len(back) > 2 else 0.0
        items.append(Item(M.MAV_CMD_NAV_FENCE_RETURN_POINT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, x=lat, y=lon, z=alt))
    return check_items(items, w)


def _plan_rally(rally, where: str) -> list[Item]:
    if rally is None:
        return []
    w = f"{where}: rallyPoints"
    if not isinstance(rally, dict):
        raise PlanError(f"{w}: expected an object")
    items = []
    for i, pt in enumerate(_list(rally.get("points", []), f"{w}.points")):
        triple = _list(pt, f"{w}.points[{i}]", 3)
        lat, lon = _latlon(triple, f"{w}.points[{i}]")
        items.append(Item(M.MAV_CMD_NAV_RALLY_POINT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, x=lat, y=lon,
                          z=_num(triple[2], f"{w}.points[{i}]")))
    return check_items(items, w)


def check_items(items: Sequence[Item], where: str) -> list[Item]:
    """The items if MISSION_ITEM_INT can carry each (finite position and altitude, ranges), else ``PlanError``
    naming the item. What the vehicle accepts is its own business: it answers with a MISSION_ACK."""
    if len(items) > MAX_ITEMS:
        raise PlanError(f"{where}: {len(items)} items, more than {MAX_ITEMS}")
    for seq, it in enumerate(items):
        w = f"{where}: item {seq}"
        if not 0 <= it.command <= 65535 or not 0 <= it.frame <= 255:
            raise PlanError(f"{w}: command {it.command} or frame {it.frame} out of range")
        if not 0 <= it.current <= 255:
            raise PlanError(f"{w}: current {it.current} out of range")
        if any(abs(p) > FLOAT32_MAX for p in it.params):          # NaN (unset) passes
            raise PlanError(f"{w}: params {it.params} are not finite float32 numbers (NaN, unset, is allowed)")
        for name, v in (("x", it.x), ("y", it.y), ("z", it.z)):
            if not (math.isfinite(v) and abs(v) <= FLOAT32_MAX):
                raise PlanError(f"{w}: {name} {v} is not a finite number")
        if it.frame in GLOBAL_FRAMES and (abs(it.x) > 90 or abs(it.y) > 180):
            raise PlanError(f"{w}: latitude {it.x} or longitude {it.y} out of range")
        if not all(INT32[0] <= xy_int(it.frame, v) <= INT32[1] for v in (it.x, it.y)):
            raise PlanError(f"{w}: x {it.x} or y {it.y} does not fit MISSION_ITEM_INT")
    return list(items)


# --- the protocol ----------------------------------------------------------------------------------------------

def _type(mission_type: int | str) -> int:
    if isinstance(mission_type, str):
        if mission_type.lower() not in TYPES_BY_NAME:
            raise PlanError(f"unknown mission type {mission_type!r}; known: {', '.join(TYPES_BY_NAME)}")
        return TYPES_BY_NAME[mission_type.lower()]
    if mission_type not in TYPE_NAMES:
        raise PlanError(f"unknown mission type {mission_type!r}; known: {TYPE_NAMES}")
    return mission_type


def _error(text: str) -> TransferError:
    return TransferError(text)


def _for_us(v: Vehicle, msg, mission_type: int) -> bool:
    return (msg.get_srcSystem() == v.target_system and msg.target_system == v.conn.mav.srcSystem
            and msg.target_component in (0, v.conn.mav.srcComponent) and msg.mission_type == mission_type)


def _next(v: Vehicle, kinds: Iterable[str], mission_type: int, timeout_s: float, match: Callable | None = None):
    """The next message of ``kinds`` to this ground station about ``mission_type`` within ``timeout_s`` (wall
    clock), or None; each one seen is taken out of ``latest`` so that it answers once."""
    kinds = tuple(kinds)

    def until(vv):
        for kind in kinds:
            msg = vv.latest.get(kind)
            if msg is not None and _for_us(vv, msg, mission_type) and (match is None or match(msg)):
                del vv.latest[kind]
                return msg
        return None
    return v.pump(timeout_s, until)


def _clear_latest(v: Vehicle, *kinds: str) -> None:
    for kind in kinds:
        v.latest.pop(kind, None)


def _send(v: Vehicle, message: str, mission_type: int, *fields) -> None:
    """``message`` with ``fields``, and the mission type when the link is MAVLink 2 (an extension field: MAVLink 1
    carries MISSION plans only, ``_need_mavlink2``)."""
    getattr(v.conn.mav, message + "_send")(*fields, *((mission_type,) if v.conn.mavlink20() else ()))


def _need_mavlink2(v: Vehicle, mission_type: int) -> None:
    if mission_type != MISSION and not v.conn.mavlink20():
        raise _error(f"a {TYPE_NAMES[mission_type]} plan needs MAVLink 2 (mission_type), and this vehicle speaks "
                     f"MAVLink 1")


def upload(v: Vehicle, items: Sequence[Item], mission_type: int | str = MISSION, timeout_s: float = 30.0,
           retry_s: float = RETRY_S, tries: int = TRIES) -> int:
    """Upload ``items`` as the vehicle's ``mission_type`` plan (an empty list clears it). Returns the MISSION_ACK's
    MAV_MISSION_RESULT (0 ACCEPTED; ``RESULT_NAMES``). The count is sent again (the upload restarted) when nothing
    answers it for ``retry_s``, when no MISSION_ACK follows the last item within ``retry_s`` (it was lost), and when
    the vehicle stops asking for ``tries`` x ``retry_s``. TransferError after ``tries`` counts in a row that no item
    request answered (a restart the vehicle answers is progress: over a lossy link a lost MISSION_ACK restarts an
    upload that was whole), or when the whole upload takes more than ``timeout_s`` of wall clock."""
    t = _type(mission_type)
    items = check_items(items, f"the {TYPE_NAMES[t]} to upload")
    _need_mavlink2(v, t)
    target = (v.target_system, 1)
    kinds = ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK")
    _clear_latest(v, *kinds)
    end = time.monotonic() + timeout_s
    asked = False                      # the vehicle asked for an item since the count was last sent
    counts = silent = 0
    last = -1                          # the last item sent
    while time.monotonic() < end:
        if not asked:
            if counts >= tries:
                raise _error(f"{TYPE_NAMES[t]} upload: no MISSION_ACK, and {tries} MISSION_COUNTs in a row not "
                             "answered")
            _send(v, "mission_count", t, *target, len(items))
            counts += 1
        msg = _next(v, kinds, t, min(retry_s, max(0.0, end - time.monotonic())))
        if msg is None:
            silent += 1
            # The vehicle asks again for an item it lacks by itself. Silence after the last item is a lost
            # MISSION_ACK (a re-sent item would be answered ERROR, the upload being over): upload again.
            if not asked or last == len(items) - 1 or silent >= tries:
                asked, silent = False, 0
            continue
        silent = 0
        if msg.get_type() == "MISSION_ACK":
            return int(msg.type)
        asked, counts = True, 0
        if 0 <= msg.seq < len(items):
            _send(v, "mission_item_int", t, *items[msg.seq].fields(msg.seq, target))
            last = msg.seq
    raise _error(f"{TYPE_NAMES[t]} upload: no MISSION_ACK within {timeout_s:g} s")


def download(v: Vehicle, mission_type: int | str = MISSION, retry_s: float = RETRY_S, tries: int = TRIES) -> list[Item]:
    """The vehicle's ``mission_type`` plan (a MISSION's item 0 is its home). TransferError when a step stays
    unanswered after ``tries`` sends ``retry_s`` apart."""
    t = _type(mission_type)
    _need_mavlink2(v, t)
    target = (v.target_system, 1)
    _clear_latest(v, "MISSION_COUNT", "MISSION_ITEM_INT")
    count = None
    for _ in range(tries):
        _send(v, "mission_request_list", t, *target)
        msg = _next(v, ("MISSION_COUNT",), t, retry_s)
        if msg is not None:
            count = int(msg.count)
            break
    if count is None:
        raise _error(f"{TYPE_NAMES[t]} download: no MISSION_COUNT after {tries} requests")
    items: list[Item] = []
    for seq in range(count):
        for _ in range(tries):
            _send(v, "mission_request_int", t, *target, seq)
            msg = _next(v, ("MISSION_ITEM_INT",), t, retry_s, lambda m, s=seq: m.seq == s)
            if msg is not None:
                items.append(Item.of_message(msg))
                break
        else:
            raise _error(f"{TYPE_NAMES[t]} download: item {seq} of {count} not sent after {tries} requests")
    _send(v, "mission_ack", t, *target, M.MAV_MISSION_ACCEPTED)
    return items


def clear(v: Vehicle, mission_type: int | str = MISSION, retry_s: float = RETRY_S, tries: int = TRIES) -> int:
    """MISSION_CLEAR_ALL: the MISSION_ACK's MAV_MISSION_RESULT; TransferError after ``tries`` unanswered sends."""
    t = _type(mission_type)
    _need_mavlink2(v, t)
    _clear_latest(v, "MISSION_ACK")
    for _ in range(tries):
        _send(v, "mission_clear_all", t, v.target_system, 1)
        msg = _next(v, ("MISSION_ACK",), t, retry_s)
        if msg is not None:
            return int(msg.type)
    raise _error(f"{TYPE_NAMES[t]} clear: no MISSION_ACK after {tries} tries")
