"""ArduPilot's JSON physics link (``--protocol ardupilot-json``): ``sim.ardupilot_json.JsonPhysics`` on UDP.

It listens on 127.0.0.1:9002 + 10 N (``--bind``) and answers each servo packet to the address it came from.
ArduPilot owns the clock (lockstep on its frame_count), so ``--clock realtime`` does not apply. docs/ardupilot.md
has the contract.
"""

from __future__ import annotations

import os

from hexlink.link.endpoints import Instance, format_addr, parse_addr
from hexlink.link.logs import StateLog
from hexlink.link.stats import percentiles_ms
from hexlink.link.udp import UdpLink
from sim.ardupilot_json import JsonPhysics
from sim.serve import Diverged, Session, SummaryParts
from sim.simulator import Simulator

IDLE_S = 0.5        # a receive this long without a datagram: check the peer's silence and the launcher


class JsonLink:
    """The vehicle as ArduPilot's JSON physics backend (``sim.serve.PhysicsLink``)."""

    flush_every = 256

    def __init__(self, session: Session):
        opts = session.opts
        if opts.clock != "lockstep":
            raise ValueError(f"--protocol ardupilot-json is lockstepped by ArduPilot's frame_count: --clock "
                             f"{opts.clock} does not apply")
        if opts.sensors != "state":
            raise ValueError("--protocol ardupilot-json sends ArduPilot its state and IMU (ArduPilot simulates its "
                             "own sensors from them): --sensors raw does not apply")
        self.session, self.opts, self.stop = session, opts, session.stop
        v = session.vehicle
        self.phys = JsonPhysics(v.params, v.plant, v.disturbances, v.noise, v.imu_noise, opts.physics_substeps or 1,
                                session.state_log_path)
        bind = parse_addr(opts.bind) if opts.bind else Instance(opts.instance).fc_sim_addr
        self.link = UdpLink(bind, None, what="ArduPilot JSON link")
        self.link.spin = opts.spin_wait()       # at full speed ArduPilot answers within about 0.1 ms

    @property
    def sim(self) -> Simulator:
        return self.phys.sim

    @property
    def states(self) -> StateLog | None:
        return self.phys.states

    @property
    def ticks(self) -> int:
        return self.phys.counts["frames"]

    def ready(self) -> str:
        return (f"{format_addr(self.link.local)}, ArduPilot JSON physics backend, plant {self.opts.plant}, "
                f"{self.phys.substeps} physics step(s) per frame, motors {self.phys.map.describe()}")

    def start(self) -> None:
        pass

    def finished(self) -> bool:
        d = self.opts.duration
        return d is not None and self.phys.sim.t >= d - 1e-9

    def linked(self, after_s: float) -> str:
        phys = self.phys
        return (f"ArduPilot sending from {format_addr(phys.peer)} at {phys.frame_rate} Hz after {after_s:.2f} s; "
                f"motors {phys.map.describe()}")

    def never_heard(self, timeout_s: float) -> str:
        return (f"no servo packet from ArduPilot on {format_addr(self.link.local)} within {timeout_s:g} s (is "
                f"arducopter --model JSON running, with -I {self.opts.instance}, and a ground station on its TCP "
                "port if it waits for one?)")

    def fell_silent(self, silent_s: float) -> str:
        return f"ArduPilot has sent nothing for {silent_s:.1f} s"

    def done(self) -> str:
        c, work = self.phys.counts, percentiles_ms(self.phys.compute)
        return (f"{c['duplicates']} duplicates, {c['gaps']} gaps, {c['resets']} resets, {c['malformed']} malformed, "
                f"work per frame p50 {1e3 * work['p50']:.1f} us p99 {1e3 * work['p99']:.1f} us")

    def step(self) -> bool:
        link, phys, stop = self.link, self.phys, self.stop
        stop.blocking = True
        try:
            data = link.recv(IDLE_S)
        finally:
            stop.blocking = False
        if data is None:
            return False
        try:
            answer = phys.handle(data, link.last_sender)
        except ValueError as exc:                   # a non-finite state: not JSON, and not a state
            raise Diverged(str(exc)) from exc
        if answer is not None:
            link.send(answer, link.last_sender)
        if phys.linked_at is not None:
            self.session.heard(phys.peer_heard)
        return True

    def summary(self, wall_s: float) -> SummaryParts:
        phys, link, c = self.phys, self.link, self.phys.counts
        head = {"protocol": "ardupilot-json", "clock": "lockstep", "plant": self.opts.plant,
                "sim_link": {"bind": format_addr(link.local), "peer": format_addr(phys.peer) if phys.peer else None}}
        counts = {"physics_substeps": phys.substeps, "frames_sent": c["frames"] + c["duplicates"],
                  "answers": c["frames"], "resends": c["duplicates"], "dropped_frames": c["frames_missed"],
                  "datagrams_in": link.datagrams_in, "datagrams_out": link.datagrams_out,
                  "send_errors": link.send_errors, "motor_map": phys.map.describe(), "json_link": phys.link_summary()}
        return SummaryParts(head, counts, {"pid": os.getpid(), "spin_wait": link.spin.summary()})

    def flush(self) -> None:
        pass                                        # the state log is its only log

    def close(self) -> None:
        self.phys.close()
        self.link.close()
