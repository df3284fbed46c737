"""Scripted references (--reference) and the flight controller's per-frame core."""

from __future__ import annotations

import math
from dataclasses import replace
from functools import lru_cache

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_model.airframe import load_fc_airframe
from firmware_model.control.controllers import Setpoint
from firmware_model.flight import ControllerChoice, FlightCore, build_law, frame_time_s
from firmware_model.reference import (
    ANGLE_LIMIT_RAD,
    PAPER_STEP,
    Z_RANGE_M,
    Reference,
    ReferenceError,
    parse_reference,
)

DEG = math.pi / 180.0
RATE_HZ = 400.0


# --- parse_reference -------------------------------------------------------------------------------------

@pytest.mark.parametrize("text", ["paper", "PAPER", "  Paper  "])
def test_paper(text):
    ref = parse_reference(text)
    assert ref == Reference.constant(PAPER_STEP)
    assert ref.segments == ((0.0, PAPER_STEP),)
    sp = ref.at(0.0)
    assert sp.z == 5.0
    assert sp.roll == sp.pitch == sp.yaw == pytest.approx(math.radians(5.0))


def test_single_assignment():
    ref = parse_reference("z=5")
    assert ref.segments == ((0.0, Setpoint(z=5.0)),)
    assert ref.at(0.0) == ref.at(1e6) == Setpoint(5.0, 0.0, 0.0, 0.0)


def test_all_axes_in_one_segment():
    ref = parse_reference("z=2.5, roll=0.1, pitch=-0.2, yaw=3")
    assert ref.segments == ((0.0, Setpoint(2.5, 0.1, -0.2, 3.0)),)


def test_multi_segment_with_times_and_degrees():
    ref = parse_reference("0:z=2; 10:z=5,yaw=90deg")
    assert [t for t, _ in ref.segments] == [0.0, 10.0]
    assert ref.segments[0][1] == Setpoint(z=2.0)
    sp = ref.segments[1][1]
    assert sp.z == 5.0 and sp.roll == 0.0 and sp.pitch == 0.0
    assert sp.yaw == pytest.approx(math.pi / 2, abs=1e-15)


@pytest.mark.parametrize(("text", "want"), [
    ("roll=5deg", 5 * DEG), ("roll=5DEG", 5 * DEG), ("roll = -45 deg", -45 * DEG), ("roll=180deg", math.pi),
    ("roll=-180deg", -math.pi), ("roll=0.5", 0.5), ("roll=-3.14159", -3.14159),
])
def test_degree_suffix_and_radians(text, want):
    assert parse_reference(text).at(0.0).roll == pytest.approx(want, abs=1e-15)


def test_unnamed_axes_keep_previous_values():
    ref = parse_reference("0:z=2,roll=1deg,pitch=2deg,yaw=3deg; 5:yaw=10deg; 8:z=4; 9:")
    sps = [sp for _, sp in ref.segments]
    assert [t for t, _ in ref.segments] == [0.0, 5.0, 8.0, 9.0]
    assert sps[0] == Setpoint(2.0, 1 * DEG, 2 * DEG, 3 * DEG)
    assert sps[1] == Setpoint(2.0, 1 * DEG, 2 * DEG, 10 * DEG)
    assert sps[2] == Setpoint(4.0, 1 * DEG, 2 * DEG, 10 * DEG)
    assert sps[3] == sps[2]                                 # a segment with no assignments changes nothing


def test_first_segment_later_than_zero_starts_from_zero_setpoint():
    ref = parse_reference("2:z=3")
    assert ref.segments == ((0.0, Setpoint(0.0, 0.0, 0.0, 0.0)), (2.0, Setpoint(z=3.0)))
    assert ref.at(1.999) == Setpoint()
    assert ref.at(2.0).z == 3.0


def test_segment_without_time_starts_at_zero_and_empty_parts_skipped():
    ref = parse_reference(" ; z=1,, roll=2deg ;; 3.5 : z=2 ; ")
    assert [t for t, _ in ref.segments] == [0.0, 3.5]
    assert ref.segments[0][1] == Setpoint(1.0, 2 * DEG)
    assert ref.segments[1][1] == Setpoint(2.0, 2 * DEG)


def test_range_edges_accepted():
    assert parse_reference(f"z={Z_RANGE_M[0]}").at(0).z == Z_RANGE_M[0]
    assert parse_reference(f"z={Z_RANGE_M[1]}").at(0).z == Z_RANGE_M[1]
    assert parse_reference(f"yaw={ANGLE_LIMIT_RAD!r}").at(0).yaw == math.pi


@pytest.mark.parametrize("text", [
    "",                          # empty
    "   ",
    ";",                         # no segment
    " ; ; ",
    "z=nan",                     # NaN
    "roll=NaN",
    "yaw=nandeg",
    "z=inf",                     # infinities
    "z=-inf",
    "pitch=infdeg",
    "z=1e400",
    "x=1",                       # unknown axis
    "thrust=1",
    "z=1,altitude=2",
    "z",                         # no value
    "z=",
    "z=abc",
    "z=5m",
    "5:z=1; 2:z=2",              # decreasing times
    "1:z=1; 1:z=2",              # equal times
    "z=1; z=2",                  # two segments both at 0
    "0:z=1; 10:z=2; 5:z=3",
    "-1:z=1",                    # bad start times
    "nan:z=1",
    "inf:z=1",
    "soon:z=1",
    "z=10000.5",                 # out of range
    "z=-1000.5",
    "z=1e5",
    "roll=181deg",
    "pitch=-180.5deg",
    "yaw=3.2",
    "roll=-4",
    "z=5deg",                    # degrees on z
    "z=0deg",
])
def test_errors(text):
    with pytest.raises(ReferenceError):
        parse_reference(text)


def test_reference_error_is_value_error():
    assert issubclass(ReferenceError, ValueError)
    with pytest.raises(ValueError, match="degrees"):
        parse_reference("z=5deg")


def test_describe_round_trip():
    for text in ("paper", "z=5", "0:z=2; 10:z=5,yaw=90deg", "3:roll=-30deg,pitch=12.5deg; 7.25:z=-2"):
        ref = parse_reference(text)
        again = parse_reference(ref.describe())
        assert len(again.segments) == len(ref.segments)
        for (t1, a), (t2, b) in zip(ref.segments, again.segments):
            assert t1 == pytest.approx(t2)
            assert tuple(a) == pytest.approx(tuple(b), abs=1e-6)


# --- Reference.at ----------------------------------------------------------------------------------------

def test_at_picks_segment_at_boundaries():
    ref = parse_reference("0:z=1; 10:z=2; 20.5:z=3")
    assert ref.at(0.0).z == 1.0
    assert ref.at(-5.0).z == 1.0                      # before the start: the first segment
    assert ref.at(math.nextafter(10.0, 0.0)).z == 1.0
    assert ref.at(10.0).z == 2.0                      # a segment holds from its start time
    assert ref.at(math.nextafter(10.0, 20.0)).z == 2.0
    assert ref.at(20.49999).z == 2.0
    assert ref.at(20.5).z == 3.0
    assert ref.at(1e12).z == 3.0


def test_at_constant():
    sp = Setpoint(z=1.0, yaw=0.5)
    ref = Reference.constant(sp)
    assert ref.at(0.0) is sp and ref.at(1e9) is sp and ref.at(-1.0) is sp


segment_times = st.lists(st.floats(min_value=0.0, max_value=1e4, allow_nan=False), min_size=1, max_size=8,
                         unique=True).map(sorted)


@settings(max_examples=100, deadline=None, derandomize=True)
@given(times=segment_times, t=st.floats(min_value=-10.0, max_value=2e4, allow_nan=False))
def test_property_at_is_last_segment_started(times, t):
    text = "; ".join(f"{start!r}:z={i}" for i, start in enumerate(times))
    ref = parse_reference(text)
    starts = [s for s, _ in ref.segments]
    assert starts == ([0.0] if times[0] > 0 else []) + times
    started = [i for i, s in enumerate(starts) if s <= t]
    want = ref.segments[started[-1] if started else 0][1]
    assert ref.at(t) == want


# --- FlightCore ------------------------------------------------------------------------------------------

@lru_cache(maxsize=1)
def vehicle():
    return load_fc_airframe()


def new_core(kind: str = "smc", reference: Reference | None = None, **choice) -> FlightCore:
    return FlightCore(build_law(ControllerChoice(kind=kind, **choice), vehicle()), RATE_HZ, reference)


def frame_at_rest(z: float = 0.0) -> tuple[float, ...]:
    return (0.0, 0.0, z) + (0.0,) * 9


@pytest.mark.parametrize("kind", ["smc", "pid"])
def test_without_reference_motors_stay_off(kind):
    core = new_core(kind)
    assert not core.armed
    for k in range(20):
        frame = (1.0, -2.0, 3.0 * k, 0.5, 0.1, -0.3, 0.2, -0.1, 3.0, 1.0, -1.0, 0.5)
        assert core.step(k * 2500, frame) == [1000] * 6
    assert core.ticks == 20


def test_without_reference_uses_model_pwm_min():

    model = vehicle()
    model = replace(model, esc=replace(model.esc, pwm_min_us=1100))
    core = FlightCore(build_law(ControllerChoice(), model), RATE_HZ)
    assert core.step(0, frame_at_rest()) == [1100] * 6


@pytest.mark.parametrize("kind", ["smc", "pid"])
@pytest.mark.parametrize("text", ["paper", "z=5", "0:z=1; 0.05:z=3,yaw=-90deg"])
def test_with_reference_outputs_ints_in_pwm_range(kind, text):
    core = new_core(kind, parse_reference(text))
    assert core.armed
    outs = []
    for k in range(60):
        out = core.step(k * 2500, frame_at_rest())
        assert len(out) == 6
        assert all(type(p) is int and 1000 <= p <= 2000 for p in out), out
        outs.append(out)
    assert core.ticks == 60
    assert any(p > 1000 for out in outs for p in out)      # asked to climb from the ground: motors spin


def test_with_reference_is_deterministic():
    a = new_core("smc", parse_reference("paper"))
    b = new_core("smc", parse_reference("paper"))
    frames = [(0.0, 0.0, 0.01 * k, 0.0, 0.0, 0.1, 0.001 * k, 0.0, 0.0, 0.0, 0.0, 0.0) for k in range(30)]
    assert [a.step(k * 2500, f) for k, f in enumerate(frames)] == [b.step(k * 2500, f) for k, f in enumerate(frames)]


def test_reference_is_read_at_frame_time():
    # above the target the controller cuts thrust; below it, it pushes: the segment in force is the frame's
    ref = parse_reference("0:z=10; 1:z=0")
    early, late = new_core("pid", ref), new_core("pid", ref)
    frame = frame_at_rest(z=5.0)
    assert sum(early.step(500_000, frame)) > sum(late.step(1_500_000, frame))
    assert frame_time_s(1_500_000) == 1.5


angle = st.floats(min_value=-math.pi, max_value=math.pi, allow_nan=False)
small = st.floats(min_value=-50.0, max_value=50.0, allow_nan=False)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(kind=st.sampled_from(["smc", "pid"]),
       pos=st.tuples(small, small, small), vel=st.tuples(small, small, small),
       att=st.tuples(st.floats(min_value=-1.4, max_value=1.4), st.floats(min_value=-1.4, max_value=1.4), angle),
       rates=st.tuples(small, small, small),
       steps=st.integers(min_value=1, max_value=5))
def test_property_pwm_always_in_range(kind, pos, vel, att, rates, steps):
    core = new_core(kind, parse_reference("paper"))
    frame = pos + vel + att + rates
    for k in range(steps):
        out = core.step(k * 2500, frame)
        assert len(out) == 6
        assert all(type(p) is int and 1000 <= p <= 2000 for p in out), out


# --- ControllerChoice ------------------------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["lqr", "", "SMC", "Pid", "smc ", "mpc"])
def test_controller_choice_rejects_unknown_kind(kind):
    with pytest.raises(ValueError, match="unknown controller"):
        ControllerChoice(kind=kind)


@pytest.mark.parametrize("kind", ["smc", "pid"])
def test_controller_choice_accepts_known_kinds(kind):
    choice = ControllerChoice(kind=kind)
    assert choice.kind == kind and choice.preset == "default"
    assert build_law(choice, vehicle()).controller.name.startswith(kind)       # pid or pid_ff
