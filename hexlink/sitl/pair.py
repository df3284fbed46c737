"""hexlink's own pair: its simulator and its flight controller as two OS processes, and the fault relays a
fault spec asks for.

The flight controller, the relays and the simulator (it owns the clock) start together, so their start-ups
overlap; the pair is ready when each has said so and the simulator reports its first answered frame. With
``--wait-for-start`` it is ready before that frame, and ``go`` starts simulated time. The simulator stops first,
so the controller's last answer is in the simulator's log.
"""

from __future__ import annotations

import signal
from pathlib import Path

from firmware_model.control.gains import load_preset
from firmware_model.params import start_parameters
from firmware_model.reference import parse_reference
from hexlink.flight.metrics import iae_from_states
from hexlink.link.endpoints import Instance, format_addr
from hexlink.link.logs import write_json
from hexlink.link.rates import load_rates
from hexlink.sitl.processes import START_TIMEOUT_S, Flight, Processes


class Pair(Processes):
    """hexlink's simulator and hexlink's flight controller (and the relays a fault spec asks for)."""

    # The simulator first: it owns the clock, so the controller's last answer is in the sim's log.
    STOP_ORDER = ("sim", "relay", "fc", "gcs_relay")
    SUMMARIES = ("sim", "fc", "relay", "gcs_relay")
    KEEP_TOGETHER = True

    def _start(self, timeout: float) -> None:
        if self.opts.log_dir:
            Path(self.opts.log_dir).mkdir(parents=True, exist_ok=True)
        try:
            # All at once: each process's start-up (imports, the simulator's compiled physics) overlaps the others'.
            # Until the controller answers, the simulator resends its first frame (link_attempts).
            started = [(self._launch("fc", self.opts.fc_argv(), None, timeout), "fc ready")]
            for key, spec in (("relay", self.opts.faults), ("gcs_relay", self.opts.gcs_faults)):
                if spec is not None:
                    started.append((self._launch(key, self.opts.relay_argv(key), None, timeout), "relay ready"))
            sim = self._launch("sim", self.opts.sim_argv(), None, timeout)
            if self.opts.sim.wait_for_start:
                started.append((sim, "sim ready"))
            for child, ready in started:
                self._await_ready(child, ready, timeout)
            if not self.opts.sim.wait_for_start:
                self._await_link(sim, timeout, sim)
        except BaseException:
            self.stop()
            raise

    def go(self, timeout: float = START_TIMEOUT_S) -> None:
        """Started with ``--wait-for-start``: send the simulator its start signal and wait for its first answered
        frame (LaunchError naming a dead process if it never comes)."""
        sim = self.children["sim"]
        try:
            sim.proc.send_signal(signal.SIGUSR1)
        except ProcessLookupError:
            pass                                 # it died: _await_link says how
        self._await_link(sim, timeout, self.children["fc"])

    def ready_line(self) -> str:
        o, inst = self.opts, Instance(self.opts.instance)
        sim, fc = o.sim, o.fc
        rates = load_rates()
        rate = sim.rate or rates.controller_hz
        sub = sim.physics_substeps or rates.physics_substeps
        gcs = ", ".join([] if "none" in fc.gcs else [f"udp {format_addr(inst.gcs_udp_addr)}",
                                                     f"tcp {format_addr(inst.gcs_tcp_addr)}"]
                        + [u for u in fc.gcs if u != "none"]) or "none"
        clock = f"lockstep x{sim.speedup:g}" if sim.clock == "lockstep" else "realtime"
        if sim.clock == "lockstep" and sim.speedup == 0:
            clock = "lockstep, as fast as possible"
        flies = start_parameters(fc, load_preset(fc.preset), rate, inst.system_id)[2]     # as the fc says it
        return (f"hexlink sitl ready: instance {o.instance} (system {inst.system_id}); "
                f"sim {format_addr(inst.sim_addr)} <-> fc {format_addr(inst.fc_sim_addr)}; GCS {gcs}; "
                f"{clock}; {flies} at {rate:g} Hz, physics {rate * sub:g} Hz; "
                f"pids sim {self.children['sim'].proc.pid} fc {self.children['fc'].proc.pid}"
                + (f"; cpu {','.join(map(str, sorted(cpus)))}" if (cpus := o.cpus()) else "")
                + (f"; logs {o.log_dir}" if o.log_dir else ""))

    def flight(self) -> Flight:
        """Merge the processes' summaries (after they stopped) into flight.json; IAE if a reference was flown."""
        o = self.opts
        summary = self._summary(clock=o.sim.clock, speedup=o.sim.speedup, controller=o.fc.controller,
                                preset=o.fc.preset, reference=o.fc.reference)
        flight = self._collect(summary)
        if flight.log_dir is None:
            return flight
        if flight.states is not None and o.fc.reference:
            flight.iae = iae_from_states(flight.states, parse_reference(o.fc.reference).at)
            summary["iae"] = flight.iae
        write_json(flight.log_dir / "flight.json", summary)
        return flight
