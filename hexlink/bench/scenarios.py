"""`hexlink bench scenarios`: the shipped scenario library in lockstep at --speedup 0, in simulated seconds per wall
second, next to the in-process wire-mode loop flying the same simulated seconds with the same controller and
physics (the floor, measured in the same run), with the harness's own overhead (starting the pair and connecting
a ground station; stopping, merging the logs and judging) apart. A scenario on raw sensors has no wire-mode loop
to compare with (that loop flies on the true state): its floor is the autopilot flying in-process on its estimator,
the simulator's sensors packed and parsed as on the link (``hexlink.flight.mission.fly_seconds``), marked ``*``:
a takeoff and hold on the default gains with the scenario's sensor faults, not its timeline: the same sensors and
work a tick, not the same flight.

Scenarios paced on the wall clock by design (a real-time clock, or a failsafe timed on the wall clock) are listed
and left out of the figures. A sim-link blackout in lockstep is one: the simulator waits out its resends and the
controller its sensor failsafe on the wall clock.
"""

from __future__ import annotations

import time

from firmware_model.reference import parse_reference
from hexlink.flight.closed_loop import RunSpec
from hexlink.flight.closed_loop import run as run_inprocess
from hexlink.flight.mission import Sensors, fly_seconds
from hexlink.link.faults import parse_faults
from hexlink.link.rates import load_rates
from hexlink.scenario.runner import Result, run
from hexlink.scenario.spec import Scenario, library, load

BENCH_INSTANCE = 72


def as_fast_as_possible(sc: Scenario) -> bool:
    return sc.sitl.get("clock", "lockstep") == "lockstep" and float(sc.sitl.get("speedup", 1.0)) == 0.0 and \
        not parse_faults(str(sc.sitl.get("faults", ""))).blackouts


def on_raw_sensors(sc: Scenario) -> bool:
    return sc.sitl.get("sensors", "state") == "raw"


def floor_x(sc: Scenario, seconds: float) -> float:
    """Simulated s per wall s of the in-process loop through the sim link's codec (no processes, no sockets); on raw
    sensors, of the autopilot in-process on its estimator."""
    controller = str(sc.sitl.get("controller", "smc"))
    if on_raw_sensors(sc):
        sensors = Sensors(faults=sc.sensor_fault_spec())

        def fly() -> None:
            fly_seconds(controller, seconds, sensors)
    else:
        rates = load_rates()
        spec = RunSpec(controller=controller, preset=str(sc.sitl.get("preset", "default")),
                       fidelity=str(sc.sitl.get("plant", "rigid_body")), rate_hz=rates.controller_hz,
                       substeps=rates.physics_substeps, duration_s=seconds, wire=True,
                       reference=parse_reference("z=5"), record_every=1000)

        def fly() -> None:
            run_inprocess(spec)
    t0 = time.perf_counter()
    fly()
    return seconds / (time.perf_counter() - t0)


def measure(instance: int = BENCH_INSTANCE, names: tuple[str, ...] | None = None) -> dict:
    """Each shipped scenario (or those ``names``) flown once on ``instance``, with its floor."""
    rows, paced = [], []
    for path in library():
        sc = load(path)
        if names is not None and sc.name not in names:
            continue
        if not as_fast_as_possible(sc):
            paced.append(sc.name)
            continue
        r: Result = run(sc, instance)
        if r.error:
            raise RuntimeError(f"{sc.name}: {r.error}")
        rows.append({"name": sc.name, "sim_s": r.sim_s, "flight_wall_s": r.flight_wall_s, "wall_s": r.wall_s,
                     "start_wall_s": r.start_wall_s, "rest_wall_s": r.wall_s - r.start_wall_s - r.flight_wall_s,
                     "passed": r.passed, "floor_x": floor_x(sc, r.sim_s), "raw": on_raw_sensors(sc)})
    return {"rows": rows, "paced": paced}


def table(m: dict) -> str:
    rows = m["rows"]
    lines = ["hexlink bench scenarios: the shipped library in lockstep at --speedup 0 (default rates), each flown "
             "once; floor = the in-process wire-mode loop (* below: the autopilot on its estimator), same controller, "
             "physics and simulated seconds, same run",
             f"{'scenario':<22}{'sim s':>7}{'pair x':>9}{'floor x':>9}{'pair/floor':>12}{'start-up s':>12}"
             f"{'stop+judge s':>14}{'overall x':>11}"]
    for r in rows:
        pair_x = r["sim_s"] / r["flight_wall_s"]
        name = r["name"] + (" *" if r.get("raw") else "")
        lines.append(f"{name:<22}{r['sim_s']:>7.1f}{pair_x:>9.1f}{r['floor_x']:>9.1f}"
                     f"{pair_x / r['floor_x']:>12.2f}{r['start_wall_s']:>12.2f}{r['rest_wall_s']:>14.2f}"
                     f"{r['sim_s'] / r['wall_s']:>11.1f}")
    if rows:
        sim = sum(r["sim_s"] for r in rows)
        flight = sum(r["flight_wall_s"] for r in rows)
        wall = sum(r["wall_s"] for r in rows)
        floor_wall = sum(r["sim_s"] / r["floor_x"] for r in rows)
        lines.append(f"{'all':<22}{sim:>7.1f}{sim / flight:>9.1f}{sim / floor_wall:>9.1f}"
                     f"{(sim / flight) / (sim / floor_wall):>12.2f}"
                     f"{sum(r['start_wall_s'] for r in rows):>12.2f}{sum(r['rest_wall_s'] for r in rows):>14.2f}"
                     f"{sim / wall:>11.1f}")
        lines.append(f"harness overhead: {100 * (wall - flight) / wall:.0f} % of the wall time (start-up, stop, "
                     f"judging); {sum(not r['passed'] for r in rows)} of {len(rows)} failed an expectation (SMC)")
    if any(r.get("raw") for r in rows):
        lines.append("* on raw sensors: the floor is the autopilot in-process on its estimator (no wire-mode loop "
                     "flies on one): a takeoff and hold, the scenario's sensor faults, not its timeline")
    if m["paced"]:
        lines.append("paced on the wall clock by design, left out: " + ", ".join(m["paced"]))
    return "\n".join(lines)


def bench_scenarios(instance: int = BENCH_INSTANCE) -> str:
    return table(measure(instance))
