"""Which mission item AUTO flies: ArduPilot's mission sequencing (``AP_Mission``), transport-free.

A mission is the MISSION plan (``PlanItem``s, item 0 home). One navigation command is in force at a time (it moves
the vehicle: takeoff, waypoint, loiter, land, RTL), and beside it one "do" or condition command at a time from those
between it and the next navigation command: each is started, then checked every tick until it says it is done, and
only then the next one starts (so CONDITION_DELAY holds the do commands after it, never the navigation). When the
navigation command is done the sequencer moves on to the next one, following DO_JUMPs (param1 the target item,
param2 how often to jump, -1 for ever: a block is flown 1 + param2 times); the do commands of the section just left
that had not run yet are dropped, as ArduPilot drops them. Past the last item the mission is complete.

The flier (``CommandHandler``: the AUTO mode) starts and checks each command; a command it reports done is
"reached" (MISSION_ITEM_REACHED), the do and condition commands included, as ArduCopter's ``verify_command`` reports
them. Items are the plan's tuple, so a new upload keeps the indices in force, as ArduPilot keeps them.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

from firmware_model.mission.items import DO_JUMP, NAV_TAKEOFF, PlanItem

NAV_LAST = 95                   # MAV_CMD_NAV_LAST: command ids up to this move the vehicle
MAX_JUMPS_FOLLOWED = 64         # ArduPilot: a search following more DO_JUMPs than this gives up (a loop of jumps)
MAX_DO_SKIPPED = 255            # ... and one skipping more do commands than this
RUNNING, STOPPED, COMPLETE = "running", "stopped", "complete"
NAMES = {16: "WP", 17: "LoitUnlim", 18: "LoitTurns", 19: "LoitTime", 20: "RTL", 21: "Land", 22: "Takeoff",
         82: "SplineWP", 112: "CondDelay", 115: "CondYaw", 177: "Jump", 178: "ChangeSpeed", 179: "SetHome",
         195: "SetROI", 201: "SetROI"}     # ArduPilot's names in its "Mission: N name" text


def is_nav(item: PlanItem) -> bool:
    return item.command <= NAV_LAST


class CommandHandler(Protocol):
    """What flies the commands (ArduCopter's ModeAuto callbacks)."""

    def start_command(self, item: PlanItem) -> bool:
        """Begin ``item``; False if it cannot be flown (the sequencer then moves past it)."""
        ...

    def verify_command(self, item: PlanItem) -> bool:
        """Whether ``item`` is done (checked every tick while it is in force)."""
        ...

    def mission_complete(self) -> None:
        """The last item is done."""
        ...


class MissionRunner:
    def __init__(self, notify: Callable[[int, str], None]):
        self.notify = notify
        self.items: tuple[PlanItem, ...] = ()
        self.state = STOPPED
        self.nav: PlanItem | None = None          # the navigation command in force (kept once done, as its index)
        self.nav_loaded = False                   # ... started and not yet done
        self.do: PlanItem | None = None
        self.do_loaded = False
        self.do_all_done = False                  # no do command left before the next navigation command
        self.jumps: dict[int, int] = {}           # DO_JUMP seq -> times jumped
        self.reached: list[int] = []              # items done since the last drain (MISSION_ITEM_REACHED)

    # --- the plan and where it stands ------------------------------------------------------------------------
    def load(self, items: tuple[PlanItem, ...]) -> None:
        self.items = tuple(items)

    @property
    def present(self) -> bool:
        """A mission to fly: more than home (ArduPilot's ``present``)."""
        return len(self.items) > 1

    @property
    def current_seq(self) -> int:
        """MISSION_CURRENT's seq: the navigation command in force or last flown, 0 for none."""
        return self.nav.seq if self.nav is not None else 0

    def item(self, index: int) -> PlanItem | None:
        return self.items[index] if 0 <= index < len(self.items) else None

    # --- starting and stopping -----------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to before the first item, the jump counts cleared (ArduPilot's ``reset``, e.g. on disarming)."""
        self.nav_loaded = self.do_loaded = self.do_all_done = False
        self.nav = self.do = None
        self.jumps = {}

    def start(self, handler: CommandHandler) -> None:
        """From the first item."""
        self.state = RUNNING
        self.reset()
        if not self._advance_nav(handler):
            self._complete(handler)

    def stop(self) -> None:
        if self.state == RUNNING:
            self.state = STOPPED

    def start_or_resume(self, restart: bool, handler: CommandHandler) -> None:
        """Entering AUTO: MIS_RESTART 1 starts afresh, 0 resumes where the mission stopped."""
        if restart:
            self.start(handler)
        else:
            self.resume(handler)

    def resume(self, handler: CommandHandler) -> None:
        """On from the command in force, started again; a completed mission, one never started or one whose command
        is no longer in the plan starts from the first item."""
        if self.state == COMPLETE:
            self.start(handler)
            return
        if self.state == STOPPED:
            self.state = RUNNING
            if self.nav is None:
                self.start(handler)
                return
        fresh = self.item(self.nav.seq) if self.nav is not None else None
        if fresh is None:
            self.start(handler)
            return
        self.nav = fresh
        if self.do_loaded and self.do is not None:
            self.set_current(self.do.seq, handler)
        elif self.nav_loaded:
            self.set_current(self.nav.seq, handler)

    def starts_with_takeoff(self, restart: bool) -> bool:
        """Whether the next navigation command flown from here (or from the start) is a takeoff."""
        item = self.next_nav(1 if restart or self.nav is None else self.nav.seq)
        return item is not None and item.command == NAV_TAKEOFF

    def set_current(self, index: int, handler: CommandHandler) -> bool:
        """MISSION_SET_CURRENT: fly ``index`` next (0: from the start, jump counts cleared). Running, it starts at
        once; otherwise it is where the mission resumes. False for an index not in the plan."""
        if index >= len(self.items) or len(self.items) <= 1 or index < 0:
            return False
        self.do, self.do_loaded, self.do_all_done = None, False, False
        self.nav_loaded = False
        if index == 0 or self.state == COMPLETE:
            self.jumps = {}
            index = max(index, 1)
        if self.state != RUNNING:
            while not self.nav_loaded:
                item = self.next_cmd(index, count_jumps=True)
                if item is None:
                    self.nav = None
                    return False
                if is_nav(item):
                    self.nav, self.nav_loaded = item, True
                elif not self.do_loaded:
                    self.do, self.do_loaded = item, True
                index = item.seq + 1
            self.do_all_done = not self.do_loaded
            self.state = STOPPED
            return True
        if not self._advance_nav(handler, index):
            self._complete(handler)
            return False
        return True

    def restart_current_nav(self, handler: CommandHandler) -> bool:
        """A new plan arrived while flying: the navigation command in force again from the new plan, if it is
        still in it (ArduPilot's ``restart_current_nav_cmd``)."""
        if self.state != RUNNING or self.nav is None or not 0 < self.nav.seq < len(self.items):
            return False
        return self.set_current(self.nav.seq, handler)

    # --- each tick -----------------------------------------------------------------------------------------
    def update(self, handler: CommandHandler) -> None:
        """One tick of the mission: check the navigation command (moving on when done), then the do command."""
        if self.state != RUNNING or not self.items:
            return
        if not self.nav_loaded or self.nav is None:
            if not self._advance_nav(handler):
                self._complete(handler)
                return
        elif self._verify(self.nav, handler):
            self.nav_loaded = False
            if not self._advance_nav(handler):
                self._complete(handler)
                return
        if not self.do_loaded:
            self._advance_do(handler)
        elif self.do is not None and self._verify(self.do, handler):
            self.do_loaded = False

    def _verify(self, item: PlanItem, handler: CommandHandler) -> bool:
        done = handler.verify_command(item)
        if done:
            self.reached.append(item.seq)
        return done

    def _start(self, item: PlanItem, handler: CommandHandler) -> bool:
        self.notify(6, f"Mission: {item.seq} {NAMES.get(item.command, '?')}")
        return handler.start_command(item)

    def _complete(self, handler: CommandHandler) -> None:
        self.state = COMPLETE
        handler.mission_complete()

    def _advance_nav(self, handler: CommandHandler, start: int = 0) -> bool:
        """The next navigation command started (from ``start``, else after the one in force), and the first do
        command on the way; False at the end of the mission."""
        if self.state != RUNNING or self.nav_loaded:
            return False
        self.do, self.do_loaded, self.do_all_done = None, False, False
        if start > 0:
            index = start
        else:
            index = 1 if self.nav is None else self.nav.seq + 1
        skipped = 0
        while not self.nav_loaded:
            item = self.next_cmd(index, count_jumps=True)
            if item is None:
                return False
            if is_nav(item):
                self.nav = item
                self.nav_loaded = self._start(item, handler)
            elif not self.do_loaded:
                self.do, self.do_loaded = item, True
                self._start(item, handler)
            else:
                skipped += 1
                if skipped > MAX_DO_SKIPPED:
                    return False
            index = item.seq + 1
        self.do_all_done = not self.do_loaded
        return True

    def _advance_do(self, handler: CommandHandler) -> None:
        if self.state != RUNNING or self.do_all_done:
            return
        index = 1 if self.do is None else self.do.seq + 1
        item = self.next_cmd(index, count_jumps=False) if index < len(self.items) else None
        if item is None or is_nav(item):
            self.do_all_done = True
            return
        self.do, self.do_loaded = item, True
        self._start(item, handler)

    # --- reading the plan ----------------------------------------------------------------------------------
    def next_cmd(self, start: int, count_jumps: bool) -> PlanItem | None:
        """The first command at or after ``start`` that is not a DO_JUMP, following the jumps still due; with
        ``count_jumps`` (moving the navigation on) a jump taken is counted."""
        index, followed, first_jump = start, 0, None
        while 0 < index < len(self.items):
            item = self.items[index]
            if item.command != DO_JUMP:
                return item
            followed += 1
            if followed > MAX_JUMPS_FOLLOWED:
                return None
            target, repeat = int(item.params[0]), int(item.params[1])
            if not 0 < target < len(self.items):
                return None
            if not count_jumps and first_jump == index:
                return None                    # back at the same jump without counting: it never ends
            first_jump = index if first_jump is None else first_jump
            if repeat == -1:
                index = target
            elif self.jumps.get(item.seq, 0) < repeat:
                if count_jumps:
                    self.jumps[item.seq] = self.jumps.get(item.seq, 0) + 1
                    self.notify(6, f"Mission: {item.seq} Jump {self.jumps[item.seq]}/{repeat}")
                index = target
            else:
                index += 1
        return None

    def next_nav(self, start: int) -> PlanItem | None:
        """The first navigation command at or after ``start``, jumps followed but not counted."""
        index = start
        while index < len(self.items):
            item = self.next_cmd(index, count_jumps=False)
            if item is None:
                return None
            if is_nav(item):
                return item
            index = item.seq + 1
        return None
