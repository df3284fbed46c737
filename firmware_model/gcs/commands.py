"""What a ground station may ask of the vehicle, and what each parameter may be: the rules every command is
checked against before it changes anything.

Two tables (``COMMANDS`` for COMMAND_LONG/COMMAND_INT, ``MESSAGES`` for every message the vehicle acts on) serve
three purposes: the server refuses a command whose parameters break a rule (with the
rule's MAV_RESULT and a STATUSTEXT naming the parameter and the rule), ``docs/security.md`` lists the table
(``tools/readme_tables.py commands`` prints it), and a test sends every refusal in it over real MAVLink.
Rules check the values only; whether the vehicle can do it now (armed, the mode, on the ground) is the
flight software's answer (FAILED or TEMPORARILY_REJECTED, with its own STATUSTEXT).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from firmware_model.gcs.mission import MAX_TRIES, RETRY_S
from firmware_model.mission.items import MAX_ITEMS, MISSION, TYPE_NAMES
from firmware_model.modes import MODE_NAMES, STICK_MODES

M = mavlink
DENIED = M.MAV_RESULT_DENIED
FAILED = M.MAV_RESULT_FAILED
UNSUPPORTED = M.MAV_RESULT_UNSUPPORTED
FORCE_ARM = 2989
FORCE_DISARM = 21196
MAX_TAKEOFF_ALT_M = 1000.0


@dataclass(frozen=True)
class Param:
    """One parameter of a command (index 1..7, as COMMAND_LONG numbers them): finite and within [lo, hi];
    ``choices`` when only some values mean something; ``integer`` when it must be a whole number. A value that
    is not a finite number is DENIED; one outside the rule gets ``refusal``."""

    index: int
    name: str
    lo: float = -math.inf
    hi: float = math.inf
    choices: tuple[float, ...] = ()
    integer: bool = False
    refusal: int = DENIED
    choice_names: tuple[str, ...] = ()     # what each choice means, for the table

    def _choices(self) -> str:
        if self.choice_names:
            return ", ".join(f"{c:g} {n}" for c, n in zip(self.choices, self.choice_names))
        return ", ".join(f"{c:g}" for c in self.choices)

    def why_not(self, value: float) -> str | None:
        if not math.isfinite(value):
            return "not finite"
        if self.integer and value != int(value):
            return "not whole"
        if self.choices and value not in self.choices:
            return "not accepted"
        if not self.lo <= value <= self.hi:
            return f"outside {self.lo:g}..{self.hi:g}"
        return None

    def describe(self) -> str:
        if self.choices:
            rule = "one of " + self._choices()
        elif math.isinf(self.lo) and math.isinf(self.hi):
            rule = "finite"
        else:
            rule = f"{self.lo:g} .. {self.hi:g}"
        return f"p{self.index} {self.name}: {rule}" + (", whole" if self.integer and not self.choices else "")


@dataclass(frozen=True)
class Command:
    id: int
    name: str
    params: tuple[Param, ...]
    what: str
    frames: tuple[int, ...] = ()        # COMMAND_INT: the frames it accepts (none: any)

    def check(self, p: tuple[float, ...], frame: int | None) -> tuple[int, str] | None:
        """(MAV_RESULT, why) when a parameter breaks its rule; None when the values are acceptable. The why fits
        one STATUSTEXT (50 characters): the command, the parameter's index, the rule broken."""
        for rule in self.params:
            value = p[rule.index - 1]
            why = rule.why_not(value)
            if why:
                result = rule.refusal if math.isfinite(value) else DENIED
                return result, f"{self.name} p{rule.index} {why}"
        if frame is not None and self.frames and frame not in self.frames:
            return DENIED, f"{self.name} frame {frame} not accepted"
        return None


MODES = tuple(float(m) for m in MODE_NAMES)        # DO_SET_MODE's p2, SET_MODE's custom_mode: the mode registry's
REQUESTABLE = (M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, M.MAVLINK_MSG_ID_HOME_POSITION, M.MAVLINK_MSG_ID_HEARTBEAT,
               M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_GPS_RAW_INT, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
               M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_VFR_HUD,
               M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, M.MAVLINK_MSG_ID_BATTERY_STATUS, M.MAVLINK_MSG_ID_SYSTEM_TIME,
               M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, M.MAVLINK_MSG_ID_RC_CHANNELS, M.MAVLINK_MSG_ID_MISSION_CURRENT,
               M.MAVLINK_MSG_ID_FENCE_STATUS, M.MAVLINK_MSG_ID_EKF_STATUS_REPORT)
# The streams every ground station gets, and their intervals [s]; each can be changed with SET_MESSAGE_INTERVAL.
DEFAULT_STREAMS_S = {
    M.MAVLINK_MSG_ID_SYS_STATUS: 1.0, M.MAVLINK_MSG_ID_GPS_RAW_INT: 0.5, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.1,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 0.1, M.MAVLINK_MSG_ID_ATTITUDE: 0.1, M.MAVLINK_MSG_ID_VFR_HUD: 0.25,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0, M.MAVLINK_MSG_ID_HOME_POSITION: 1.0,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0, M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0, M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 0.5,
    M.MAVLINK_MSG_ID_RC_CHANNELS: 0.5, M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    M.MAVLINK_MSG_ID_FENCE_STATUS: 1.0,         # only while a fence is enabled
    M.MAVLINK_MSG_ID_EKF_STATUS_REPORT: 1.0,    # only with an estimator (--sensors raw)
}
STREAMABLE = tuple(DEFAULT_STREAMS_S)


def _and(names: tuple[str, ...]) -> str:
    return "".join(names) if len(names) < 2 else f"{', '.join(names[:-1])} and {names[-1]}"


def _message_ids(ids: tuple[int, ...]) -> dict:
    return {"choices": tuple(float(i) for i in ids), "choice_names": tuple(M.mavlink_map[i].msgname for i in ids)}


_TYPES = "0 MISSION, 1 FENCE or 2 RALLY"
_MAX_ITEMS = ", ".join(f"{n} {TYPE_NAMES[t]}" for t, n in MAX_ITEMS.items())
_RETRIES = f"{MAX_TRIES} requests {RETRY_S:g} s apart"
MAX_SEQ = MAX_ITEMS[MISSION] - 1    # the last item a mission can have; beyond its plan: FAILED when executed
RELATIVE_ALT_FRAMES = (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
HOME_FRAMES = (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT, *RELATIVE_ALT_FRAMES)
MAX_HOME_ALT_M = 10_000.0
LOCATION_COMMANDS = frozenset({M.MAV_CMD_DO_SET_HOME})   # COMMAND_INT's x, y: degE7, checked as degrees

COMMANDS: dict[int, Command] = {c.id: c for c in (
    Command(M.MAV_CMD_COMPONENT_ARM_DISARM, "ARM_DISARM",
            (Param(1, "arm", choices=(0.0, 1.0), choice_names=("disarm", "arm")),
             Param(2, "force", choices=(0.0, float(FORCE_ARM), float(FORCE_DISARM)),
                   choice_names=("checked", "force arm", "force disarm"))),
            "arm (p1 1) or disarm (p1 0); p2 2989 forces an arm past the pre-arm checks, 21196 a disarm in flight"),
    Command(M.MAV_CMD_RUN_PREARM_CHECKS, "RUN_PREARM_CHECKS", (),
            "the pre-arm checks now: their warnings (gains beyond the sampled-control limit) and failure as "
            "STATUSTEXTs; TEMPORARILY_REJECTED while armed"),
    Command(M.MAV_CMD_NAV_TAKEOFF, "NAV_TAKEOFF", (Param(7, "altitude [m]", lo=1e-3, hi=MAX_TAKEOFF_ALT_M),),
            "climb to p7 metres above home (armed, in GUIDED, on the ground); COMMAND_INT only in a "
            "relative-altitude frame", frames=RELATIVE_ALT_FRAMES),
    Command(M.MAV_CMD_NAV_LAND, "NAV_LAND", (), "mode LAND"),
    Command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH, "NAV_RETURN_TO_LAUNCH", (), "mode RTL"),
    Command(M.MAV_CMD_NAV_LOITER_UNLIM, "NAV_LOITER_UNLIM", (), "mode LOITER"),
    Command(M.MAV_CMD_DO_SET_MODE, "DO_SET_MODE",
            (Param(1, "base mode", lo=0, hi=255, integer=True),
             Param(2, "custom mode", choices=MODES, refusal=FAILED, choice_names=tuple(MODE_NAMES.values()))),
            "change mode (p1 must carry MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, else UNSUPPORTED)"),
    Command(M.MAV_CMD_SET_MESSAGE_INTERVAL, "SET_MESSAGE_INTERVAL",
            (Param(1, "message id", **_message_ids(STREAMABLE)),
             Param(2, "interval [us]", lo=-1, hi=60e6)),
            "stream a message to the sender every p2 us (0: the default interval, -1: stop; at most 100 Hz)"),
    Command(M.MAV_CMD_REQUEST_MESSAGE, "REQUEST_MESSAGE",
            (Param(1, "message id", **_message_ids(REQUESTABLE)),),
            "send that message once, after the ack"),
    Command(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, "REQUEST_AUTOPILOT_CAPABILITIES", (),
            "send AUTOPILOT_VERSION once"),
    Command(M.MAV_CMD_GET_HOME_POSITION, "GET_HOME_POSITION", (), "send HOME_POSITION once"),
    Command(M.MAV_CMD_MISSION_START, "MISSION_START",
            (Param(1, "first item", lo=0, hi=MAX_SEQ, integer=True),
             Param(2, "last item", lo=0, hi=MAX_SEQ, integer=True)),
            "fly the uploaded mission in AUTO (the flight software's rules; p1 0: from the current item)"),
    Command(M.MAV_CMD_DO_SET_MISSION_CURRENT, "DO_SET_MISSION_CURRENT",
            (Param(1, "item", lo=0, hi=MAX_SEQ, integer=True),
             Param(2, "reset", choices=(0.0,), refusal=UNSUPPORTED, choice_names=("no reset",))),
            "the mission item AUTO flies next, answered with MISSION_CURRENT; FAILED beyond the mission's last "
            "item or without a mission"),
    Command(M.MAV_CMD_DO_SET_HOME, "DO_SET_HOME",
            (Param(1, "use current", choices=(0.0, 1.0), choice_names=("the location", "here")),
             Param(5, "latitude [deg]", lo=-90.0, hi=90.0), Param(6, "longitude [deg]", lo=-180.0, hi=180.0),
             Param(7, "altitude [m]", lo=-MAX_HOME_ALT_M, hi=MAX_HOME_ALT_M)),
            "home here (p1 1, or p5 and p6 both 0) or at p5, p6 (p7 above sea level; COMMAND_INT frames 3, 6: above "
            "home): where RTL returns, the fences' centre; HOME_POSITION follows at once; FAILED more than 50 km from "
            "where the vehicle started", frames=HOME_FRAMES),
    Command(M.MAV_CMD_DO_FENCE_ENABLE, "DO_FENCE_ENABLE",
            (Param(1, "enable", choices=(0.0, 1.0, 2.0), choice_names=("off", "on", "floor off")),),
            "the geofence on (p1 1) or off (p1 0) until FENCE_ENABLE is set again; off clears its breaches; p1 2 "
            "turns only the minimum-altitude fence off, until the next enable"),
)}


# Pilot input (firmware_model.pilot): the values a stick may carry, as ArduPilot's RC input accepts them
# (RC_MIN_LIMIT_PWM .. RC_MAX_LIMIT_PWM), and MANUAL_CONTROL's axes as ArduCopter reads them.
RC_PWM_MIN, RC_PWM_MAX = 800, 2200
RC_RELEASE, RC_IGNORE = 0, 65535                 # RC_CHANNELS_OVERRIDE chan1-8: back to the radio / left as it was
MANUAL_UNUSED = 32767                            # MANUAL_CONTROL: INT16_MAX, the axis is not used
MANUAL_AXES = (("x", -1000, 1000), ("y", -1000, 1000), ("z", 0, 1000), ("r", -1000, 1000))


def rc_override_refusal(pwm: tuple[int, int, int, int]) -> str | None:
    """Why RC_CHANNELS_OVERRIDE's chan1-4 (roll, pitch, throttle, yaw) are refused, or None."""
    for i, v in enumerate(pwm, 1):
        if v not in (RC_RELEASE, RC_IGNORE) and not RC_PWM_MIN <= v <= RC_PWM_MAX:
            return f"RC override: chan{i} {v} not {RC_PWM_MIN}..{RC_PWM_MAX}"
    return None


def manual_control_refusal(x: int, y: int, z: int, r: int) -> str | None:
    """Why MANUAL_CONTROL's axes are refused, or None (z below 0 too: ArduCopter has no negative thrust)."""
    for (name, lo, hi), v in zip(MANUAL_AXES, (x, y, z, r)):
        if v != MANUAL_UNUSED and not lo <= v <= hi:
            return f"MANUAL_CONTROL: {name} {v} not {lo}..{hi}"
    return None


@dataclass(frozen=True)
class MessageRule:
    """A message the vehicle acts on: what it accepts and what a refusal returns (for the docs' table; the
    server's handlers implement it and a test sends each refusal)."""

    name: str
    accepts: str
    refusal: str
    guarded: bool = True            # with signing on, only a validly signed one is obeyed


MESSAGES: tuple[MessageRule, ...] = (
    MessageRule("COMMAND_LONG", "the commands of the table above",
                "COMMAND_ACK with the rule's result and a STATUSTEXT naming the parameter; an unknown command: "
                "UNSUPPORTED"),
    MessageRule("COMMAND_INT", "the same commands; x, y as p5, p6 (DO_SET_HOME: degE7, as degrees) and z as p7; "
                "NAV_TAKEOFF only in frame 3 or 6",
                "as COMMAND_LONG; a frame the command does not take: DENIED"),
    MessageRule("SET_MODE", f"base_mode with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED; custom_mode one of "
                f"{', '.join(f'{n} {m}' for m, n in MODE_NAMES.items())}",
                "COMMAND_ACK (command 11): UNSUPPORTED without the custom-mode flag, FAILED for an unknown mode; "
                "a STATUSTEXT either way"),
    MessageRule("SET_POSITION_TARGET_LOCAL_NED", "frame 1 (LOCAL_NED) or 7 (LOCAL_OFFSET_NED); position fields "
                "(type_mask bits 0-2 clear); north and east within 100 km of home, 0 to 1000 m up; in GUIDED, "
                "armed, flying", "no acknowledgement exists: a STATUSTEXT saying why; the target is unchanged"),
    MessageRule("SET_POSITION_TARGET_GLOBAL_INT", "frame 0 or 5 (altitude above mean sea level), 3 or 6 (above "
                "home); latitude -90..90, longitude -180..180 deg; the same distance, height and mode limits",
                "a STATUSTEXT saying why; the target is unchanged"),
    MessageRule("PARAM_SET", "a parameter of the vehicle's list (docs/autopilot.md), a finite value within its "
                "range (whole-number parameters are rounded); read-only ones keep their value",
                "PARAM_VALUE with the value kept and a STATUSTEXT saying why; an unknown name: a STATUSTEXT only"),
    MessageRule("PARAM_REQUEST_LIST", "every parameter as PARAM_VALUE", "-", guarded=False),
    MessageRule("PARAM_REQUEST_READ", "one parameter by index or name",
                "an index or name the vehicle does not have: no answer", guarded=False),
    MessageRule("REQUEST_DATA_STREAM", "a stream group at a rate (capped at 50 Hz; 0 stops it)", "-",
                guarded=False),
    MessageRule("MISSION_REQUEST_LIST", f"MISSION_COUNT of the plan of mission_type {_TYPES} (MISSION: home is "
                "item 0, always there)", "another type: MISSION_ACK UNSUPPORTED; that type being uploaded: DENIED",
                guarded=False),
    MessageRule("MISSION_REQUEST_INT", "MISSION_ITEM_INT of item seq", "seq beyond the plan: MISSION_COUNT, then "
                "MISSION_ACK INVALID_SEQUENCE; another type UNSUPPORTED; during its upload DENIED", guarded=False),
    MessageRule("MISSION_REQUEST", "MISSION_ITEM of item seq (the old protocol: latitude, longitude in degrees)",
                "as MISSION_REQUEST_INT, without the MISSION_COUNT", guarded=False),
    MessageRule("MISSION_ACK", "ends the sender's download; OPERATION_CANCELLED from the uploader cancels its upload "
                "(the old plan stays)", "any other: dropped and counted", guarded=False),
    MessageRule("MISSION_COUNT", f"an upload of count items (at most {_MAX_ITEMS}); the vehicle asks for each "
                "with MISSION_REQUEST_INT, then MISSION_ACK ACCEPTED; the uploader's own second one restarts",
                "too many: NO_SPACE; another type: UNSUPPORTED; another station's upload of that type in "
                "progress: DENIED"),
    MessageRule("MISSION_WRITE_PARTIAL_LIST", "items start_index..end_index of the plan replaced (end one past "
                "the last appends), asked for as in an upload", "a range outside the plan: MISSION_ACK ERROR and a "
                "STATUSTEXT; beyond the limit NO_SPACE"),
    MessageRule("MISSION_ITEM_INT", "the item asked for; the upload's last one checks the whole plan and makes it "
                "the one in use (stored with --mission-file); a MISSION item with current 2 is a GUIDED goto "
                "(NAV_WAYPOINT), with current 3 an altitude change of the GUIDED target, each answered with "
                "MISSION_ACK and never stored",
                "current 2 or 3: a bad item its MAV_MISSION_RESULT, not in GUIDED flight or another command ERROR, "
                "with a STATUSTEXT; no upload of its type: ERROR; a bad item ends the upload with its "
                "MAV_MISSION_RESULT and a "
                "STATUSTEXT; a duplicate or another station's: dropped; one ahead: asked for the right one; no answer "
                f"for {_RETRIES}: OPERATION_CANCELLED; the old plan stays in every case"),
    MessageRule("MISSION_ITEM", "as MISSION_ITEM_INT, latitude and longitude in degrees; the vehicle then asks "
                "with MISSION_REQUEST", "as MISSION_ITEM_INT; a latitude or longitude out of range: INVALID_PARAM5/6"),
    MessageRule("MISSION_CLEAR_ALL", "MISSION_ACK ACCEPTED: the plan of that type emptied (255: all types; MISSION "
                "keeps home)", "that type being uploaded: ERROR; another type: UNSUPPORTED"),
    MessageRule("MISSION_SET_CURRENT", "the mission item AUTO flies next, answered with MISSION_CURRENT",
                "no such item: a STATUSTEXT, no MISSION_CURRENT (ArduPilot answers nothing)"),
    MessageRule("FILE_TRANSFER_PROTOCOL", "TerminateSession and ResetSessions are acked",
                "any other opcode: NAK FileNotFound, so clients use the parameter protocol"),
    MessageRule("TIMESYNC", "a request (tc1 0) is answered with the vehicle's clock", "-", guarded=False),
    MessageRule("RC_CHANNELS_OVERRIDE", f"target system this vehicle or 0; chan1-4 = roll, pitch, throttle, yaw "
                f"(ArduCopter's channel order) {RC_PWM_MIN}..{RC_PWM_MAX} us, {RC_RELEASE} = released (centred: there "
                f"is no radio), {RC_IGNORE} = left as it was; chan5-18 unused; the sticks fly {_and(STICK_MODES)} "
                "(docs/autopilot.md); RC_OVERRIDE_TIME 0 ignores it",
                "a channel outside those values: the message is dropped and counted, with a STATUSTEXT to the "
                "sender at most once a second"),
    MessageRule("MANUAL_CONTROL", "target this vehicle's system id; x pitch, y roll, r yaw -1000..1000, z throttle "
                "0..1000 (as ArduCopter reads it: 500 is mid stick), 32767 = axis not used (released); the same "
                "sticks as RC_CHANNELS_OVERRIDE",
                "an axis outside its range: dropped and counted, a STATUSTEXT to the sender at most once a second; "
                "another target: not for us"),
    MessageRule("HEARTBEAT", "from a ground station (type GCS): feeds the GCS failsafe (FS_GCS_*); with signing "
                "on, only a signed one counts", "-", guarded=False),
    MessageRule("SETUP_SIGNING", "a key equal to the vehicle's is confirmed with a STATUSTEXT",
                "any other key: a STATUSTEXT; the key is set at start-up and never over MAVLink", guarded=False),
)
