"""The flight pack (sim.battery): the cell table, the constant-power load, the discharge against a solve_ivp
oracle, the sag under load, the momentum-theory power and the hover time the docs state."""

from __future__ import annotations

import math

import pytest
from scipy.integrate import solve_ivp

from hexlink.link.config import ConfigError, apply_overrides
from sim.battery import AS_PER_MAH, Pack
from sim.params import BatteryParams, load_vehicle
from sim.simulator import Simulator

VEHICLE = load_vehicle()
B = VEHICLE.rotors.thrust_coeff
HOVER_W2 = VEHICLE.body.mass_kg * VEHICLE.body.gravity_mps2 / 6 / B      # squared rotor speed of hover


def pack(**kw) -> Pack:
    return Pack(BatteryParams(**kw), B)


def test_the_open_circuit_voltage_is_the_cell_table_times_the_cells():
    p = pack()
    assert p.open_circuit_v(1.0) == pytest.approx(16.8)
    assert p.open_circuit_v(0.0) == pytest.approx(4 * 3.27)
    assert p.open_circuit_v(0.525) == pytest.approx(4 * (3.84 + 3.85) / 2)       # halfway between 50 and 55 %
    assert p.open_circuit_v(-1.0) == p.open_circuit_v(0.0) and p.open_circuit_v(2.0) == p.open_circuit_v(1.0)


@pytest.mark.parametrize("r", [0.0, 0.025, 0.05])
@pytest.mark.parametrize("power", [5.0, 200.0, 900.0])
def test_a_constant_power_load_draws_the_current_that_delivers_its_power(r, power):
    p = pack(internal_resistance_ohm=r)
    i, v = p.load(power, 16.0)
    assert v == pytest.approx(16.0 - i * r) and v * i == pytest.approx(power, rel=1e-9)


def test_beyond_the_packs_largest_power_the_current_is_held_at_its_peak():
    p = pack(internal_resistance_ohm=0.5)
    i, v = p.load(1000.0, 16.0)                      # largest power 16^2 / (4 * 0.5) = 128 W
    assert i == pytest.approx(16.0) and v == pytest.approx(8.0)


def test_the_voltage_sags_under_load_by_the_current_through_the_internal_resistance():
    light, heavy = pack(), pack()
    light.step([0.3 * HOVER_W2] * 6, 0.01)
    heavy.step([2.0 * HOVER_W2] * 6, 0.01)
    for p in (light, heavy):
        assert p.voltage_v == pytest.approx(16.8 - p.current_a * 0.025)
    assert heavy.current_a > 5 * light.current_a and heavy.voltage_v < light.voltage_v < 16.8


def test_the_rotor_power_is_momentum_theory_over_the_figure_of_merit_and_the_drive_efficiency():
    p = pack()
    thrust = B * HOVER_W2
    area = math.pi * 0.127 ** 2
    ideal = thrust ** 1.5 / math.sqrt(2 * 1.225 * area)
    assert p.rotor_power_w([HOVER_W2] * 6) == pytest.approx(6 * ideal / (0.6 * 0.7))
    assert p.rotor_power_w([0.0, -5.0] + [HOVER_W2] * 4) == pytest.approx(4 * ideal / (0.6 * 0.7))  # stopped: none
    assert p.rotor_power_w([4 * HOVER_W2] * 6) == pytest.approx(8 * p.rotor_power_w([HOVER_W2] * 6))  # T^1.5


def test_the_discharge_follows_the_solve_ivp_oracle():
    """dq/dt = I(P, V_oc(SoC(q))): the pack's per-tick update against an adaptive solver, 10 minutes of hover."""
    p = pack()
    power = p.rotor_power_w([HOVER_W2] * 6) + 5.0

    def rhs(_t, q):
        soc = 1.0 - q[0] / p.capacity_as
        return [p.load(power, p.open_circuit_v(soc))[0]]

    seconds, dt = 600.0, 0.0025
    oracle = solve_ivp(rhs, (0.0, seconds), [0.0], rtol=1e-10, atol=1e-8).y[0, -1]
    for _ in range(int(seconds / dt)):
        p.step([HOVER_W2] * 6, dt)
    assert p.consumed_as == pytest.approx(oracle, rel=1e-5)
    assert p.consumed_mah == pytest.approx(oracle / AS_PER_MAH, rel=1e-5)
    assert p.state_of_charge == pytest.approx(1.0 - oracle / p.capacity_as, rel=1e-6)


def test_a_fixed_current_drains_capacity_over_current_hours():
    """Closed form: with no resistance and a power of V_oc times 10 A the current is 10 A whatever the charge."""
    p = pack(internal_resistance_ohm=0.0, avionics_w=0.0, capacity_mah=1000.0)
    i, _ = p.load(10.0 * p.open_circuit_v(), p.open_circuit_v())
    assert i == pytest.approx(10.0)
    p.consumed_as = 0.5 * p.capacity_as
    assert p.state_of_charge == pytest.approx(0.5) and p.remaining_pct() == 50


def test_the_shipped_pack_hovers_about_17_minutes_to_20_percent_as_the_docs_say():
    p = Pack(VEHICLE.battery, B)
    p.step([HOVER_W2] * 6, 0.0)
    assert p.power_w == pytest.approx(214.5, abs=0.5) and p.current_a == pytest.approx(13.0, abs=0.1)
    t = 0.0
    while p.state_of_charge > 0.2:
        p.step([HOVER_W2] * 6, 1.0)
        t += 1.0
    assert 16.5 * 60 < t < 17.5 * 60
    assert 14.4 < p.voltage_v < 14.7                   # under load at 20 %: above BATT_LOW_VOLT's 14.0


@pytest.mark.parametrize("plant", ["rigid_body", "paper"])
def test_the_simulator_draws_on_the_pack_for_the_rotor_speeds_it_flies_and_the_flight_is_unchanged(plant):
    a, b = Simulator(VEHICLE, plant, 1 / 800), Simulator(VEHICLE, plant, 1 / 800)
    for sim in (a, b):
        sim.set_command([HOVER_W2 * 1.1] * 6)
    for _ in range(400):
        a.advance(2)
        a.discharge(1 / 400)
        b.advance(2)
    assert a.x == b.x                                   # the pack observes the physics, never changes it
    w2 = a.plant.rotor_speeds_sq(a.x, a.omega_sq_cmd)
    assert w2 == pytest.approx([HOVER_W2 * 1.1] * 6, rel=1e-3)     # rigid body: the lag has settled in 1 s
    assert a.battery.current_a == pytest.approx(a.battery.load(a.battery.power_w)[0], rel=1e-2)
    assert a.battery.consumed_as == pytest.approx(a.battery.current_a * 1.0, rel=0.05)


def test_a_small_pack_is_set_from_the_command_line_and_bad_tables_are_refused():
    v = apply_overrides(VEHICLE, ["battery.capacity_mah=100"], "vehicle")
    assert v.battery.capacity_mah == 100.0
    for bad in ("battery.capacity_mah=0", "battery.cells=0", "battery.soc_points=[0.0, 0.5]",
                "battery.figure_of_merit=1.5", "battery.cell_ocv_v=[4.2, 3.0, 3.1, 3.2, 3.3, 3.4, 3.5, 3.6, 3.7, "
                "3.8, 3.9, 4.0, 4.0, 4.0, 4.0, 4.0, 4.0, 4.0, 4.0, 4.0, 4.1]"):
        with pytest.raises(ConfigError):
            apply_overrides(VEHICLE, [bad], "vehicle")
