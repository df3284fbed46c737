"""The lockstep sim link applies only the answer to the frame it sent: a fake flight controller on UDP (hexlink's
wire codec) answers some frames first with a stale answer (an older frame's time) or a future one (a newer time),
at full throttle, then with the right one. The simulator counts them (late_answers, future_answers), applies
none, and the right answer completes the tick: the trajectory is bit for bit that of a clean flight.
Instances: claimed free ones."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from hexlink.link.endpoints import Instance
from hexlink.link.logs import load_states
from hexlink.link.wire import FC_COMPONENT_ID, Codec, FrameAssembler, encode_servo_output

ROOT = Path(__file__).resolve().parents[2]
RATE_HZ = 400
PERIOD_US = 1_000_000 // RATE_HZ
TICKS = 400
RIGHT_PWM = (1700,) * 6               # a climb
WRONG_PWM = (2000,) * 6               # full throttle: any of these applied changes the trajectory


def _hil_answer(codec: Codec, t_us: int, pwm: tuple[int, ...]) -> bytes:
    """HIL_ACTUATOR_CONTROLS (64-bit exact echo), the controls mapping ``pwm`` onto 1000..2000 us."""
    controls = [(p - 1000) / 1000.0 for p in pwm] + [0.0] * 10
    return codec.pack(mavlink.MAVLink_hil_actuator_controls_message(t_us, controls, 0, 0))


def _answers(codec: Codec, tick: int, t_us: int, wrong: bool) -> tuple[list[bytes], int, int]:
    """The datagrams that answer the frame of ``tick``, the right answer last, and how many stale and future
    answers come before it."""
    servo = encode_servo_output
    right = servo(codec, t_us, RIGHT_PWM)
    if not wrong or tick < 5:
        return [right], 0, 0
    if tick % 50 == 25:                                       # stale, future and right in one datagram
        return [servo(codec, t_us - 2 * PERIOD_US, WRONG_PWM) + _hil_answer(codec, t_us + PERIOD_US, WRONG_PWM)
                + right], 1, 1
    if tick % 10 == 3:                                        # older frames' answers, echoing their times
        return [servo(codec, t_us - 3 * PERIOD_US, WRONG_PWM), _hil_answer(codec, t_us - PERIOD_US, WRONG_PWM),
                right], 2, 0
    if tick % 10 == 7:                                        # answers to frames not yet sent
        return [servo(codec, t_us + PERIOD_US, WRONG_PWM), _hil_answer(codec, t_us + 5 * PERIOD_US, WRONG_PWM),
                right], 0, 2
    return [right], 0, 0


def _fly(tmp: Path, instance: int, wrong: bool) -> tuple[np.ndarray, dict, tuple[int, int]]:
    """A lockstep flight of TICKS ticks against the fake controller; the state log, the summary and the stale
    and future answers sent."""
    inst = Instance(instance)
    codec = Codec(inst.system_id, FC_COMPONENT_ID)
    frames = FrameAssembler()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(inst.fc_sim_addr)
    sock.settimeout(0.2)
    proc = subprocess.Popen([sys.executable, "-m", "sim", "--instance", str(instance), "--speedup", "0",
                             "--rate", str(RATE_HZ), "--duration", str(TICKS / RATE_HZ), "--log-dir", str(tmp),
                             "--answer-timeout", "10", "--link-timeout", "30", "--quiet"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    stale = future = 0
    answered: set[int] = set()
    try:
        end = time.monotonic() + 120
        while time.monotonic() < end:
            try:
                data = sock.recv(65535)
            except TimeoutError:
                if proc.poll() is not None:
                    break
                continue
            got, _ = frames.feed(codec.parse(data))
            for f in got:
                if f.t_us in answered:                        # a resend: already answered
                    continue
                answered.add(f.t_us)
                datagrams, s, fu = _answers(codec, f.t_us // PERIOD_US, f.t_us, wrong)
                stale, future = stale + s, future + fu
                for d in datagrams:
                    sock.sendto(d, inst.sim_addr)
        assert proc.wait(30) == 0, proc.stdout.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
        sock.close()
    return load_states(tmp / "sim_states.f64"), json.loads((tmp / "sim_summary.json").read_text()), (stale, future)


def test_stale_and_future_answers_are_counted_never_applied_and_the_right_one_completes_the_tick(tmp_path,
                                                                                                   free_instance):
    clean_states, clean, _ = _fly(tmp_path / "clean", free_instance(), wrong=False)
    states, s, (stale, future) = _fly(tmp_path / "wrong", free_instance(), wrong=True)
    assert clean_states[-1, 3] > 0.1                          # it climbed: the right PWMs were applied
    np.testing.assert_array_equal(states, clean_states)       # and only they
    assert stale > 50 and future > 50
    assert (clean["late_answers"], clean["future_answers"]) == (0, 0)
    assert (s["late_answers"], s["future_answers"]) == (stale, future)
    for summary in (clean, s):
        assert summary["exit"] == "duration reached" and summary["ticks"] == TICKS
        assert (summary["answers"], summary["resends"], summary["dropped_frames"]) == (TICKS, 0, 0)
