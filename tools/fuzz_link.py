#!/usr/bin/env python3
"""A long fuzzing campaign against every receiving end of the pair: the flight controller's sim link, the
simulator's sim link and the flight controller's ground-station side, in one process (no sockets in the
path, so hundreds of datagrams a second per core instead of a few).

Datagrams come from ``hexlink.testing.strategies`` (hypothesis): any message of the dialect with hostile
field values and a valid CRC, from the link's own system id or a stranger, MAVLink 1 and 2, signed with a
foreign key, damaged or concatenated, next to raw noise. Each is fed to the same code the processes run on
a received datagram (the controller's frame check and a control tick for every frame it takes, the
simulator's answer check and motor update, the ground-station parser and message handlers, then the
streams). A finding is any exception, or an answer the controller sends that is not a valid PWM; hypothesis
shrinks it to a minimal datagram, printed with the seed that reproduces it.

    python tools/fuzz_link.py --examples 200000          # per target; about 10 minutes on a 2-core machine
    python tools/fuzz_link.py --examples 2000 --seed 1   # a quick run
    python tools/fuzz_link.py --json fuzz.json           # the figures, for docs/security.md

Exit status 0: nothing found; 1: findings (printed).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import traceback
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hypothesis import HealthCheck, Phase, given, seed, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from firmware_model.options import FcOptions  # noqa: E402
from firmware_model.process import FcProcess  # noqa: E402
from hexlink.link.clock import StopFlag  # noqa: E402
from hexlink.link.endpoints import Instance  # noqa: E402
from hexlink.link.state import SensorFrame  # noqa: E402
from hexlink.link.wire import SIM_COMPONENT_ID, Codec, decode_motor_answer, encode_sensor_frame  # noqa: E402
from hexlink.testing.resources import rss_kib  # noqa: E402
from hexlink.testing.strategies import (  # noqa: E402
    GCS_TO_FC,
    SIM_LINK_TO_FC,
    SIM_LINK_TO_SIM,
    datagrams,
    motor_answers,
    sensor_frames,
)
from sim.options import SimOptions  # noqa: E402
from sim.process import SimProcess  # noqa: E402

STRANGER = ("127.0.0.1", 1)
HOVER = SensorFrame(0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


class Targets:
    """The three receiving ends, built as the processes build them (on this instance's loopback ports)."""

    def __init__(self, instance: int):
        inst = Instance(instance)
        self.system_id = inst.system_id
        stop = StopFlag()
        gcs_port = 16000 + 10 * instance
        self.fc = FcProcess(FcOptions(instance=instance, quiet=True, gcs=("none", f"udpin:127.0.0.1:{gcs_port}")),
                            stop)
        self.sim = SimProcess(SimOptions(instance=instance, quiet=True), stop)
        self.sim_addr = inst.sim_addr
        self.gcs_link = self.fc.gcs.links[0]
        self.gcs_peer = self.gcs_link._udp_peer(("127.0.0.1", 14550))
        self.t_us = 0
        self.counts = {"fc_ticks": 0, "sim_answers": 0, "gcs_messages": 0}
        self._establish_the_simulator()

    def _establish_the_simulator(self) -> None:
        """One believable frame from the simulator's address: the controller's peer, whose datagrams it then reads
        (a stranger's it drops unread, which would leave the inner paths unfuzzed)."""
        codec = Codec(self.system_id, SIM_COMPONENT_ID)
        self.t_us += 2500
        data = b"".join(encode_sensor_frame(codec, self.t_us, HOVER))
        for f in self.fc._frames(data, self.sim_addr, time.monotonic()):
            self.fc._tick(f)

    def feed_fc(self, data: bytes, from_peer: bool) -> None:
        for f in self.fc._frames(data, self.sim_addr if from_peer else STRANGER, time.monotonic()):
            answer = self.fc._tick(f)
            (msg,) = self.sim.codec.parse(answer)
            if decode_motor_answer(msg) is None:
                raise AssertionError(f"the controller answered a frame with an invalid PWM: {msg}")
            self.counts["fc_ticks"] += 1

    def feed_sim(self, data: bytes, from_peer: bool) -> None:
        for ans in self.sim._answers(data, self.sim.fc_addr if from_peer else STRANGER):
            self.sim._motor_signal(ans, 0.0)
            self.counts["sim_answers"] += 1

    def feed_gcs(self, data: bytes, streams: bool) -> None:
        for msg in self.gcs_link.reader.parse(data):
            self.fc.gcs._handle(self.gcs_link, self.gcs_peer, msg)
            self.counts["gcs_messages"] += 1
        if streams:
            self.fc.gcs.service(force=True)

    def rejected(self) -> dict:
        fc, sim = self.fc, self.sim
        return {"fc_sim_link": fc._rejected() + fc.counts["foreign_messages"],
                "sim_link": sim.codec.rejected + sum(sim.counts[k] for k in ("foreign_messages", "foreign_datagrams",
                                                                              "other_messages", "rejected_answers")),
                "gcs": self.gcs_link.rejected() + sum(fc.gcs.counts[k] for k in ("ignored", "not_for_us", "refused",
                                                                                  "unsupported"))}

    def close(self) -> None:
        self.fc.close()
        self.sim.close()


BATCH = 2000      # examples per hypothesis run: its engine keeps every example's choices in memory while it runs


def campaign(targets: Targets, target: str, examples: int, seed_value: int) -> tuple[int, list[str]]:
    """Run one target for ``examples`` datagrams, in batches of ``BATCH`` with seeds derived from ``seed_value``;
    (datagrams fed, findings)."""
    sysid = targets.system_id
    feed, focus, plausible = {"fc": (targets.feed_fc, SIM_LINK_TO_FC, sensor_frames(sysid)),
                              "sim": (targets.feed_sim, SIM_LINK_TO_SIM, motor_answers(sysid)),
                              "gcs": (targets.feed_gcs, GCS_TO_FC, None)}[target]
    fed, findings = [0], []
    for batch in range(0, examples, BATCH):
        @seed(seed_value * 100_003 + batch)
        @settings(max_examples=min(BATCH, examples - batch), deadline=None, database=None, print_blob=True,
                  phases=(Phase.generate, Phase.shrink), suppress_health_check=list(HealthCheck))
        @given(data=datagrams(sysid, focus, plausible), flag=st.integers(0, 9).map(lambda n: n > 0))
        def run(data: bytes, flag: bool) -> None:
            fed[0] += 1
            feed(data, flag)

        try:
            run()
        except Exception as exc:             # noqa: BLE001 - every finding is reported, exception groups too
            findings.append(f"seed {seed_value}, batch {batch // BATCH}:\n" + "".join(traceback.format_exception(exc)))
    return fed[0], findings


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--examples", type=int, default=20000, help="datagrams per target (default 20000)")
    p.add_argument("--seed", type=int, default=0, help="hypothesis seed: the same seed, the same campaign")
    p.add_argument("--targets", default="fc,sim,gcs", help="comma-separated: fc, sim, gcs (default all)")
    p.add_argument("--instance", type=int, default=97, help="loopback ports of this instance (default 97)")
    p.add_argument("--json", metavar="FILE", help="write the figures here")
    args = p.parse_args(argv)
    targets = Targets(args.instance)
    rss = {}
    report = {"seed": args.seed, "examples_per_target": args.examples, "targets": {}, "findings": []}
    try:
        for name in args.targets.split(","):
            t0 = time.monotonic()
            fed, findings = campaign(targets, name.strip(), args.examples, args.seed)
            seconds = time.monotonic() - t0
            report["targets"][name] = {"datagrams": fed, "seconds": round(seconds, 1),
                                       "per_second": round(fed / seconds) if seconds else 0,
                                       "findings": len(findings)}
            report["findings"] += findings
            rss[name] = rss_kib()
            print(f"{name}: {fed:,} datagrams in {seconds:.1f} s ({fed / max(seconds, 1e-9):,.0f}/s), "
                  f"{len(findings)} finding(s)", flush=True)
    finally:
        report.update(targets.counts, rejected=targets.rejected(), rss_kib_after=rss)
        targets.close()
    print(f"controller ticks on frames that passed: {targets.counts['fc_ticks']:,}; simulator answers applied: "
          f"{targets.counts['sim_answers']:,}; ground-station messages handled: {targets.counts['gcs_messages']:,}")
    print("rejected and counted: " + ", ".join(f"{k} {v:,}" for k, v in report["rejected"].items()))
    print("memory after each target: " + ", ".join(f"{k} {v:,} KiB" for k, v in rss.items()))
    for f in report["findings"]:
        print("\nFINDING:\n" + f)
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1))
    return 1 if report["findings"] else 0


if __name__ == "__main__":
    sys.exit(main())
