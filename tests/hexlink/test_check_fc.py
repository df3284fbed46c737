"""``hexlink check-fc`` against real controller processes: hexlink's own flight
controller and tools/minimal_fc.py pass every check; controllers broken in one way each (written here) fail the
check that names that way. Instances 210-216 and 219; every wait bounded, every process and thread
stopped at the end."""

from __future__ import annotations

import re
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from hexlink.link.wire import FC_COMPONENT_ID, Codec, FrameAssembler, encode_servo_output, frame_is_believable
from hexlink.sitl.processes import Child
from hexlink.testing import check_fc

ROOT = Path(__file__).resolve().parents[2]
CHECKS = ("link", "answers", "echo", "answer-format", "pwm-range", "duplicate", "late-frame", "gap", "junk",
          "mavlink1", "half-frame", "nan-frame", "foreign-system", "message-order", "no-system-time", "extra-message",
          "battery-message", "foreign-sender", "reset", "echo-wrap", "new-simulator")


def sim_port(instance: int) -> int:
    return 9002 + 10 * instance


def verdicts(out: str) -> dict[str, str]:
    """{check name: PASS | FAIL} from check-fc's output lines."""
    got = {}
    for line in out.splitlines():
        word, _, rest = line.partition(" ")
        if word in ("PASS", "FAIL"):
            got[rest.split(":")[0]] = word
    return got


@pytest.fixture
def controller() -> Iterator[Callable[..., Child]]:
    """``controller(argv, ready_text)``: a controller process, waited for until it prints ``ready_text``; stopped
    at the end."""
    started: list[Child] = []

    def start(argv: list[str], ready: str) -> Child:
        child = Child("fc", argv, echo=False)
        started.append(child)
        assert child.wait_for(ready, 30.0), "\n".join(child.lines)
        return child

    yield start
    for child in started:
        child.stop()
        child.join(10)


def test_hexlinks_own_flight_controller_passes_every_check(controller):
    controller([sys.executable, "-m", "firmware_model", "--instance", "210", "--quiet"], "ready")
    r = subprocess.run([sys.executable, "-m", "hexlink", "check-fc", f"127.0.0.1:{sim_port(210)}"],
                       capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    assert verdicts(r.stdout) == dict.fromkeys(CHECKS, "PASS")
    assert "system 211" in r.stdout and f"{len(CHECKS)} of {len(CHECKS)} checks pass" in r.stdout


RAW_CHECKS = ("link", "answers", "echo", "answer-format", "pwm-range", "duplicate", "late-frame", "gap", "junk",
              "mavlink1", "foreign-system", "nan-sensor", "bad-gps", "no-system-time", "battery-message",
              "foreign-sender", "reset", "echo-wrap", "new-simulator")


def test_on_the_raw_sensor_link_hexlinks_controller_passes_every_check_and_a_state_one_none(controller, capsys,
                                                                                            free_instance, tmp_path):
    n, m = free_instance(), free_instance()
    raw = controller([sys.executable, "-m", "firmware_model", "--instance", str(n), "--quiet", "--sensors", "raw",
                      "--log-dir", str(tmp_path)], "ready")
    rc = check_fc.main([f"127.0.0.1:{sim_port(n)}", "--sensors", "raw", "--frames", "100"])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert verdicts(out) == dict.fromkeys(RAW_CHECKS, "PASS") and "raw frames" in out
    raw.stop()
    raw.join(10)
    # the estimate log of each simulator run apart (reset and new-simulator each start one)
    assert (tmp_path / "fc_estimate.reset1.f64").stat().st_size > 0 and (tmp_path / "fc_estimate.f64").exists()
    controller([sys.executable, "-m", "firmware_model", "--instance", str(m), "--quiet"], "ready")
    rc = check_fc.main([f"127.0.0.1:{sim_port(m)}", "--sensors", "raw", "--link-timeout", "1"])
    assert rc == 1 and verdicts(capsys.readouterr().out) == {"link": "FAIL"}     # it waits for ATTITUDE


def test_a_controller_ticking_on_its_own_clock_fails_answers_by_design(controller, capsys):
    controller([sys.executable, "-m", "firmware_model", "--instance", "219", "--clock", "realtime", "--quiet"], "ready")
    rc = check_fc.main([f"127.0.0.1:{sim_port(219)}", "--frames", "100"])
    out = capsys.readouterr().out
    got = verdicts(out)
    assert rc == 1, out
    assert got["answers"] == got["junk"] == "FAIL" and got["echo"] == got["reset"] == "PASS", out
    assert "the last frame's answer sent again" in out


def test_the_minimal_external_controller_passes_every_check(controller, capsys):
    controller([sys.executable, str(ROOT / "tools" / "minimal_fc.py"), "--instance", "211"], "ready")
    for run in ("first", "again, on the same controller process"):
        rc = check_fc.main([f"127.0.0.1:{sim_port(211)}"])
        out = capsys.readouterr().out
        assert rc == 0, run + "\n" + out
        assert verdicts(out) == dict.fromkeys(CHECKS, "PASS"), run + "\n" + out


class BrokenFc:
    """A lockstep controller on the hexlink wire layer (MAVLink 2 only, believable frames only, one simulator at
    a time), answering each new frame with PWMs that change every tick, broken in one way:

    ``no_echo`` (time_usec always 0), ``ignores_duplicates`` (a resent frame gets no answer),
    ``reticks_duplicates`` (a resend ticks again: its answer changes), ``mavlink1`` (answers in MAVLink 1),
    ``pwm_out_of_range`` (2500 us), ``dies_on_junk`` (stops answering after the first datagram with no frame),
    ``answers_late`` (answers frames older than the last), ``no_reset`` (never answers a frame older than the
    last one, so a restarted simulator gets nothing)."""

    def __init__(self, instance: int, breakage: str):
        self.breakage = breakage
        self.codec = Codec(instance + 1, FC_COMPONENT_ID, mavlink2_only=True)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", sim_port(instance)))
        self.sock.settimeout(0.05)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _answer(self, t_us: int, pwm: int) -> bytes:
        if self.breakage == "mavlink1":
            msg = self.codec.mav.servo_output_raw_encode(t_us & 0xFFFFFFFF, 0, *[pwm] * 6, 0, 0)
            return msg.pack(self.codec.mav, force_mavlink1=True)
        echo = 0 if self.breakage == "no_echo" else t_us
        return encode_servo_output(self.codec, echo, [2500 if self.breakage == "pwm_out_of_range" else pwm] * 6)

    def _run(self) -> None:
        last, answer, ticks, dead = None, b"", 0, False
        peer, heard = None, 0.0
        while not self.stop.is_set():
            try:
                data, sender = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            now = time.monotonic()
            if peer not in (None, sender) and now - heard < 2.0:
                continue
            frames, _ = FrameAssembler().feed(m for m in self.codec.parse(data)
                                              if m.get_srcSystem() == self.codec.system_id)
            frames = [f for f in frames if frame_is_believable(f.frame)]
            if frames:
                peer, heard = sender, now
            if not frames and self.breakage == "dies_on_junk":
                dead = True
            if dead:
                continue
            for f in frames:
                if f.t_us == last:
                    if self.breakage == "ignores_duplicates":
                        continue
                    if self.breakage == "reticks_duplicates":
                        ticks += 1
                        answer = self._answer(f.t_us, 1100 + ticks % 500)
                    self.sock.sendto(answer, sender)
                    continue
                if last is not None and f.t_us < last and self.breakage not in ("answers_late",):
                    if self.breakage == "no_reset" or f.t_us > last - 1_000_000:
                        continue
                ticks += 1
                last, answer = f.t_us, self._answer(f.t_us, 1100 + ticks % 500)
                self.sock.sendto(answer, sender)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(5.0)
        self.sock.close()


# (breakage, checks that must fail, whether exactly those fail (False: later checks fail too), a check that passes)
@pytest.mark.parametrize(("instance", "cases"), [
    (212, [("no_echo", {"echo"}, False, "pwm-range")]),
    (213, [("ignores_duplicates", {"duplicate"}, True, "echo"), ("reticks_duplicates", {"duplicate"}, True, "gap")]),
    (214, [("mavlink1", {"answer-format"}, True, "pwm-range"),
           ("pwm_out_of_range", {"pwm-range"}, True, "answer-format")]),
    (215, [("dies_on_junk", {"junk"}, False, "late-frame"), ("answers_late", {"late-frame"}, True, "reset")]),
    (216, [("no_reset", {"reset", "new-simulator"}, True, "echo-wrap")]),
], ids=lambda v: v if isinstance(v, int) else "+".join(c[0] for c in v))
def test_a_broken_controller_fails_the_check_that_names_its_fault(capsys, instance, cases):
    for breakage, failing, exactly, passing in cases:
        fc = BrokenFc(instance, breakage)
        try:
            rc = check_fc.main([f"127.0.0.1:{sim_port(instance)}", "--frames", "100"])
        finally:
            fc.close()
        out = capsys.readouterr().out
        got = verdicts(out)
        failed = {name for name, v in got.items() if v == "FAIL"}
        assert rc == 1 and set(got) == set(CHECKS), breakage + "\n" + out
        assert failing <= failed and got[passing] == "PASS", breakage + "\n" + out
        if exactly:
            assert failed == failing, breakage + "\n" + out
        assert all(name in out.splitlines()[-1] for name in failing), out


def test_no_controller_listening_fails_the_link_check(capsys):
    rc = check_fc.main([f"127.0.0.1:{sim_port(216) + 5}", "--link-timeout", "0.5"])
    out = capsys.readouterr().out
    assert rc == 1 and verdicts(out) == {"link": "FAIL"}, out


def test_usage_errors_exit_2(capsys):
    assert check_fc.main(["127.0.0.1:notaport"]) == 2
    assert check_fc.main(["127.0.0.1:9002", "--rate", "0"]) == 2
    assert "check-fc: error" in capsys.readouterr().err


def test_the_system_id_follows_the_instance_port():
    assert check_fc.default_system_id(9002) == 1
    assert check_fc.default_system_id(9002 + 10 * 37) == 38
    assert check_fc.default_system_id(9005) == 1


def test_the_testing_guide_names_every_check_the_program_runs():
    """docs/testing.md lists check-fc's checks by name: the list and the program's Result names are the same."""
    source = Path(check_fc.__file__).read_text()
    program = set(re.findall(r'(?:Result\(|check_ignored\(s, )"([a-z0-9-]+)"', source))
    text = (Path(__file__).resolve().parents[2] / "docs" / "testing.md").read_text()
    listed = re.search(r"\(one line each: ([^)]*)\)", text, re.S)
    assert listed, "docs/testing.md no longer lists the checks"
    assert {n.strip() for n in listed.group(1).split(",")} == program
