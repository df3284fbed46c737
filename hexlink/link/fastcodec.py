"""A precompiled MAVLink 2 codec for the sim link's few fixed messages, built at import time from pymavlink's
own message definitions (ids, field formats and wire order, arrays, CRC_EXTRA), so no part of the dialect is
written by hand here.

pymavlink's generic codec costs tens of microseconds per message in Python (a message object, a header
object, a byte-at-a-time parser state machine); a sensor frame and its answer pass four messages per tick
each way. This codec does the same work with one ``struct`` call per payload and one CRC call per frame:

- ``Layout.pack(seq, system, component, *fields)``: the frame pymavlink's ``msg.pack`` produces, byte for
  byte (unsigned MAVLink 2, the payload's trailing zero bytes truncated, at least one kept);
- ``parse(data)``: the messages of one datagram, when the whole datagram is unsigned MAVLink 2 frames of
  these messages with valid lengths and CRCs; anything else (another message, MAVLink 1, a signature, a
  bad CRC, a cut frame, junk) returns None, and the caller hands the datagram to pymavlink's parser, which
  counts what it rejects. The messages answer the parts of pymavlink's message interface the link uses
  (``get_type``, ``get_srcSystem``, ``get_srcComponent``, ``get_seq``, ``get_msgbuf``, the fields).

``tests/link/test_fastcodec.py`` proves both directions equal to pymavlink's on random frames.
"""

from __future__ import annotations

import struct

from pymavlink.dialects.v20 import ardupilotmega as mavlink

MAGIC_V2 = 0xFD
HEADER = struct.Struct("<BBBBBBBHB")
HEADER_LEN = HEADER.size           # 10
CRC_LEN = 2


def _table_crc():
    """CRC-16/MCRF4XX (MAVLink's X.25 checksum) in plain Python, for when pymavlink has no compiled one."""
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0x8408 if crc & 1 else crc >> 1
        table.append(crc)

    def crc16(data, crc: int = 0xFFFF) -> int:
        for b in data:
            crc = (crc >> 8) ^ table[(crc ^ b) & 0xFF]
        return crc

    return crc16


crc16 = mavlink.mcrf4xx if getattr(mavlink, "mcrf4xx", None) is not None else _table_crc()


class FastMessage:
    """A received sim-link message: its fields as attributes and the slice of pymavlink's message interface
    the link uses."""

    __slots__ = ("_msgbuf", "_src_system", "_src_component", "_seq")
    msgname = ""

    def get_type(self) -> str:
        return self.msgname

    def get_srcSystem(self) -> int:
        return self._src_system

    def get_srcComponent(self) -> int:
        return self._src_component

    def get_seq(self) -> int:
        return self._seq

    def get_msgbuf(self) -> bytes:
        return self._msgbuf

    def to_dict(self) -> dict:
        return {"mavpackettype": self.msgname, **{f: getattr(self, f) for f in self.fieldnames}}

    def __repr__(self) -> str:
        return f"{self.msgname} {{{', '.join(f'{f} : {getattr(self, f)}' for f in self.fieldnames)}}}"


class Layout:
    """One message's wire form, compiled from its pymavlink class."""

    def __init__(self, cls):
        self.fieldnames = tuple(cls.fieldnames)
        # element count of each field, in constructor order (pymavlink keeps them in wire order)
        self.counts = tuple(cls.lengths[cls.orders[i]] for i in range(len(self.fieldnames)))
        if any(n > 1 and kind == "char" for n, kind in zip(self.counts, cls.fieldtypes)):
            raise ValueError(f"{cls.msgname}: strings are not compiled")
        self.cls = cls
        self.id = cls.id
        self.name = cls.msgname
        self.payload = cls.unpacker                               # struct of the fields in wire order
        self.size = cls.unpacker.size
        self._crc_extra = bytes((cls.crc_extra,))
        self._id_low, self._id_high = cls.id & 0xFFFF, cls.id >> 16
        # field i of the constructor is at wire position cls.orders[i]: the names in wire order
        self.wire_names = tuple(sorted(self.fieldnames, key=lambda name: cls.orders[self.fieldnames.index(name)]))
        self.message = type(f"Fast_{cls.msgname}", (FastMessage,),
                            {"__slots__": self.fieldnames, "msgname": cls.msgname, "fieldnames": self.fieldnames})
        self._zeros = bytes(self.size)
        self._make, self.pack = _generated(self)


def _generated(layout: Layout):
    """The decoder and the packer of one message, as functions generated from its field list (as
    ``collections.namedtuple`` generates its methods): with the fields as plain arguments and one tuple
    assignment, they skip the per-field work a generic codec does.

    ``pack(seq, system, component, *fields)`` takes the fields in pymavlink's constructor order and returns
    the frame; ``make(payload, frame, system, component, seq)`` builds the message from a full-size payload.
    An array field is a sequence of its length in ``pack`` and a list in the message, as pymavlink has them."""
    count = dict(zip(layout.fieldnames, layout.counts))
    args = ", ".join(layout.fieldnames)
    wire = ", ".join(f"*{name}" if count[name] > 1 else name for name in layout.wire_names)
    if any(n > 1 for n in layout.counts):
        fields, at = [], 0
        for name in layout.wire_names:
            n = count[name]
            fields.append(f"m.{name} = list(v[{at}:{at + n}])" if n > 1 else f"m.{name} = v[{at}]")
            at += n
        unpack_line = "v = unpack(payload)\n    " + "\n    ".join(fields)
    else:
        unpack_line = ", ".join(f"m.{name}" for name in layout.wire_names) + ", = unpack(payload)"
    source = (f"def make(payload, frame, system, component, seq):\n"
              f"    m = new(cls)\n"
              f"    {unpack_line}\n"
              f"    m._msgbuf, m._src_system, m._src_component, m._seq = frame, system, component, seq\n"
              f"    return m\n"
              f"def pack(seq, system, component, {args}):\n"
              f"    payload = pack_payload({wire}).rstrip(ZERO) or ZERO\n"
              f"    frame = pack_header({MAGIC_V2}, len(payload), 0, 0, seq, system, component, {layout._id_low}, "
              f"{layout._id_high}) + payload\n"
              f"    return frame + pack_crc(crc16(CRC_EXTRA, crc16(frame[1:])))\n")
    scope = {"new": object.__new__, "cls": layout.message, "unpack": layout.payload.unpack,
             "pack_payload": layout.payload.pack, "pack_header": HEADER.pack, "pack_crc": struct.Struct("<H").pack,
             "crc16": crc16, "CRC_EXTRA": layout._crc_extra, "ZERO": b"\0"}
    exec(source, scope)
    return scope["make"], scope["pack"]


SIM_LINK_MESSAGES = (mavlink.MAVLink_system_time_message, mavlink.MAVLink_attitude_message,
                     mavlink.MAVLink_local_position_ned_message, mavlink.MAVLink_servo_output_raw_message,
                     mavlink.MAVLink_battery_status_message)
# the raw-sensor link's (hexlink.link.raw_sensors)
RAW_SENSOR_MESSAGES = (mavlink.MAVLink_hil_sensor_message, mavlink.MAVLink_hil_gps_message,
                       mavlink.MAVLink_hil_state_quaternion_message)
LAYOUTS: dict[int, Layout] = {cls.id: Layout(cls) for cls in SIM_LINK_MESSAGES + RAW_SENSOR_MESSAGES}
SYSTEM_TIME, ATTITUDE, LOCAL_POSITION_NED, SERVO_OUTPUT_RAW, BATTERY_STATUS = (LAYOUTS[c.id] for c in SIM_LINK_MESSAGES)


def parse(data: bytes) -> list[FastMessage] | None:
    """The messages of one datagram if it is nothing but valid, unsigned MAVLink 2 frames of ``LAYOUTS``; else
    None (pymavlink's parser is the one to judge it)."""
    out = []
    i, n = 0, len(data)
    layouts = LAYOUTS
    unpack_header = HEADER.unpack_from
    while i < n:
        if n - i < HEADER_LEN + CRC_LEN:
            return None
        magic, plen, incompat, _compat, seq, system, component, id_low, id_high = unpack_header(data, i)
        layout = layouts.get(id_low | id_high << 16)
        end = i + HEADER_LEN + plen + CRC_LEN
        if magic != MAGIC_V2 or incompat or layout is None or end > n:                # incompat flags: signed
            return None
        body_end = end - CRC_LEN
        if crc16(layout._crc_extra, crc16(data[i + 1:body_end])) != data[body_end] | data[body_end + 1] << 8:
            return None
        payload = data[i + HEADER_LEN:body_end]
        if plen != layout.size:        # MAVLink 2 truncates trailing zeros; a longer one has extensions we lack
            payload = (payload + layout._zeros)[:layout.size]
        out.append(layout._make(payload, data[i:end], system, component, seq))
        i = end
    return out
