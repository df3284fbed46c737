"""The options of a pair: the simulator's, the flight controller's and the links' faults, declared once
(``hexlink.link.options``): the `hexlink sitl` parser, the launcher, scenario files and campaigns derive from them."""

from __future__ import annotations

import dataclasses
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from firmware_model.options import FcOptions
from hexlink.link.airframe import Airframe
from hexlink.link.endpoints import GCS_RELAY_PORT, SIM_RELAY_PORT, Instance, format_addr
from hexlink.link.faults import REORDER_EXTRA_S, parse_faults
from hexlink.link.options import ProcessOptions, fields_of, from_args, option, to_argv
from sim.options import SimOptions

# Through a fault relay the simulator's resends adapt to the round trip, never sooner than this after the worst
# injected round trip (hexlink.link.resend): scheduler noise, not loss, on a loaded machine.
RELAY_RESEND_FLOOR_S = 0.005

PAIR_MANAGED = ("fc", "bind", "listen")   # the launcher wires the two processes to each other itself


@dataclass(frozen=True)
class PairOptions:
    """A pair: the simulator's options, the controller's options, and the links' faults. The `hexlink sitl`
    parser is derived from these three classes; ``PairOptions.of(...)`` sends each keyword to its owner (a
    field both processes have, such as ``instance`` or ``rate``, to both)."""

    sim: SimOptions = field(default_factory=SimOptions)
    fc: FcOptions = field(default_factory=FcOptions)
    faults: str | None = option(None, "inject faults on the sim <-> controller link through a relay, e.g. "
                                      "'loss=0.1,delay=5ms,jitter=3ms,seed=1' (docs/faults.md)", metavar="SPEC")
    gcs_faults: str | None = option(None, "inject faults on the UDP ground-station link (14550 + 10 N)",
                                    metavar="SPEC")
    firmware: str = option("hexlink", "the flight controller on hexlink's physics, a firmware of "
                                      "hexlink.sitl.firmwares: hexlink (firmware_model), ardupilot (a real "
                                      "ArduCopter SITL, docs/ardupilot.md) or px4 (a real PX4 SITL, docs/px4.md)")
    ardupilot_bin: str | None = option(None, "--firmware ardupilot: the arducopter SITL binary", metavar="PATH")
    px4_bin: str | None = option(None, "--firmware px4: the px4 binary of a PX4 SITL build (its bin/px4)",
                                 metavar="PATH")
    cpu: str = option("auto", "where the pair's processes run: auto (in lockstep, polling for each other, anywhere, "
                              "given a CPU for each; else sleeping, all of them on one CPU, chosen by instance: they "
                              "take turns, and waking a process on the CPU that woke it costs a fraction of a "
                              "wake-up across CPUs; in realtime, anywhere), any (anywhere the scheduler puts them) or "
                              "a CPU number", metavar="auto|any|N")
    env: dict[str, str] = field(default_factory=dict)   # added to every process's environment
    extra_sim: tuple[str, ...] = ()
    extra_fc: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for spec in (self.faults, self.gcs_faults):
            if spec is not None:
                parse_faults(spec)                  # a bad SPEC is refused before anything starts
        shared = [f.name for f in dataclasses.fields(ProcessOptions)]
        differ = [n for n in shared if getattr(self.sim, n) != getattr(self.fc, n)]
        if differ:
            raise ValueError(f"the simulator and the controller must agree on {', '.join(differ)}")
        if self.cpu not in ("auto", "any"):
            allowed = usable_cpus()
            if not (self.cpu.isdigit() and int(self.cpu) in allowed):
                raise ValueError(f"--cpu {self.cpu}: expected auto, any or one of this process's CPUs "
                                 f"({', '.join(map(str, sorted(allowed))) or 'none known'})")
        for name, firmware in (("ardupilot_bin", "ardupilot"), ("px4_bin", "px4")):
            if getattr(self, name) is not None and self.firmware != firmware:
                raise ValueError(f"--{name.replace('_', '-')} is for --firmware {firmware} (the firmware is "
                                 f"{self.firmware})")

    @classmethod
    def of(cls, **kw: Any) -> PairOptions:
        """Options from flat keywords: ``PairOptions.of(controller="pid", speedup=0, duration=5)``."""
        sim_names, fc_names = fields_of(SimOptions), fields_of(FcOptions)
        own = {k: kw.pop(k) for k in list(kw) if k in fields_of(cls) - {"sim", "fc"}}
        unknown = set(kw) - sim_names - fc_names
        if unknown:
            raise TypeError(f"unknown pair option(s): {', '.join(sorted(unknown))}")
        sim = SimOptions(**{k: v for k, v in kw.items() if k in sim_names})
        fc = FcOptions(**{k: v for k, v in kw.items() if k in fc_names})
        return cls(sim=sim, fc=fc, **own)

    @classmethod
    def from_args(cls, args) -> PairOptions:
        """From a namespace parsed with ``add_options(parser, SimOptions, FcOptions, PairOptions)``."""
        return from_args(cls, args, sim=from_args(SimOptions, args), fc=from_args(FcOptions, args))

    def replace(self, **kw: Any) -> PairOptions:
        """A copy with flat keywords changed, as ``of`` takes them."""
        flat = {f.name: getattr(self.sim, f.name) for f in dataclasses.fields(SimOptions)}
        flat.update({f.name: getattr(self.fc, f.name) for f in dataclasses.fields(FcOptions)})
        flat.update({k: getattr(self, k) for k in fields_of(PairOptions) - {"sim", "fc"}})
        flat.update(kw)
        return PairOptions.of(**flat)

    # --- shortcuts -------------------------------------------------------------------------------------
    @property
    def instance(self) -> int | None:
        """The instance, or None for ``--instance auto`` (the pair resolves it when it is made)."""
        return self.sim.instance

    @property
    def log_dir(self) -> str | None:
        return self.sim.log_dir

    def _inst(self) -> Instance:
        return Instance(self.instance)

    def cpus(self) -> set[int] | None:
        """The CPUs the pair's processes are held to (``--cpu``), or None: wherever the scheduler puts them."""
        if self.cpu == "any" or not hasattr(os, "sched_setaffinity"):
            return None
        if self.cpu != "auto":
            return {int(self.cpu)}
        allowed = sorted(usable_cpus())
        if self.sim.clock != "lockstep" or self.polls() or len(allowed) < 2 or self.instance is None:
            return None
        return {allowed[self.instance % len(allowed)]}

    def polls(self) -> bool:
        """Whether the lockstep waits poll (``--spin-wait-us``): only with a CPU for each process on the link (the
        pair, and a fault relay between them); else they sleep, on one CPU (``cpus``)."""
        needed = 3 if self.faults is not None else 2
        return self.sim.clock == "lockstep" and self.sim.spin_wait_us > 0 and len(usable_cpus()) >= needed

    # --- the processes' command lines ------------------------------------------------------------------
    def relay_argv(self, key: str) -> list[str]:
        inst = self._inst()
        if key == "relay":
            listen, target, spec = inst.port(SIM_RELAY_PORT), inst.fc_sim_addr, self.faults
        else:
            listen, target, spec = inst.port(GCS_RELAY_PORT), inst.gcs_udp_addr, self.gcs_faults
        a = [sys.executable, "-m", "hexlink.sitl.relay", "--listen", f"127.0.0.1:{listen}",
             "--target", format_addr(target), "--faults", spec or ""]
        if key == "gcs_relay":
            a.append("--wall-time")
        elif self.polls():
            a += ["--spin-wait-us", repr(self.sim.spin_wait_us)]
        if self.log_dir:
            a += ["--summary", str(Path(self.log_dir) / f"{key}_summary.json")]
        return a

    def sim_options(self) -> SimOptions:
        """The simulator as the launcher starts it: through the relay when the sim link has faults."""
        sim = self.sim
        if self.faults is not None:
            f = parse_faults(self.faults)
            # resend a lost frame no sooner than its answer can be overdue: the worst injected round trip (unless
            # the user chose the wait)
            worst = 2 * (f.delay_s + 2 * f.jitter_s + (REORDER_EXTRA_S if f.reorder else 0.0))
            least = sim.answer_timeout_min if sim.answer_timeout_min is not None else \
                round(RELAY_RESEND_FLOOR_S + worst, 4)
            sim = dataclasses.replace(sim, fc=f"127.0.0.1:{self._inst().port(SIM_RELAY_PORT)}",
                                      answer_timeout_min=least)
        return sim if self.polls() else dataclasses.replace(sim, spin_wait_us=0.0)

    def fc_options(self) -> FcOptions:
        """The controller as the launcher starts it: its UDP ground-station link through the relay if faulty."""
        fc = self.fc
        if self.gcs_faults is not None and "none" not in fc.gcs:
            inst = self._inst()
            fc = dataclasses.replace(fc, gcs=("none", f"udpout:127.0.0.1:{inst.port(GCS_RELAY_PORT)}",
                                              f"tcpin:{format_addr(inst.gcs_tcp_addr)}") + fc.gcs)
        return fc if self.polls() else dataclasses.replace(fc, spin_wait_us=0.0)

    def sim_argv(self) -> list[str]:
        self._inst()                # an instance left to choose ('auto') would reach the process as 0
        return [sys.executable, "-m", "sim", *to_argv(self.sim_options()),
                *self.extra_sim]

    def fc_argv(self) -> list[str]:
        self._inst()
        return [sys.executable, "-m", "firmware_model",
                *to_argv(self.fc_options()), *self.extra_fc]


def usable_cpus() -> set[int]:
    """The CPUs this process may run on (its affinity: a cgroup's or taskset's choice is kept)."""
    if hasattr(os, "sched_getaffinity"):
        return set(os.sched_getaffinity(0))
    return set(range(os.cpu_count() or 1))


def body_overrides(vehicle: Airframe | None, nominal: Airframe) -> tuple[str, ...]:
    """``--set``/``--airframe-set`` arguments that make ``nominal`` into ``vehicle`` (body parameters only)."""
    if vehicle is None:
        return ()
    out = []
    for f in dataclasses.fields(nominal.body):
        v, n = getattr(vehicle.body, f.name), getattr(nominal.body, f.name)
        if v != n:
            out.append(f"body.{f.name}={v!r}")
    if dataclasses.replace(vehicle, body=nominal.body) != nominal:
        raise ValueError("only body parameter errors can be passed to the SITL processes here")
    return tuple(out)
