"""The fault models (hexlink.link.faults) and sequence-gap accounting (hexlink.link.linkstats)."""

from __future__ import annotations

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as m

from hexlink.link.faults import FaultModel, FaultSpec, FaultSpecError, message_ids, parse_faults
from hexlink.link.linkstats import LinkStats, SenderSeq
from hexlink.link.wire import Codec, encode_sensor_frame

FRAME = (0.0,) * 12


def test_fault_spec_parses_every_key_and_describes_itself():
    s = parse_faults("loss=0.1,burst=0.01:0.3:0.9,delay=5ms,jitter=0.003s,jitter_dist=normal,reorder=0.05,"
                     "dup=0.01,corrupt=0.001,rate=57600,blackout=10-11;20-25,seed=7")
    assert s == FaultSpec(0.1, (0.01, 0.3, 0.9), 0.005, 0.003, "normal", 0.05, 0.01, 0.001, 57600.0,
                          ((10.0, 11.0), (20.0, 25.0)), 7)
    assert parse_faults(s.describe()) == s
    assert parse_faults("").empty and parse_faults("seed=3").empty


@pytest.mark.parametrize("bad", ["loss=1.5", "loss=abc", "burst=0.1:0.2", "delay=-1ms", "delay=100s", "rate=0",
                                 "blackout=5-3", "blackout=x", "seed=1.5", "flood=1", "loss"])
def test_fault_spec_errors_are_clear(bad):
    with pytest.raises(FaultSpecError):
        parse_faults(bad)


def test_random_loss_rate_and_burst_loss_mean():
    m = FaultModel(parse_faults("loss=0.1,seed=1"), 0)
    dropped = sum(not m.decide(b"x" * 40, 0.0, 0.0).copies for _ in range(20000))
    assert abs(dropped / 20000 - 0.1) < 0.01
    p, r, h = 0.02, 0.2, 1.0
    g = FaultModel(parse_faults(f"burst={p}:{r}:{h},seed=2"), 0)
    fates = [bool(g.decide(b"x", 0.0, 0.0).copies) for _ in range(50000)]
    assert abs(fates.count(False) / 50000 - h * p / (p + r)) < 0.015         # stationary loss of the chain
    runs, cur = [], 0
    for ok in fates:
        if not ok:
            cur += 1
        elif cur:
            runs.append(cur)
            cur = 0
    assert abs(np.mean(runs) - 1 / r) < 0.6                                   # bursts last 1/r packets


def test_delay_jitter_duplication_rate_cap_and_blackout():
    m = FaultModel(parse_faults("delay=5ms,jitter=3ms,dup=0.5,seed=3"), 0)
    delays, copies = [], 0
    for _ in range(4000):
        fate = m.decide(b"x" * 10, 0.0, 0.0)
        copies += len(fate.copies)
        delays += [d for d, _ in fate.copies]
    assert 0.002 - 1e-9 <= min(delays) and max(delays) <= 0.008 + 1e-9
    assert abs(np.mean(delays) - 0.005) < 0.0003 and abs(copies / 4000 - 1.5) < 0.05
    radio = FaultModel(parse_faults("rate=8000"), 0)                        # 1000 bytes/s
    d = [radio.decide(b"x" * 100, 0.0, 0.0).copies[0][0] for _ in range(5)]
    assert d == pytest.approx([0.1, 0.2, 0.3, 0.4, 0.5])                     # queued behind each other
    b = FaultModel(parse_faults("blackout=1-2"), 0)
    assert b.decide(b"x", 0.0, 1.5).why == "blackout" and b.decide(b"x", 0.0, 2.0).copies


def test_corruption_is_rejected_by_the_receiver():
    m = FaultModel(parse_faults("corrupt=1,seed=4"), 0)
    codec, rx = Codec(1, 25), Codec(1, 1)
    good = 0
    for i in range(200):
        data = b"".join(encode_sensor_frame(codec, i * 2500, FRAME))
        (delay, bad), = m.decide(data, 0.0, 0.0).copies
        assert bad != data
        good += len(rx.parse(bad))
    # one flipped byte per datagram of three messages: that message never passes the CRC (it may take a
    # neighbour with it when the length byte is hit); most show up as counted bad data
    assert good <= 400 and rx.bad_data > 150


def test_decisions_are_keyed_by_simulation_time_not_arrival_order():
    spec = parse_faults("loss=0.3,jitter=2ms,seed=5")
    a, b = FaultModel(spec, 0), FaultModel(spec, 0)
    times = list(range(0, 2500 * 400, 2500))
    fa = {t: a.decide(b"x", 0.0, t / 1e6, t).copies for t in times}
    fb = {t: b.decide(b"x", 0.0, t / 1e6, t).copies for t in reversed(times)}
    assert fa == fb
    # a resend of the same frame (the second time that time is seen) gets its own, fixed decision
    c, d = FaultModel(spec, 0), FaultModel(spec, 0)
    assert [c.decide(b"x", 0, 0, 2500).copies for _ in range(5)] == [d.decide(b"x", 0, 0, 2500).copies
                                                                     for _ in range(5)]


def test_sequence_accounting_wraps_at_255_and_keeps_senders_apart():
    s = SenderSeq()
    for seq in [250, 251, 252, 254, 255, 0, 1, 1, 5, 3, 6]:
        s.observe(seq)
    # 253 lost, 1 duplicated, 2..4 skipped (3 counted), then 3 arrives late and 4 stays lost
    assert (s.received, s.duplicates, s.out_of_order, s.lost) == (11, 1, 1, 3)

    class Msg:
        def __init__(self, sys_id, seq):
            self.sys_id, self.seq = sys_id, seq

        def get_srcSystem(self):
            return self.sys_id

        def get_srcComponent(self):
            return 1

        def get_seq(self):
            return self.seq

        def get_type(self):
            return "ATTITUDE"

    stats = LinkStats()
    for i in range(1000):                       # two senders interleaved, each losing every 10th message
        for sys_id in (1, 2):
            if i % 10 != 9:
                stats.observe([Msg(sys_id, i & 0xFF)])
    assert stats.senders[(1, 1)].lost == stats.senders[(2, 1)].lost == 99
    assert stats.loss_fraction() == pytest.approx(198 / 1998)


def test_only_strikes_the_datagrams_carrying_the_named_messages():

    mav = m.MAVLink(None, 255, 190)
    override = mav.rc_channels_override_encode(1, 1, *([1500] * 18)).pack(mav)
    heartbeat = mav.heartbeat_encode(6, 8, 0, 0, 0).pack(mav)
    assert message_ids(override) == [70] and message_ids(heartbeat + override) == [0, 70]
    assert message_ids(b"") == [] and message_ids(b"\x00junk") == []
    spec = parse_faults("loss=1,only=70;69")
    assert spec.only == (70, 69) and parse_faults(spec.describe()) == spec
    model = FaultModel(spec, 0)
    assert model.decide(override, 0.0, 0.0).copies == []                     # dropped
    assert model.decide(heartbeat, 0.0, 0.0).copies == [(0.0, heartbeat)]    # passed untouched
    assert model.counts["dropped_loss"] == 1 and model.counts["passed"] == 1
    blackout = FaultModel(parse_faults("blackout=5-10,only=70"), 1)
    assert blackout.decide(override, 0.0, 4.0).copies and not blackout.decide(override, 0.0, 6.0).copies
    with pytest.raises(FaultSpecError):
        parse_faults("only=RC")
