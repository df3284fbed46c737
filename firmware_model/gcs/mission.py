"""MAVLink's mission microservice as ArduCopter implements it, for MISSION, FENCE and RALLY (docs/autopilot.md).

Each type has one plan in use, kept as its items arrived (``RawItem``: a download gives them back unchanged, but
MISSION's item 0, which is always the current home) and handed to the flight software whole (``set_plan``) once an
upload is complete and every item and the whole plan passed the checks (``items.check_item``,
``checks.check_plan``); until then the old plan stays in use, and so it does after any refusal or timeout.

Upload (MISSION_COUNT or MISSION_WRITE_PARTIAL_LIST): the vehicle asks for each item in turn with
MISSION_REQUEST_INT (MISSION_REQUEST once the uploader sent a MISSION_ITEM, the old protocol), asks again every
``RETRY_S`` and cancels after ``MAX_TRIES`` requests of one item without an answer; an item behind the one wanted
(a duplicate) is ignored, one ahead of it is answered with the request again, never applied. One upload per type
at a time: another ground station's MISSION_COUNT meanwhile is DENIED (ArduPilot), the uploader's own restarts
it. Downloads are stateless, as ArduPilot's (any request is answered, and a MISSION_ACK ends a listing).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from firmware_model.gcs.plan_items import (
    home_item,
    item_message,
    plan_item,
    plan_items,
    raw_from_float,
    raw_from_int,
)
from firmware_model.gcs.telemetry import moved_home
from firmware_model.interface import FlightSoftware, Result
from firmware_model.mission.checks import check_plan
from firmware_model.mission.items import (
    ACCEPTED,
    DENIED,
    ERROR,
    INVALID_SEQUENCE,
    MAX_ITEMS,
    MISSION,
    NO_SPACE,
    OPERATION_CANCELLED,
    TYPE_NAMES,
    UNSUPPORTED,
    RawItem,
    check_item,
)
from firmware_model.mission.store import PlanFileError, Plans, load_plans, save_plans
from hexlink.link.airframe import Home

M = mavlink
RETRY_S = 1.0             # an item not received this long after its request is asked for again (ArduPilot: 1 s)
MAX_TRIES = 8             # requests of one item before the upload is cancelled: 8 s, ArduPilot's upload timeout
LISTING_IDLE_S = 10.0     # a download nobody acknowledged is forgotten after this long
TYPE_ALL = M.MAV_MISSION_TYPE_ALL
INFO, WARNING = M.MAV_SEVERITY_INFO, M.MAV_SEVERITY_WARNING
UPLOAD_NAMES = {t: name.capitalize() for t, name in TYPE_NAMES.items()}
COUNTS = ("mission_uploads", "mission_downloads", "mission_refused", "mission_dropped", "mission_timeouts",
          "mission_retries", "mission_unlisted", "mission_guided")
GUIDED_GOTO, CHANGE_ALT = 2, 3    # MISSION_ITEM's current: ArduPilot's GUIDED goto and altitude change

Send = Callable[[object, object, object], None]                 # (link, peer, message)
Say = Callable[[object, object, int, str], None]                # (link, peer, severity, text)


@dataclass
class Upload:
    """One upload in progress: who sends it (link, peer, system and component) and what has arrived."""
    link: object
    peer: object
    source: tuple[int, int]
    mission_type: int
    first: int                        # the items first..last are being replaced (all of them for MISSION_COUNT)
    last: int
    base: tuple[RawItem, ...]         # the plan they go into (empty for MISSION_COUNT)
    requested_at: float
    items: list[RawItem] = field(default_factory=list)
    legacy: bool = False              # the uploader sends MISSION_ITEM: ask with MISSION_REQUEST
    tries: int = 1

    @property
    def wanted(self) -> int:
        return self.first + len(self.items)

    def owned_by(self, peer, msg) -> bool:
        return peer is self.peer and (msg.get_srcSystem(), msg.get_srcComponent()) == self.source


class MissionService:
    """The plans and their transfers, on behalf of the GCS server: it answers through ``send`` and ``say`` (a
    STATUSTEXT to one ground station) and counts in ``counts`` (the server's)."""

    def __init__(self, flight: FlightSoftware, home: Home, send: Send, say: Say, counts: dict[str, int],
                 path=None, clock: Callable[[], float] = time.monotonic, flush: Callable[[], None] = lambda: None):
        """``flush``: send the flight software's STATUSTEXTs now (the reason before the MISSION_ACK)."""
        self.flight = flight
        self.home = home
        self.send = send
        self.say = say
        self.counts = counts
        counts.update({k: 0 for k in COUNTS})
        self.path = path
        self.clock = clock
        self.flush = flush
        self.plans: Plans = {t: () for t in TYPE_NAMES}
        self.uploads: dict[int, Upload] = {}
        self.listings: dict[tuple[int, int], float] = {}       # (id of the peer, type) -> when last asked
        self.warnings: list[str] = []
        if path is not None:
            try:
                self.plans.update(load_plans(path))
            except PlanFileError as exc:
                self.warnings.append(f"stored plans refused, none loaded: {exc}; the file is replaced at the "
                                     "next upload or clear")
            for mission_type, items in self.plans.items():
                if items:
                    flight.set_plan(mission_type, plan_items(home, items))

    # --- what the vehicle holds ----------------------------------------------------------------------
    def count(self, mission_type: int) -> int:
        """Items a download lists: MISSION always has its home item 0."""
        n = len(self.plans[mission_type])
        return max(1, n) if mission_type == MISSION else n

    def item(self, mission_type: int, seq: int) -> RawItem:
        if mission_type == MISSION and seq == 0:
            return home_item(moved_home(self.home, self.flight.status().home))    # where home is now
        return self.plans[mission_type][seq]

    def mission_total(self) -> int:
        """MISSION_CURRENT's total: the mission's items without home (ArduPilot and the message's definition)."""
        return self.count(MISSION) - 1

    # --- helpers -------------------------------------------------------------------------------------
    def _ack(self, link, peer, msg, result: int, mission_type: int) -> None:
        if result != ACCEPTED:
            self.counts["mission_refused"] += 1
        self.send(link, peer, M.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(), result,
                                                            mission_type))

    def _known_type(self, link, peer, msg) -> bool:
        """A mission type this vehicle has; any other is answered UNSUPPORTED, as ArduPilot does."""
        if msg.mission_type in TYPE_NAMES:
            return True
        self._ack(link, peer, msg, UNSUPPORTED, msg.mission_type)
        return False

    def _request(self, up: Upload) -> None:
        cls = M.MAVLink_mission_request_message if up.legacy else M.MAVLink_mission_request_int_message
        self.send(up.link, up.peer, cls(up.source[0], up.source[1], up.wanted, up.mission_type))
        up.requested_at = self.clock()

    def _end_upload(self, up: Upload, result: int, why: str | None = None) -> None:
        if why is not None:
            self.say(up.link, up.peer, WARNING, f"{UPLOAD_NAMES[up.mission_type]}: {why}")
        if result != ACCEPTED:
            self.counts["mission_refused"] += 1
        self.send(up.link, up.peer, M.MAVLink_mission_ack_message(up.source[0], up.source[1], result,
                                                                  up.mission_type))
        self.uploads.pop(up.mission_type, None)

    def _store(self, changed: dict[int, tuple[RawItem, ...]]) -> str | None:
        """Make ``changed`` the plans in use, stored first (so a plan the file cannot keep is not used): None, or
        why the file could not be written."""
        plans = {**self.plans, **changed}
        if self.path is not None:
            try:
                save_plans(self.path, plans)
            except OSError as exc:
                return f"plans not stored ({exc.strerror or exc})"
        self.plans = plans
        for mission_type, items in changed.items():
            self.flight.set_plan(mission_type, plan_items(self.home, items))
        return None

    # --- upload --------------------------------------------------------------------------------------
    def _may_start(self, link, peer, msg) -> bool:
        """Another ground station's upload of this type in progress: DENIED (ArduPilot); the uploader's own is
        dropped, to start again."""
        up = self.uploads.get(msg.mission_type)
        if up is not None and not up.owned_by(peer, msg):
            self._ack(link, peer, msg, DENIED, msg.mission_type)
            return False
        self.uploads.pop(msg.mission_type, None)
        return True

    def on_count(self, link, peer, msg) -> None:
        """MISSION_COUNT: a new plan of ``count`` items."""
        if not self._known_type(link, peer, msg) or not self._may_start(link, peer, msg):
            return
        mission_type = msg.mission_type
        if msg.count > MAX_ITEMS[mission_type]:
            self.say(link, peer, WARNING, f"{UPLOAD_NAMES[mission_type]}: {msg.count} items, at most "
                                          f"{MAX_ITEMS[mission_type]} fit")
            self._ack(link, peer, msg, NO_SPACE, mission_type)
            return
        up = Upload(link, peer, (msg.get_srcSystem(), msg.get_srcComponent()), mission_type, 0, msg.count - 1,
                    (), self.clock())
        if msg.count == 0:
            self._complete(up)
        else:
            self.uploads[mission_type] = up
            self._request(up)

    def on_write_partial(self, link, peer, msg) -> None:
        """MISSION_WRITE_PARTIAL_LIST: items start..end replaced (end may be one past the last: appended)."""
        if not self._known_type(link, peer, msg) or not self._may_start(link, peer, msg):
            return
        mission_type = msg.mission_type
        base = self.plans[mission_type]
        if mission_type == MISSION and not base:
            base = (home_item(self.home),)
        start, end = msg.start_index, msg.end_index
        if not 0 <= start <= end <= len(base):
            self.say(link, peer, WARNING, f"{UPLOAD_NAMES[mission_type]}: partial update {start}..{end} rejected "
                                          f"({len(base)} items)")
            self._ack(link, peer, msg, ERROR, mission_type)
            return
        if end >= MAX_ITEMS[mission_type]:
            self._ack(link, peer, msg, NO_SPACE, mission_type)
            return
        up = Upload(link, peer, (msg.get_srcSystem(), msg.get_srcComponent()), mission_type, start, end, base,
                    self.clock())
        self.uploads[mission_type] = up
        self._request(up)

    def on_item(self, link, peer, msg) -> None:
        """MISSION_ITEM_INT or MISSION_ITEM of an upload, or (a MISSION item with current 2 or 3) a GUIDED request."""
        if not self._known_type(link, peer, msg):
            return
        if msg.mission_type == MISSION and msg.current in (GUIDED_GOTO, CHANGE_ALT):
            self._guided_request(link, peer, msg)
            return
        up = self.uploads.get(msg.mission_type)
        if up is None:                                   # nothing being uploaded: ArduPilot's ERROR
            self._ack(link, peer, msg, ERROR, msg.mission_type)
            return
        if not up.owned_by(peer, msg):
            self.counts["mission_dropped"] += 1          # another station's: ignored, as ArduPilot does
            return
        up.legacy = msg.get_type() == "MISSION_ITEM"
        if msg.seq != up.wanted:
            self.counts["mission_dropped"] += 1
            if msg.seq > up.wanted:                     # ahead of the one wanted: ask for that one again now
                self._request(up)
            return
        item = raw_from_int(msg, up.mission_type) if not up.legacy else raw_from_float(msg, up.mission_type)
        refusal = item if not isinstance(item, RawItem) else check_item(item)
        if refusal is not None:
            self._end_upload(up, refusal[0], refusal[1])
            return
        up.items.append(item)
        up.tries = 1
        if up.wanted > up.last:
            self._complete(up)
        else:
            self._request(up)

    def _guided_request(self, link, peer, msg) -> None:
        """ArduCopter's MISSION_ITEM with current 2 (a GUIDED goto: ``guided_item``) or 3 (change the altitude:
        ``change_alt``), never part of a plan: a bad item is answered with its MAV_MISSION_RESULT, a request the
        flight software refuses with ERROR (and its STATUSTEXT), else ACCEPTED."""
        self.counts["mission_guided"] += 1
        item = raw_from_int(msg, MISSION) if msg.get_type() == "MISSION_ITEM_INT" else raw_from_float(msg, MISSION)
        refusal = item if not isinstance(item, RawItem) else check_item(item, home_seq0=False)
        if refusal is not None:
            self.say(link, peer, WARNING, f"Guided: {refusal[1]}")
            self._ack(link, peer, msg, refusal[0], MISSION)
            return
        target = plan_item(self.home, item)
        if msg.current == GUIDED_GOTO:
            result = self.flight.guided_item(target)
        else:
            result = self.flight.change_alt(target.z)
        self.flush()
        self._ack(link, peer, msg, ACCEPTED if result.result == "accepted" else ERROR, MISSION)

    def _complete(self, up: Upload) -> None:
        plan = up.base[:up.first] + tuple(up.items) + up.base[up.last + 1:]
        refusal = check_plan(up.mission_type, plan)
        if refusal is not None:
            self._end_upload(up, refusal[0], refusal[1])
            return
        why = self._store({up.mission_type: plan})
        if why is not None:
            self._end_upload(up, ERROR, why)
            return
        self.counts["mission_uploads"] += 1
        if up.mission_type == MISSION:
            self.say(up.link, up.peer, INFO, "Flight plan received")
        self._end_upload(up, ACCEPTED)

    def update(self) -> None:
        """Often: ask again for items not received in ``RETRY_S``; cancel an upload after ``MAX_TRIES``
        requests of one item; forget downloads left unacknowledged."""
        now = self.clock()
        for up in list(self.uploads.values()):
            if now - up.requested_at < RETRY_S:
                continue
            if up.tries >= MAX_TRIES:
                self.counts["mission_timeouts"] += 1
                self._end_upload(up, OPERATION_CANCELLED, "upload timeout")
                continue
            up.tries += 1
            self.counts["mission_retries"] += 1
            self._request(up)
        for key, t in list(self.listings.items()):
            if now - t > LISTING_IDLE_S:
                del self.listings[key]

    # --- download ------------------------------------------------------------------------------------
    def _uploading(self, link, peer, msg) -> bool:
        """A download while this type is being uploaded: DENIED until it ends, as ArduPilot does."""
        if msg.mission_type in self.uploads:
            self._ack(link, peer, msg, DENIED, msg.mission_type)
            return True
        return False

    def on_request_list(self, link, peer, msg) -> None:
        if not self._known_type(link, peer, msg) or self._uploading(link, peer, msg):
            return
        self.listings[(id(peer), msg.mission_type)] = self.clock()
        self.send(link, peer, M.MAVLink_mission_count_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                                              self.count(msg.mission_type), msg.mission_type))

    def on_request(self, link, peer, msg) -> None:
        """MISSION_REQUEST_INT (answered with MISSION_ITEM_INT) or MISSION_REQUEST (MISSION_ITEM)."""
        if not self._known_type(link, peer, msg) or self._uploading(link, peer, msg):
            return
        mission_type, as_int = msg.mission_type, msg.get_type() == "MISSION_REQUEST_INT"
        key = (id(peer), mission_type)
        if key in self.listings:
            self.listings[key] = self.clock()
        else:
            self.counts["mission_unlisted"] += 1         # answered all the same: ArduPilot's downloads are stateless
        if msg.seq >= self.count(mission_type):
            if as_int:                                   # ArduPilot tells the size again, then refuses
                self.send(link, peer, M.MAVLink_mission_count_message(
                    msg.get_srcSystem(), msg.get_srcComponent(), self.count(mission_type), mission_type))
            self._ack(link, peer, msg, INVALID_SEQUENCE, mission_type)
            return
        target = (msg.get_srcSystem(), msg.get_srcComponent())
        self.send(link, peer, item_message(self.item(mission_type, msg.seq), target, as_int))

    def on_ack(self, link, peer, msg) -> None:
        """The client's MISSION_ACK: the end of its download; OPERATION_CANCELLED from an uploader cancels its
        upload (the old plan stays). Any other is dropped."""
        key = (id(peer), msg.mission_type)
        up = self.uploads.get(msg.mission_type)
        if key in self.listings:
            del self.listings[key]
            self.counts["mission_downloads"] += 1
        elif up is not None and up.owned_by(peer, msg) and msg.type == OPERATION_CANCELLED:
            self.uploads.pop(msg.mission_type)
            self.counts["mission_refused"] += 1
        else:
            self.counts["mission_dropped"] += 1

    # --- clear, current --------------------------------------------------------------------------------
    def on_clear(self, link, peer, msg) -> None:
        """MISSION_CLEAR_ALL of one type or of all (MAV_MISSION_TYPE_ALL); ERROR while that type is being
        uploaded (ArduPilot). MISSION keeps its home item."""
        kinds = tuple(TYPE_NAMES) if msg.mission_type == TYPE_ALL else (msg.mission_type,)
        if msg.mission_type != TYPE_ALL and not self._known_type(link, peer, msg):
            return
        if any(k in self.uploads for k in kinds):
            self._ack(link, peer, msg, ERROR, msg.mission_type)
            return
        why = self._store({k: () for k in kinds})
        if why is not None:
            self.say(link, peer, WARNING, f"Mission clear: {why}")
        self._ack(link, peer, msg, ACCEPTED if why is None else ERROR, msg.mission_type)

    def set_current(self, seq: int) -> Result:
        """MISSION_SET_CURRENT / DO_SET_MISSION_CURRENT: refused without a mission, for home (item 0) or beyond
        the last item, else the flight software's answer."""
        total = self.mission_total()
        if not 1 <= seq <= total:
            text = f"Mission: no item {seq} (items 1..{total})" if total else "Mission: no mission"
            self.flight.notify(WARNING, text)
            return Result("failed", text)
        return self.flight.set_mission_current(seq)
