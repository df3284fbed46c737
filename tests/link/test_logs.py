"""The logs: .tlog, the state log, JSON summaries (hexlink.link.logs)."""

from __future__ import annotations

import json
import math
import os
import struct
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil

from hexlink.link import logs
from hexlink.link.logs import STATE_COLUMNS, StateLog, TlogWriter, json_safe, load_states, write_json
from hexlink.link.wire import (
    FC_COMPONENT_ID,
    SIM_COMPONENT_ID,
    Codec,
    encode_sensor_frame,
    encode_servo_output,
    sender,
)

FRAME = (1.5, 2.25, 3.0, -0.5, 0.75, 1.25, 0.1, 0.2, 0.3, 0.01, -0.02, 0.03)   # NWU / FLU


def sim_codec() -> Codec:
    return Codec(1, SIM_COMPONENT_ID)


def fc_codec() -> Codec:
    return Codec(1, FC_COMPONENT_ID)




def read_tlog(path):
    conn = mavutil.mavlink_connection(str(path))
    out = []
    try:
        while True:
            m = conn.recv_match()
            if m is None:
                return out
            out.append(m)
    finally:
        conn.close()


def test_tlog_readable_by_pymavlink_with_timestamps(tmp_path):
    path = tmp_path / "sub" / "sim.tlog"
    tx, fc = sim_codec(), fc_codec()
    w = TlogWriter(path)
    t0 = 1_700_000_000_123_456
    bufs = encode_sensor_frame(tx, 2**32 + 1_234_567, FRAME)
    for i, b in enumerate(bufs):
        w.write(b, t0 + i)
    w.write(encode_servo_output(fc, 2**32 + 1_234_567, [1100, 1200, 1300, 1400, 1500, 1600]), t0 + 2_500_001)
    before = time.time()
    w.write_many(encode_sensor_frame(tx, 5_000, FRAME))
    w.write(encode_servo_output(fc, 5_000, [1500] * 6))
    after = time.time()
    w.maybe_flush()
    w.close()
    w.close()                                   # idempotent
    assert w.messages == 8

    msgs = read_tlog(path)
    assert [m.get_type() for m in msgs] == ["SYSTEM_TIME", "ATTITUDE", "LOCAL_POSITION_NED", "SERVO_OUTPUT_RAW",
                                            "SYSTEM_TIME", "ATTITUDE", "LOCAL_POSITION_NED", "SERVO_OUTPUT_RAW"]
    stamps = [m._timestamp for m in msgs]
    for i in range(3):
        assert stamps[i] == pytest.approx((t0 + i) * 1e-6, abs=2e-6)
    assert stamps[3] == pytest.approx((t0 + 2_500_001) * 1e-6, abs=2e-6)
    assert stamps[4] == stamps[5] == stamps[6]              # write_many: one stamp for the datagram
    for s in stamps[4:]:
        assert before - 60 <= s <= after + 60                # default stamp: now (generous: wall clock)
    assert msgs[0].time_unix_usec == 2**32 + 1_234_567
    assert msgs[3].servo3_raw == 1300 and sender(msgs[3]) == (1, FC_COMPONENT_ID)

    raw = path.read_bytes()
    assert struct.unpack(">Q", raw[:8])[0] == t0           # big-endian uint64 Unix us before each message
    assert raw[8:8 + len(bufs[0])] == bufs[0]


def test_state_log_round_trip_bit_exact(tmp_path):
    path = tmp_path / "deep" / "sim_states.f64"
    rng = np.random.default_rng(1234)
    rows = rng.standard_normal((257, len(STATE_COLUMNS))) * 10.0 ** rng.integers(-300, 300, (257, 13))
    rows[0] = [0.0, -0.0, math.nan, math.inf, -math.inf, 5e-324, 1 / 3, math.pi, -1e308, 2.0**-1074, 1e-310,
               1.0 + 2**-52, -7.0]
    log = StateLog(path)
    for r in rows[:100]:
        log.append(float(r[0]), tuple(float(v) for v in r[1:]))
    log.flush()
    mid = load_states(path)                  # flushed rows are readable while the log is still open
    assert mid.shape == (100, 13)
    for r in rows[100:]:
        log.append(float(r[0]), tuple(float(v) for v in r[1:]))
    log.maybe_flush()
    log.close()
    log.close()
    assert log.rows == 257
    got = load_states(path)
    assert got.shape == (257, 13) and got.dtype == np.float64
    assert got.tobytes() == rows.astype("<f8").tobytes()    # bit for bit, NaN and -0.0 included
    assert path.stat().st_size == 257 * 13 * 8


def test_load_states_drops_partial_row(tmp_path):
    path = tmp_path / "s.f64"
    data = np.arange(13 * 3 + 5, dtype="<f8")
    data.tofile(path)
    got = load_states(path)
    assert got.shape == (3, 13)
    assert np.array_equal(got.ravel(), data[:39])


def test_json_safe():
    data = {"a": math.nan, "b": [math.inf, -math.inf, 1.5, (2, math.nan)], 3: {"c": np.float64("nan")},
            "d": np.float32(2.5), "e": np.int64(7), "f": np.float32("nan"), "g": None, "h": "text", "i": True}
    assert json_safe(data) == {"a": None, "b": [None, None, 1.5, [2, None]], "3": {"c": None}, "d": 2.5, "e": 7,
                               "f": None, "g": None, "h": "text", "i": True}


def test_write_json_nan_to_null(tmp_path):
    path = tmp_path / "out" / "summary.json"
    write_json(path, {"settling_s": math.nan, "overshoot": [1.0, math.inf], "n": np.int64(3)})
    text = path.read_text()
    assert "NaN" not in text and "Infinity" not in text

    def no_constants(name):
        raise AssertionError(f"non-JSON constant {name}")

    assert json.loads(text, parse_constant=no_constants) == {"settling_s": None, "overshoot": [1.0, None], "n": 3}
    assert [p.name for p in path.parent.iterdir()] == ["summary.json"]    # no temporary file left


def test_write_json_is_atomic(tmp_path, monkeypatch):
    path = tmp_path / "summary.json"
    write_json(path, {"run": 1})
    old_text = path.read_text()
    reader = open(path)                     # a reader that opened the old file keeps a whole old file
    try:
        seen = []
        real_replace = os.replace

        def checking_replace(src, dst):
            # at the moment of the swap the new file is complete and the old one untouched
            seen.append((json.loads(Path(src).read_text()), Path(dst).read_text()))
            return real_replace(src, dst)

        monkeypatch.setattr(logs.os, "replace", checking_replace)
        write_json(path, {"run": 2, "values": list(range(1000))})
        monkeypatch.undo()
        assert seen == [({"run": 2, "values": list(range(1000))}, old_text)]
        assert reader.read() == old_text
    finally:
        reader.close()
    assert json.loads(path.read_text())["run"] == 2


def test_write_json_failure_keeps_old_file(tmp_path):
    path = tmp_path / "summary.json"
    write_json(path, {"run": 1})
    with pytest.raises(TypeError):
        write_json(path, {"run": 2, "bad": object()})
    assert json.loads(path.read_text()) == {"run": 1}
