"""The pair's hot path as the processes run it: --cpu (in lockstep with --spin-wait-us 0 the pair's processes share
one CPU, chosen by instance; polling for each other, in realtime and with --cpu any they run anywhere; a CPU the
launcher may not use is refused before anything starts), lockstep waits that poll before they sleep (the same
flight, bit for bit), and the simulator's bookkeeping done after each frame has gone out."""

from __future__ import annotations

import json
import os

import pytest

import hexlink.sitl.options as options
from hexlink.sitl.options import PairOptions, usable_cpus
from hexlink.sitl.pair import Pair
from hexlink.sitl.report import read_tlog

placement = pytest.mark.skipif(len(usable_cpus()) < 2 or not hasattr(os, "sched_getaffinity"),
                               reason="needs two CPUs and CPU affinity (Linux)")


def _placement(opts: PairOptions) -> dict[str, set[int]]:
    with Pair(opts) as pair:
        pair.start()
        return {key: os.sched_getaffinity(c.proc.pid) for key, c in pair.children.items()}


@placement
def test_a_lockstep_pair_that_sleeps_for_its_peer_and_its_relay_share_the_cpu_of_their_instance(free_instance):
    n = free_instance()
    cpus = sorted(usable_cpus())
    got = _placement(PairOptions.of(instance=n, speedup=0.0, duration=2.0, faults="loss=0.01,seed=1",
                                    spin_wait_us=0.0))
    assert set(got) == {"sim", "fc", "relay"}
    assert all(c == {cpus[n % len(cpus)]} for c in got.values()), got


@placement
def test_polling_realtime_and_cpu_any_leave_the_processes_to_the_scheduler(free_instance):
    everywhere = usable_cpus()
    for opts in (PairOptions.of(instance=free_instance(), speedup=0.0, duration=2.0),
                 PairOptions.of(instance=free_instance(), clock="realtime", duration=2.0),
                 PairOptions.of(instance=free_instance(), speedup=0.0, duration=2.0, cpu="any", spin_wait_us=0.0)):
        assert all(c == everywhere for c in _placement(opts).values())


@placement
def test_a_chosen_cpu_holds_the_pair_and_a_cpu_out_of_reach_is_refused(free_instance):
    cpu = max(usable_cpus())
    got = _placement(PairOptions.of(instance=free_instance(), speedup=0.0, duration=2.0, cpu=str(cpu)))
    assert all(c == {cpu} for c in got.values())
    for bad in ("999", "-1", "half"):
        with pytest.raises(ValueError, match="--cpu"):
            PairOptions.of(cpu=bad)


def test_the_bookkeeping_after_the_send_keeps_the_tlog_in_order_and_counts_every_answer(free_instance, tmp_path):
    """The simulator's receive statistics, .tlog and battery draw are done after each frame has gone out: the log
    still reads frame, its answer, the next frame, ..., the counts match, and the pack was drawn every tick."""
    opts = PairOptions.of(instance=free_instance(), speedup=0.0, duration=1.0, reference="z=5", log_dir=str(tmp_path))
    with Pair(opts) as pair:
        pair.start()
        pair.children["sim"].proc.wait(60)
    flight = pair.flight()
    kinds = [m.get_type() for m in read_tlog(tmp_path / "sim_link.tlog")]
    frames = [i for i, k in enumerate(kinds) if k == "SYSTEM_TIME"]
    answers = [i for i, k in enumerate(kinds) if k == "SERVO_OUTPUT_RAW"]
    assert len(frames) == len(answers) == flight.summary["ticks"] == 400
    assert all(f < a for f, a in zip(frames, answers)) and all(a < f for a, f in zip(answers, frames[1:]))
    sim = flight.summary["sim"]
    assert sim["link_in"]["received"] == sim["answers"] == 400
    assert sim["battery"]["consumed_mah"] > 0


def test_waits_that_poll_fly_the_same_flight_bit_for_bit_and_say_how_their_polls_went(free_instance, tmp_path):
    runs = {}
    for us in (0.0, 500.0):
        logs = tmp_path / f"spin{us:g}"
        opts = PairOptions.of(instance=free_instance(), speedup=0.0, duration=1.0, reference="z=5",
                              spin_wait_us=us, log_dir=str(logs))
        with Pair(opts) as pair:
            pair.start()
            pair.children["sim"].proc.wait(60)
        runs[us] = logs
    assert (runs[0.0] / "sim_states.f64").read_bytes() == (runs[500.0] / "sim_states.f64").read_bytes()
    for us, logs in runs.items():
        sim = json.loads((logs / "sim_summary.json").read_text())
        fc = json.loads((logs / "fc_summary.json").read_text())
        for spin in (sim["spin_wait"], fc["spin_wait"]):
            assert spin["budget_us"] == us
            polled = spin["caught"] + spin["missed"]
            assert polled == 0 if us == 0 else polled > 0, spin
        waits = sim["spin_wait"]
        if us:
            # every answer was waited for once: polling, or asleep at once after a poll ran out or on a crowded
            # machine (the first frames' waits for the controller to come up are more)
            assert waits["caught"] + waits["missed"] + waits["slept_at_once"] + waits["slept_crowded"] \
                >= sim["answers"], waits


def test_the_waits_poll_only_with_a_cpu_for_each_process_on_the_link(monkeypatch):
    for cpus, faults, polls in ((2, None, True), (2, "loss=0.1", False), (3, "loss=0.1", True), (1, None, False)):
        monkeypatch.setattr(options, "usable_cpus", lambda n=cpus: set(range(n)))
        opts = PairOptions.of(instance=3, speedup=0.0, faults=faults)
        assert opts.polls() == polls, (cpus, faults)
        assert (opts.sim_options().spin_wait_us, opts.fc_options().spin_wait_us) == ((500.0,) * 2 if polls else
                                                                                      (0.0,) * 2)
        assert ("--spin-wait-us" in opts.relay_argv("relay")) == polls
        assert opts.cpus() == (None if polls or cpus < 2 else {3 % cpus})
    monkeypatch.setattr(options, "usable_cpus", lambda: {0, 1})
    assert not PairOptions.of(clock="realtime").polls() and not PairOptions.of(spin_wait_us=0.0).polls()
