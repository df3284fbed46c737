"""The flight controller's battery monitor and its failsafes, as ArduCopter's AP_BattMonitor has them.

The controller knows the pack only through the sim link's BATTERY_STATUS (``hexlink.link.wire``), a few times
a second: the voltage under load, the current and the charge drawn. Without those messages (an older simulator,
or ``BATT_MONITOR`` 0) the battery is unknown, as ArduPilot reports it with no monitor, and no battery failsafe
can fire. The rules (docs/autopilot.md, "Failsafes"), checked on each report while armed:

- low: the voltage below ``BATT_LOW_VOLT`` for ``BATT_LOW_TIMER`` seconds of simulated time, or fewer than
  ``BATT_LOW_MAH`` left of ``BATT_CAPACITY``; critical: the same with ``BATT_CRT_VOLT`` and ``BATT_CRT_MAH``;
- a failsafe only rises (none -> low -> critical) and stays until the simulator restarts (ArduPilot: a reboot);
- each rise is announced ("Battery 1 is low 14.02V used 4100 mAh"); its action (``BATT_FS_LOW_ACT`` /
  ``BATT_FS_CRT_ACT``, ArduCopter's numbers) is taken unless an earlier one of higher priority is in force
  (terminate > land > RTL > none).
"""

from __future__ import annotations

from firmware_model.interface import BatteryState
from firmware_model.params import ParamStore
from hexlink.link.state import BatteryReport

NONE, LOW, CRITICAL = 0, 1, 2
LEVEL_NAMES = ("none", "low", "critical")
# BATT_FS_*_ACT -> what this autopilot does. It has no SmartRTL, missions or BRAKE mode: those actions take
# the fallback ArduCopter names with them (3 SmartRTL or RTL, 4 SmartRTL or Land, 6 DO_LAND_START or RTL,
# 7 Brake or Land).
ACTIONS = {0: "none", 1: "land", 2: "rtl", 3: "rtl", 4: "land", 5: "terminate", 6: "rtl", 7: "land"}
PRIORITY = ("terminate", "land", "rtl", "none")       # first is highest
STALE_S = 5.0                                         # no report for this long (simulated time): unhealthy
MAH_PER_AS = 1.0 / 3.6


class BatteryMonitor:
    """The last report, the charge drawn, the failsafe level and the timers of the voltage thresholds."""

    def __init__(self, params: ParamStore):
        self.params = params
        self.reset()

    def reset(self) -> None:
        """A new pack (the simulator restarted): nothing known, no failsafe."""
        self.report: BatteryReport | None = None
        self.t_s: float | None = None
        self.consumed_mah: float | None = None
        self.level = NONE
        self.action = "none"
        self._low_since: float | None = None
        self._crt_since: float | None = None

    @property
    def enabled(self) -> bool:
        return self.params.get("BATT_MONITOR") != 0

    # --- readings ------------------------------------------------------------------------------------
    def update(self, t_s: float, report: BatteryReport) -> None:
        """A report of simulation time ``t_s``. The charge drawn is the pack's own figure, or (a monitor that
        measures only the current) the current integrated over the reports' times."""
        if not self.enabled:
            return
        used = report.consumed_mah
        if used is None and report.current_a is None:
            used = self.consumed_mah                       # no current now: the figure so far stands
        elif used is None:
            used = self.consumed_mah or 0.0
            last = self.report
            if last is not None and last.current_a is not None and self.t_s is not None and t_s > self.t_s:
                used += last.current_a * (t_s - self.t_s) * MAH_PER_AS
        self.report, self.t_s, self.consumed_mah = report, t_s, used

    def remaining_mah(self) -> float | None:
        capacity = self.params.get("BATT_CAPACITY")
        if self.consumed_mah is None or capacity <= 0:
            return None
        return capacity - self.consumed_mah

    def remaining_pct(self) -> int | None:
        left = self.remaining_mah()
        if left is None:
            return self.report.remaining_pct if self.report is not None else None
        return max(0, min(100, int(round(100.0 * left / self.params.get("BATT_CAPACITY")))))

    def state(self, t_s: float) -> BatteryState | None:
        """What ground stations are told; None while the pack is unknown."""
        r = self.report
        if r is None or not self.enabled:
            return None
        fresh = self.t_s is not None and t_s - self.t_s <= STALE_S
        return BatteryState(r.voltage_v, r.current_a, self.consumed_mah, self.remaining_pct(), self.level,
                            fresh and self.level == NONE)

    # --- the failsafes -------------------------------------------------------------------------------
    def _below(self) -> tuple[bool, bool, bool, bool]:
        """(low voltage, low capacity, critical voltage, critical capacity) now, thresholds of 0 off."""
        p = self.params.get
        v = self.report.voltage_v
        left = self.remaining_mah()
        low_v, crt_v, low_mah, crt_mah = p("BATT_LOW_VOLT"), p("BATT_CRT_VOLT"), p("BATT_LOW_MAH"), p("BATT_CRT_MAH")
        return (low_v > 0 and v < low_v, left is not None and low_mah > 0 and left < low_mah,
                crt_v > 0 and v < crt_v, left is not None and crt_mah > 0 and left < crt_mah)

    def check(self, t_s: float, armed: bool) -> tuple[int, str | None] | None:
        """On a report: (the new level, the action to take or None) when the failsafe rose, else None. While
        disarmed nothing is checked and the voltage timers stop."""
        if self.report is None or not self.enabled or not armed:
            self._low_since = self._crt_since = None
            return None
        low_v, low_c, crt_v, crt_c = self._below()
        timer = self.params.get("BATT_LOW_TIMER")
        self._crt_since = (t_s if self._crt_since is None else self._crt_since) if crt_v else None
        self._low_since = (t_s if self._low_since is None else self._low_since) if low_v else None
        level = NONE
        if crt_c or (crt_v and timer > 0 and t_s - self._crt_since >= timer):
            level = CRITICAL
        elif low_c or (low_v and timer > 0 and t_s - self._low_since >= timer):
            level = LOW
        if level <= self.level:
            return None
        self.level = level
        action = ACTIONS[int(self.params.get("BATT_FS_LOW_ACT" if level == LOW else "BATT_FS_CRT_ACT"))]
        if action == "none" or PRIORITY.index(action) >= PRIORITY.index(self.action):
            return level, None
        self.action = action
        return level, action

    def prearm_failure(self) -> str | None:
        """ArduPilot's battery arming checks: no arming below a threshold now, or after a failsafe."""
        if self.report is None or not self.enabled:
            return None
        if self.level != NONE:
            return "PreArm: Battery failsafe"
        for below, what in zip(self._below(), ("low voltage", "low capacity", "critical voltage",
                                               "critical capacity")):
            if below:
                return f"PreArm: Battery 1 {what} failsafe"
        return None

    def announcement(self, level: int) -> str:
        """ArduPilot's words for a rise of the failsafe."""
        return (f"Battery 1 is {LEVEL_NAMES[level]} {self.report.voltage_v:.2f}V used "
                f"{self.consumed_mah or 0.0:.0f} mAh")
