"""The simulator process's options, declared once (``hexlink.link.options``): its parser, ``hexlink sim``,
``hexlink sitl`` and the launcher all derive from this class."""

from __future__ import annotations

import math
from dataclasses import dataclass

from hexlink.link.options import ProcessOptions, option, positive

PLANTS = ("rigid_body", "paper")
PAPER_DISTURBANCES = ("none", "jump", "load", "loss")
PHYSICS_STEPS = ("auto", "compiled", "plain")
# Loading the compiled step costs about 0.7 s of CPU; it saves about 9 ms of CPU per simulated second, so in a
# lockstep flight as fast as possible it pays for itself after about a minute of simulated time.
COMPILED_FROM_S = 60.0


@dataclass(frozen=True)
class SimOptions(ProcessOptions):
    protocol: str = option("mavlink", "the physics link, one of sim.links: mavlink (hexlink's flight controller, "
                                      "docs/sitl.md), ardupilot-json (a real ArduPilot SITL, docs/ardupilot.md), ...")
    fc: str | None = option(None, "the flight controller's sim-link address (default 127.0.0.1:9002+10N)",
                            metavar="HOST:PORT")
    bind: str | None = option(None, "this process's sim-link address (default 127.0.0.1:9003+10N)",
                              metavar="HOST:PORT")
    speedup: float = option(1.0, "lockstep pacing: F x wall clock; 0 = as fast as possible", metavar="F")
    physics_substeps: int | None = option(None, "RK4 physics steps per controller tick (default 2, from rates.toml)",
                                          metavar="N")
    physics_step: str = option("auto", "the rigid body's step: compiled (numba: a quarter of the CPU a tick, about "
                                        "0.7 s to load), plain (the same floats in Python, nothing to load), or "
                                        "auto: compiled where it pays, a real firmware's link or lockstep as fast as "
                                        f"possible for {COMPILED_FROM_S:g} simulated s or more (or no --duration)",
                               choices=PHYSICS_STEPS)
    plant: str = option("rigid_body", "plant fidelity: rigid_body (6-DOF, motors, ground) or paper (eqs 2-7)",
                        choices=PLANTS)
    vehicle: str | None = option(None, "the simulated vehicle (default: the shipped hexacopter)",
                                 metavar="FILE.toml")
    vehicle_set: tuple[str, ...] = option((), "change a simulated-vehicle parameter, e.g. body.mass_kg=2.5 "
                                              "(repeatable): a model error, the controller keeps its airframe",
                                          flags=("--set",), metavar="KEY=VALUE")
    disturbances: str | None = option(None, "a disturbance schedule (sim.disturbances)", metavar="FILE.toml")
    paper_disturbance: str | None = option(None, "one of the paper's disturbances at --disturbance-time",
                                           choices=PAPER_DISTURBANCES)
    disturbance_time: float = option(10.0, "when the paper's disturbance starts [s]", metavar="S")
    noise: bool = option(False, "add the paper's sensor noise (seeded by --seed)")
    sensor_faults: str | None = option(None, "--sensors raw: sensor faults at simulated times, inline "
                                             "('gps_lost@30-40,mag_offset@10=2e-5:0:0') or a FILE.toml with a "
                                             "[sensor_faults] table (docs/sensors.md)", metavar="SPEC|FILE")
    seed: int = option(0, "the random seed of the noise and the disturbances")
    duration: float | None = option(None, "stop after this many simulated seconds", metavar="S")
    answer_timeout: float = option(0.1, "lockstep: resend a frame after this long without its answer [s] (with "
                                        "--answer-timeout-min: the longest wait)", metavar="S")
    answer_timeout_min: float | None = option(None, "lockstep: adaptive resends, after the measured round trip + 4 "
                                                    "deviations, at least S, doubled per resend (the launcher sets it "
                                                    "through a fault relay; docs/faults.md)", metavar="S")
    retries: int = option(3, "lockstep: resends before a frame counts as dropped")
    link_timeout: float = option(30.0, "give up if the flight controller never answers within this [s]", metavar="S")
    pwm_timeout: float = option(0.5, "no motor answer for this long [s] (simulated time in lockstep): the ESCs stop "
                                     "the motors, until answers return", metavar="S")
    peer_timeout: float = option(5.0, "give up if the flight controller stops answering for this long [s]",
                                 metavar="S")
    wait_for_start: bool = option(False, "lockstep: bind and say ready, then send the first frame only on SIGUSR1 "
                                         "(a harness connects its ground station first, so simulated time starts "
                                         "with it; docs/testing.md)")

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (math.isfinite(self.speedup) and self.speedup >= 0):
            raise ValueError(f"--speedup: speed-up must be >= 0 (0 = as fast as possible), got {self.speedup}")
        for name in ("answer_timeout", "answer_timeout_min", "link_timeout", "peer_timeout", "pwm_timeout", "duration"):
            positive(name, getattr(self, name))
        if self.retries < 0:
            raise ValueError(f"--retries must be >= 0, got {self.retries}")
        if self.physics_substeps is not None and not 1 <= self.physics_substeps <= 100:
            raise ValueError(f"--physics-substeps must be in 1..100, got {self.physics_substeps}")
        if self.physics_step not in PHYSICS_STEPS:
            raise ValueError(f"--physics-step must be one of {PHYSICS_STEPS}, got {self.physics_step!r}")
        if self.plant not in PLANTS:
            raise ValueError(f"--plant must be one of {PLANTS}, got {self.plant!r}")
        if self.wait_for_start and (self.clock != "lockstep" or self.protocol != "mavlink"):
            raise ValueError("--wait-for-start holds the first frame of a lockstep sim link (--clock lockstep, "
                             "--protocol mavlink), whose frames make simulated time")

    def compiled_physics(self) -> bool:
        """Whether the rigid body flies the compiled step (``--physics-step``; auto: where loading it pays)."""
        if self.physics_step != "auto":
            return self.physics_step == "compiled"
        if self.protocol != "mavlink":          # a real firmware's link: long flights (its EKF warms up first)
            return True
        return self.clock == "lockstep" and self.speedup == 0 and (self.duration is None or
                                                                     self.duration >= COMPILED_FROM_S)
