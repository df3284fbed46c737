"""The sim link's codec per exchange: pymavlink's generic pack and parse next to the precompiled codec
(``hexlink.link.fastcodec``), on the same messages in the same run.

One exchange is what a lockstep tick puts on the link: the sensor frame (SYSTEM_TIME, ATTITUDE,
LOCAL_POSITION_NED) packed by the simulator and parsed by the controller, and the SERVO_OUTPUT_RAW answer
packed by the controller and parsed by the simulator. Each side is timed the way its code does it:
pymavlink builds a message object and packs it (``MAVLink_x_message(...).pack(mav)``) and parses with
``parse_buffer``; the precompiled codec packs from the field values and parses the datagram at once.
"""

from __future__ import annotations

import timeit

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from hexlink.link import fastcodec

M = mavlink
SENSOR = dict(t_us=2_500_000, ms=2500, att=(0.01, -0.02, 1.2, 0.001, 0.002, -0.003),
              pos=(1.0, -2.0, -5.0, 0.1, 0.2, -0.3))
PWM = (1500, 1510, 1490, 1505, 1495, 1500)


def _operations():
    mav = M.MAVLink(None, srcSystem=1, srcComponent=25)
    t_us, ms, att, pos = SENSOR["t_us"], SENSOR["ms"], SENSOR["att"], SENSOR["pos"]
    servo_fields = (t_us & 0xFFFFFFFF, 0, *PWM, *(0,) * 10)

    def generic_frame() -> bytes:
        return (M.MAVLink_system_time_message(t_us, ms).pack(mav) + M.MAVLink_attitude_message(ms, *att).pack(mav)
                + M.MAVLink_local_position_ned_message(ms, *pos).pack(mav))

    def fast_frame() -> bytes:
        return (fastcodec.SYSTEM_TIME.pack(1, 1, 25, t_us, ms) + fastcodec.ATTITUDE.pack(2, 1, 25, ms, *att)
                + fastcodec.LOCAL_POSITION_NED.pack(3, 1, 25, ms, *pos))

    frame, answer = generic_frame(), M.MAVLink_servo_output_raw_message(*servo_fields).pack(mav)
    parser = M.MAVLink(None)
    return {
        "pack the sensor frame": (generic_frame, fast_frame),
        "parse the sensor frame": (lambda: parser.parse_buffer(frame), lambda: fastcodec.parse(frame)),
        "pack SERVO_OUTPUT_RAW": (lambda: M.MAVLink_servo_output_raw_message(*servo_fields).pack(mav),
                                  lambda: fastcodec.SERVO_OUTPUT_RAW.pack(1, 1, 1, *servo_fields)),
        "parse SERVO_OUTPUT_RAW": (lambda: parser.parse_buffer(answer), lambda: fastcodec.parse(answer)),
    }


def measure(number: int = 2000, repeat: int = 5) -> dict:
    """Microseconds per operation (the best of ``repeat`` runs of ``number`` calls), both codecs, and the
    per-exchange totals and their ratio."""
    rows = {}
    for name, (generic, fast) in _operations().items():
        best = [min(timeit.repeat(f, number=number, repeat=repeat)) / number * 1e6 for f in (generic, fast)]
        rows[name] = {"pymavlink_us": best[0], "precompiled_us": best[1]}
    total = {k: sum(r[k] for r in rows.values()) for k in ("pymavlink_us", "precompiled_us")}
    return {"operations": rows, "exchange": {**total, "ratio": total["precompiled_us"] / total["pymavlink_us"]}}


def table(m: dict) -> str:
    lines = [f"{'sim link codec, per exchange':<44}{'pymavlink':>12}{'precompiled':>13}{'ratio':>8}"]
    for name, r in {**m["operations"], "one exchange (all four)": m["exchange"]}.items():
        lines.append(f"{name:<44}{r['pymavlink_us']:>10.1f}us{r['precompiled_us']:>11.1f}us"
                     f"{r['precompiled_us'] / r['pymavlink_us']:>8.2f}")
    ratio = m["exchange"]["ratio"]
    lines.append(f"target: precompiled <= 1/5 of pymavlink per exchange ({'met' if ratio <= 0.2 else 'NOT met'}: "
                 f"{ratio:.2f})")
    return "\n".join(lines)
