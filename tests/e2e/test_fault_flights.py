"""Every fault model flown: corrupt, dup, reorder, burst and rate on the sim link in realtime, and the GCS-link
relay flown by MAVProxy and MAVSDK at 15% loss and at 100 ms delay. Each flight takes off, holds and lands, and
the link statistics at the receiving end match what the relay says it did. Instances: chosen free; every wait
bounded."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from hexlink.gcs.client import Vehicle
from tests.e2e.conftest import gcs_udp

ROOT = Path(__file__).resolve().parents[2]


def _fly(v: Vehicle, alt: float = 3.0, hold_s: float = 2.0) -> None:
    v.wait(lambda v: v.prearm_ok and "GLOBAL_POSITION_INT" in v.latest, 20, "pre-arm ok")
    # these flights test the fault models, not the sensor failsafe: a CPU stall of this shared machine must not
    # trip it (HX_FS_SENS_S 0.5 s by default)
    assert v.param_set("HX_FS_SENS_S", 2.0) == 2.0
    assert v.set_mode("GUIDED") == 0 and v.arm() == 0 and v.takeoff(alt) == 0
    v.wait(lambda v: v.altitude_m > alt - 0.2, 30, f"{alt} m")
    v.pump(hold_s)
    assert abs(v.altitude_m - alt) < 0.4
    assert v.set_mode("LAND") == 0
    v.wait(lambda v: not v.armed, 40, "landed and disarmed")


def _between(value: float, expected: float, rel: float, floor: float) -> bool:
    return abs(value - expected) <= max(floor, rel * expected)


@pytest.mark.slow
@pytest.mark.parametrize("faults", ["corrupt=0.05,seed=1", "dup=0.1,seed=2", "reorder=0.1,seed=3",
                                    "burst=0.02:0.3:0.9,seed=4", "rate=600000,seed=5"])
def test_each_sim_link_fault_model_is_flown_and_measured(start_pair, faults):
    pair = start_pair(clock="realtime", faults=faults)
    v = Vehicle(gcs_udp(pair.opts.instance))
    try:
        _fly(v)
    finally:
        v.close()
    pair.stop()
    s = pair.flight().summary
    fwd, fc = s["relay"]["forward"], s["fc"]
    link = fc["link_in"]
    packets = fwd["packets"]
    assert packets > 3000
    if faults.startswith("corrupt"):
        assert _between(fwd["corrupted"] / packets, 0.05, 0.3, 0.01)
        rejected = fc["bad_data"] + fc["unknown_ids"] + fc["mavlink1_rejected"]
        # one to three messages per datagram; the relay may have sent the last one or two as the pair stopped,
        # after the controller's last read (a realtime link runs until then)
        assert fwd["corrupted"] - 2 <= rejected <= 3 * fwd["corrupted"]
    elif faults.startswith("dup"):
        # a datagram again: its last message is a duplicate by sequence number, the two before it arrive "late"
        assert _between(link["duplicates"], fwd["duplicated"], 0.1, 10)
        assert link["out_of_order"] >= 2 * fwd["duplicated"] * 0.9
    elif faults.startswith("reorder"):
        assert _between(link["out_of_order"], 3 * fwd["reordered"], 0.15, 15)
    elif faults.startswith("burst"):
        injected = fwd["dropped_burst"] / packets
        assert injected > 0.01 and _between(link["loss_fraction"], injected, 0.15, 0.005)
    else:
        seconds = s["sim"]["sim_time_s"]
        assert fwd["bytes"] * 8 / seconds <= 600000 * 1.02                    # the cap held
        assert fc["failsafe_ticks"] == 0


def _tool(name: str, *args: str) -> dict:
    proc = subprocess.run([sys.executable, str(ROOT / "tools" / name), *args], capture_output=True, text=True,
                          timeout=240, cwd=ROOT)
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    assert proc.returncode == 0 and report["ok"], (report, proc.stderr[-2000:])
    return report


@pytest.mark.slow
@pytest.mark.parametrize("tool, faults", [
    ("fly_mavproxy.py", "loss=0.15,seed=6"), ("fly_mavproxy.py", "delay=100ms,seed=7"),
    ("fly_mavsdk.py", "loss=0.15,seed=8"), ("fly_mavsdk.py", "delay=100ms,seed=9")])
def test_ground_stations_fly_through_the_gcs_link_relay(start_pair, tool, faults):
    pair = start_pair(speedup=2.0, gcs_faults=faults)
    url = gcs_udp(pair.opts.instance)
    _tool(tool, *(["--master", url] if tool == "fly_mavproxy.py" else ["--connect", url.replace("udpin:", "udpin://")]),
          "--alt", "3", "--timeout", "60")
    pair.stop()
    s = pair.flight().summary
    relay = s["gcs_relay"]
    link = next(v for k, v in s["fc"]["gcs_links"].items() if k.startswith("udpout"))
    fwd, back = relay["forward"], relay["backward"]            # vehicle -> ground station, and back
    assert fwd["packets"] > 300 and back["packets"] > 10
    if "loss" in faults:
        assert _between(fwd["dropped_loss"] / fwd["packets"], 0.15, 0.25, 0.02)
        # what the vehicle measured from the ground station's sequence numbers: every loss but a trailing one
        assert back["dropped_loss"] - 2 <= link["received"]["lost"] <= back["dropped_loss"]
    else:
        assert fwd["dropped_loss"] == 0 and back["dropped_loss"] == 0          # delay only: nothing lost
