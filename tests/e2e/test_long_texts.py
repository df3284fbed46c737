"""Whole messages: a STATUSTEXT longer than 50 characters reaches every ground station whole, in MAVLink 2 chunks
(``id`` != 0, ``chunk_seq`` 0, 1, ...) as MAVProxy and QGroundControl reassemble them; hexlink's client joins
them. A free instance; every wait bounded."""

from __future__ import annotations

import math
import time

import pytest
from pymavlink import mavutil

from tests.e2e.conftest import gcs_tcp

pytestmark = pytest.mark.slow
REFUSED = "Param refused: SMC_Z_LAMBDA"


def test_a_refusal_longer_than_50_characters_arrives_whole_in_chunks(start_pair, ground_station):
    n = start_pair(speedup=4.0).opts.instance
    v = ground_station(n)
    v.wait(lambda v: v.heartbeat is not None, 20, "a heartbeat")
    raw = mavutil.mavlink_connection(gcs_tcp(n), source_system=251)     # a second station, plain pymavlink
    try:
        before = v.param_get("SMC_Z_LAMBDA")
        assert v.param_set("SMC_Z_LAMBDA", math.nan) == before                  # refused, the value kept
        v.pump(2.0, lambda v: any(t.startswith(REFUSED) for t in v.statustexts))
        whole = [t for t in v.statustexts if t.startswith(REFUSED)]
        assert whole and len(whole[0]) > 50 and whole[0].endswith("is not a finite number"), list(v.statustexts)
        chunks, end = [], time.monotonic() + 10
        while time.monotonic() < end and not (chunks and len(chunks[-1].text) < 50):
            m = raw.recv_match(type="STATUSTEXT", blocking=True, timeout=0.5)
            if m is not None and (m.id != 0 or chunks):
                chunks.append(m)
    finally:
        raw.close()
    assert len(chunks) >= 2 and len({m.id for m in chunks}) == 1 and chunks[0].id != 0
    assert [m.chunk_seq for m in chunks] == list(range(len(chunks)))
    assert all(len(m.text) == 50 for m in chunks[:-1]) and len(chunks[-1].text) < 50
    assert "".join(m.text for m in chunks) == whole[0]
