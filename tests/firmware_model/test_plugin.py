"""The controller interface (``firmware_model.control.plugin``) and its loader: the built-in laws implement it,
a user's class is imported from ``package.module:Class`` or refused with a message that says why, a plug-in
that commands the motors skips the mixer, and HX_CTRL refuses to switch a plug-in away."""

from __future__ import annotations

import math
import sys
import textwrap

import pytest

from firmware_model.airframe import load_fc_airframe
from firmware_model.autopilot import Autopilot
from firmware_model.control.control_law import ControlLaw, measurement_from_frame
from firmware_model.control.controllers import PidController, SlidingModeController, make_controller
from firmware_model.control.gains import load_preset
from firmware_model.control.loader import PluginError, check_controller, load_controller
from firmware_model.control.plugin import MOTORS, WRENCH, AttitudeController, ContinuousTime, Setpoint
from firmware_model.flight import ControllerChoice, FlightCore, build_law
from firmware_model.options import FcOptions
from firmware_model.params import ParamError, ParamStore, parameter_table
from firmware_model.reference import Reference
from firmware_model.settings import load_flight_settings
from hexlink.flight.closed_loop import RunSpec, run
from hexlink.link.state import SensorFrame

AIRFRAME = load_fc_airframe()
PRESET = load_preset("default")
HOVER = SensorFrame(0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
RATE = 400.0

GOOD = """
from firmware_model.control.plugin import MOTORS, WRENCH


class Hover:
    name = "hover"
    commands = MOTORS

    def __init__(self, airframe):
        b = airframe.body
        self.w2 = b.mass_kg * b.gravity_mps2 / (6 * airframe.rotors.thrust_coeff)
        self.calls = []
        self.resets = 0

    def reset(self):
        self.resets += 1

    def control(self, t, state, setpoint, dt):
        self.calls.append((t, state.z, setpoint.z, dt))
        return [self.w2] * 6


class Thrust:
    name = "thrust"
    commands = WRENCH
    rotor_feedback = True

    def __init__(self, airframe):
        self.weight = airframe.body.mass_kg * airframe.body.gravity_mps2
        self.rotor_omega = None
        self.seen = []

    def reset(self):
        pass

    def control(self, t, state, setpoint, dt):
        self.seen.append(self.rotor_omega)
        return (self.weight, 0.0, 0.0, 0.0)
"""


@pytest.fixture
def user_modules(tmp_path, monkeypatch):
    """Write modules into a package ``userpkg`` on sys.path: ``user_modules(name=source, ...)``."""
    pkg = tmp_path / "userpkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    monkeypatch.syspath_prepend(str(tmp_path))

    def write(**modules: str) -> None:
        for name, source in modules.items():
            (pkg / f"{name}.py").write_text(textwrap.dedent(source))

    write(good=GOOD)
    yield write
    for name in [m for m in sys.modules if m == "userpkg" or m.startswith("userpkg.")]:
        del sys.modules[name]


# --- the built-in laws implement the interface ------------------------------------------------------------

@pytest.mark.parametrize("kind", ["smc", "pid"])
def test_the_builtin_laws_implement_the_interface_and_its_continuous_time_part(kind):
    ctrl = make_controller(kind, PRESET.smc, PRESET.pid, AIRFRAME)
    assert isinstance(ctrl, AttitudeController) and isinstance(ctrl, ContinuousTime)
    assert check_controller(ctrl, kind) is ctrl and ctrl.commands == WRENCH


def test_control_is_the_sampled_update_step():
    """control(t, ...) and update(..., rotor_omega) are one step: the same numbers, the same state advance."""
    sp, meas = Setpoint(z=1.0, roll=0.1), measurement_from_frame(HOVER)
    smc = SlidingModeController(PRESET.smc, AIRFRAME)
    smc.rotor_omega = -123.0
    assert smc.control(0.5, meas, sp, 1 / RATE) == smc.update(meas, sp, 1 / RATE, -123.0)
    a, b = PidController(PRESET.pid, AIRFRAME), PidController(PRESET.pid, AIRFRAME)
    for _ in range(5):
        assert a.control(0.0, meas, sp, 1 / RATE) == b.update(meas, sp, 1 / RATE)
    assert a.state == b.state and any(a.state)


# --- loading and its refusals -------------------------------------------------------------------------------

def test_a_user_class_is_loaded_with_the_controllers_airframe(user_modules):
    ctrl = load_controller("userpkg.good:Hover", AIRFRAME)
    assert ctrl.name == "hover" and ctrl.commands == MOTORS
    assert ctrl.w2 == pytest.approx(AIRFRAME.hover_omega_radps ** 2)
    assert ControllerChoice(kind="userpkg.good:Hover").plugin


@pytest.mark.parametrize("spec, why", [
    ("userpkg.good", "expected package.module:Class"),
    ("userpkg.good:", "expected package.module:Class"),
    ("userpkg/good:Hover", "expected package.module:Class"),
    ("userpkg.nosuch:Hover", "cannot import 'userpkg.nosuch'"),
    ("nosuchpkg.mod:Hover", "importable by the flight-controller process"),
    ("userpkg.broken:Any", "importing 'userpkg.broken' failed: ZeroDivisionError"),
    ("userpkg.good:Missing", "has no 'Missing'"),
    ("userpkg.shapes:NOT_A_CLASS", "is a int, not a class"),
    ("userpkg.shapes:NoControl", "no control()"),
    ("userpkg.shapes:NoReset", "no reset()"),
    ("userpkg.shapes:WrongSignature", "control() must take (t, state, setpoint, dt)"),
    ("userpkg.shapes:NoCommands", "commands must be one of ('wrench', 'motors'), got None"),
    ("userpkg.shapes:BadCommands", "got 'thrust'"),
    ("userpkg.shapes:NoName", "name must be a non-empty str"),
    ("userpkg.shapes:Raises", "Raises(airframe) raised RuntimeError: no gains file"),
    ("userpkg.shapes:NoAirframe", "raised TypeError"),
])
def test_the_loader_refuses_and_says_why(user_modules, spec, why):
    user_modules(broken="x = 1 / 0\n", shapes='''
        NOT_A_CLASS = 3

        class Base:
            name = "base"
            commands = "wrench"
            def __init__(self, airframe):
                pass
            def reset(self):
                pass
            def control(self, t, state, setpoint, dt):
                return (0.0, 0.0, 0.0, 0.0)

        class NoControl:
            def reset(self):
                pass

        class NoReset:
            def control(self, t, state, setpoint, dt):
                pass

        class WrongSignature(Base):
            def control(self, state, setpoint):
                pass

        class NoCommands(Base):
            commands = None

        class BadCommands(Base):
            commands = "thrust"

        class NoName(Base):
            name = ""

        class Raises(Base):
            def __init__(self, airframe):
                raise RuntimeError("no gains file")

        class NoAirframe(Base):
            def __init__(self):
                pass
    ''')
    with pytest.raises(PluginError) as err:
        load_controller(spec, AIRFRAME)
    assert why in str(err.value) and spec in str(err.value)


@pytest.mark.parametrize("kind", ["lqr", "pkg.mod:", "a b:C"])
def test_options_and_choices_refuse_what_is_neither_a_law_nor_a_spec(kind):
    with pytest.raises(ValueError):
        FcOptions(controller=kind)
    with pytest.raises(ValueError):
        ControllerChoice(kind=kind)


def test_options_take_a_spec_and_leave_the_import_to_the_controller_process():
    assert FcOptions(controller="nosuchpkg.mod:Cls").controller == "nosuchpkg.mod:Cls"
    assert ControllerChoice(kind="nosuchpkg.mod:Cls").plugin


# --- a plug-in flying: motor commands, rotor feedback, time ---------------------------------------------------

def test_motor_commands_go_straight_to_the_esc_curve(user_modules, monkeypatch):
    law = build_law(ControllerChoice(kind="userpkg.good:Hover"), AIRFRAME)
    ctrl = law.controller

    def no_mixing(*u):
        raise AssertionError("a motors controller must not be mixed")

    monkeypatch.setattr(law.mixer, "rotor_speed_sq", no_mixing)
    core = FlightCore(law, RATE, Reference.constant(Setpoint(z=2.0)))
    pwm = core.step(1_250_000, HOVER)
    assert ctrl.calls == [(1.25, 1.0, 2.0, 1 / RATE)]
    expected = int(math.floor(law.esc.pwm_from_omega_sq(ctrl.w2) + 0.5))
    assert pwm == [expected] * 6 and 1000 < expected < 2000
    assert law.last_omega_sq == [ctrl.w2] * 6
    assert law.last_wrench[0] == pytest.approx(AIRFRAME.body.mass_kg * AIRFRAME.body.gravity_mps2)
    assert law.last_wrench[1:] == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)
    law.reset()
    assert ctrl.resets == 2                                    # once when the law was built, once now


def test_a_motors_controller_must_return_six(user_modules):
    law = build_law(ControllerChoice(kind="userpkg.good:Hover"), AIRFRAME)
    law.controller.w2 = 1.0
    law.controller.control = lambda t, s, sp, dt: [1.0] * 4
    law.controller = law.controller                            # rebinds the changed method
    with pytest.raises(ValueError, match="returned 4 motor commands, expected 6"):
        law.tick(HOVER, Setpoint(), 1 / RATE)


def test_rotor_feedback_is_the_gyroscopic_speed_of_the_last_command(user_modules):
    law = build_law(ControllerChoice(kind="userpkg.good:Thrust"), AIRFRAME)
    ctrl = law.controller
    assert ctrl.rotor_omega == 0.0                             # set when bound, before the first tick
    w2 = law.tick(HOVER, Setpoint(), 1 / RATE)
    law.tick(HOVER, Setpoint(), 1 / RATE)
    assert ctrl.seen == [0.0, law.mixer.gyro_omega(w2)] and ctrl.rotor_omega == law.rotor_omega
    law.reset()
    assert ctrl.rotor_omega == 0.0


def test_a_law_refuses_an_object_that_does_not_say_what_it_commands():
    class Vague:
        name = "vague"

        def reset(self):
            pass

        def control(self, t, state, setpoint, dt):
            return (0.0, 0.0, 0.0, 0.0)

    with pytest.raises(ValueError, match="commands must be one of"):
        ControlLaw(Vague(), AIRFRAME)


def test_continuous_time_is_refused_for_a_plug_in_without_it(user_modules):
    with pytest.raises(ValueError, match="no continuous-time form"):
        run(RunSpec(controller="userpkg.good:Thrust", preset="default", duration_s=0.01))
    out = run(RunSpec(controller="userpkg.good:Thrust", preset="default", rate_hz=RATE, duration_s=0.05))
    assert out.u[-1][0] == pytest.approx(AIRFRAME.body.mass_kg * AIRFRAME.body.gravity_mps2)


# --- the autopilot around a plug-in ---------------------------------------------------------------------------

def _autopilot(plugin):
    store = ParamStore(parameter_table(PRESET.smc, PRESET.pid, load_flight_settings(), "smc", RATE, 1))
    return Autopilot(AIRFRAME, PRESET.smc, PRESET.pid, store, RATE, wall_clock=lambda: 0.0, plugin=plugin), store


def test_hx_ctrl_refuses_to_switch_a_plug_in_and_gains_leave_it_alone(user_modules):
    ctrl = load_controller("userpkg.good:Thrust", AIRFRAME)
    ap, store = _autopilot(ctrl)
    assert ap.law.controller is ctrl and ap.status().controller == "thrust"
    with pytest.raises(ParamError, match="HX_CTRL off: plug-in controller"):
        store.set("HX_CTRL", 1)
    assert store.get("HX_CTRL") == 0 and ap.law.controller is ctrl
    store.set("SMC_Z_LAMBDA", 2.0)
    assert ap.smc.z.lam == 2.0 and ap.law.controller is ctrl


def test_the_autopilot_flies_a_plug_in_with_the_frames_time(user_modules):
    ctrl = load_controller("userpkg.good:Hover", AIRFRAME)
    ap, _ = _autopilot(ctrl)
    ground = SensorFrame(*([0.0] * 12))
    ap.step(0, ground)
    assert ap.set_mode(4).result == "accepted" and ap.arm().result == "accepted"
    assert ap.takeoff(3.0).result == "accepted"
    ap.step(2500, ground)
    ap.step(5000, ground)
    assert [c[0] for c in ctrl.calls] == [0.0025, 0.005]
    assert all(c[3] == 1 / RATE for c in ctrl.calls) and ctrl.calls[-1][2] > 0.0     # the takeoff's z reference
    assert ap.pwm == (int(math.floor(ap.law.esc.pwm_from_omega_sq(ctrl.w2) + 0.5)),) * 6
