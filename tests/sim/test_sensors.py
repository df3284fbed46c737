"""The raw sensors (sim.sensors): each model's statistics with stated margins, the schedule's exact rates and
latencies in simulated time, reproducibility, the faults at their times, and the [sensors] parameters."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from hexlink.link.airframe import Home
from hexlink.link.config import ConfigError
from hexlink.link.kinematics import euler_to_quat, rotation_matrix
from sim.imu import STANDARD_G, Imu
from sim.params import BaroParams, GpsParams, ImuParams, MagParams, SensorParams, VehicleParams, load_vehicle
from sim.sensors.baro import BaroModel, BaroReading, isa_pressure, pressure_altitude
from sim.sensors.base import Truth
from sim.sensors.faults import SensorFaultError, SensorFaultSpec, parse_sensor_faults
from sim.sensors.gps import GpsModel, GpsReading, local_to_wgs84, radii_of_curvature
from sim.sensors.imu import ImuModel, ImuReading
from sim.sensors.mag import MagModel, MagReading, earth_field_nwu
from sim.sensors.suite import SensorSuite
from sim.simulator import Simulator

VEHICLE = load_vehicle()
HOME = VEHICLE.home
G = VEHICLE.body.gravity_mps2
HOVER = VEHICLE.hover_omega_radps
LEVEL = (1.0, 0.0, 0.0, 0.0)
QUIET_IMU = ImuParams(accel_noise_density_mps2_rthz=0.0, gyro_noise_density_radps_rthz=0.0, accel_bias_sigma_mps2=0.0,
                      gyro_bias_sigma_radps=0.0, accel_bias_walk_mps3_rthz=0.0, gyro_bias_walk_radps2_rthz=0.0,
                      accel_scale_sigma=0.0, gyro_scale_sigma=0.0, vibration_accel_mps2=0.0,
                      vibration_gyro_radps=0.0)


def truth(t: float, pos=(0.0, 0.0, 0.0), vel=(0.0, 0.0, 0.0), accel=(0.0, 0.0, 0.0), quat=LEVEL,
          rates=(0.0, 0.0, 0.0), rotors=None) -> Truth:
    return Truth(t, pos, vel, accel, quat, rates, rotors)


def run(suite: SensorSuite, seconds: float, dt: float = 1.0 / 800, **state) -> list[tuple[float, object]]:
    """(delivery time, reading) of every reading delivered over ``seconds`` of updates every ``dt``."""
    out = []
    for k in range(round(seconds / dt) + 1):
        t = k * dt
        out += [(t, r) for r in suite.update(truth(t, **state))]
    return out


def of_type(delivered, cls) -> list:
    return [r for _, r in delivered if isinstance(r, cls)]


# --- parameters ------------------------------------------------------------------------------------------------

def test_the_shipped_sensors_section_is_the_defaults_and_a_missing_one_gives_them(tmp_path):
    assert VEHICLE.sensors == SensorParams()
    path = tmp_path / "v.toml"
    path.write_text("[body]\nmass_kg = 1.83\n")
    assert load_vehicle(path).sensors == SensorParams()
    path.write_text("[sensors.gps]\nrate_hz = 10\n")
    v = load_vehicle(path)
    assert v.sensors.gps.rate_hz == 10.0 and v.sensors.gps.latency_s == 0.15 and v.sensors.imu == ImuParams()


@pytest.mark.parametrize("text, word", [
    ("[sensors]\nwhatever = 1\n", "whatever"),
    ("[sensors.sonar]\nrate_hz = 10\n", "sonar"),
    ("[sensors.gps]\nrate_hz = 50.0\n", "rate_hz"),
    ("[sensors.gps]\nlatency_s = -0.1\n", "latency_s"),
    ("[sensors.gps]\ncorrelation_time_s = 0.0\n", "correlation_time_s"),
    ("[sensors.imu]\nrate_hz = 0.0\n", "rate_hz"),
    ("[sensors.imu]\naccel_noise_density_mps2_rthz = -1e-3\n", "accel_noise_density"),
    ("[sensors.imu]\ngyro_range_radps = 0.0\n", "gyro_range_radps"),
    ("[sensors.imu]\nvibration_accel_mps2 = nan\n", "vibration_accel_mps2"),
    ("[sensors.mag]\ninclination_deg = 95.0\n", "inclination_deg"),
    ("[sensors.mag]\nintensity_T = 58000.0\n", "intensity_T"),
    ("[sensors.mag]\nhard_iron_T = [1e-6, 0.0]\n", "hard_iron_T"),
    ("[sensors.baro]\nground_effect_height_m = 0.0\n", "ground_effect_height_m"),
    ("[sensors]\nseed = 1.5\n", "seed"),
])
def test_bad_sensor_parameters_are_refused_by_name(tmp_path, text, word):
    path = tmp_path / "v.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_vehicle(path)
    assert word in str(info.value)


# --- the schedule ----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("dt", [1.0 / 800, 1.0 / 400])
def test_every_sensor_samples_exactly_on_its_grid_and_delivers_exactly_its_latency_later(dt):
    params = dataclasses.replace(SensorParams(), mag=dataclasses.replace(MagParams(), latency_s=0.01),
                                 baro=dataclasses.replace(BaroParams(), latency_s=0.02))
    suite = SensorSuite(params, HOME, G, HOVER)
    delivered = run(suite, 4.0, dt)
    for cls, p in ((ImuReading, params.imu), (MagReading, params.mag), (BaroReading, params.baro),
                   (GpsReading, params.gps)):
        got = [(t, r) for t, r in delivered if isinstance(r, cls)]
        times = [r.t_s for _, r in got]
        expected = [k / p.rate_hz for k in range(len(times))]
        assert len(times) == math.floor((4.0 - p.latency_s) * p.rate_hz + 1e-9) + 1
        assert max(abs(a - b) for a, b in zip(times, expected)) < 1e-9
        assert max(abs(t - r.t_s - p.latency_s) for t, r in got) < 1e-9, cls.__name__
    assert all(s["missed"] == 0 for s in suite.stats().values())


def test_gps_latency_is_exact_and_nothing_arrives_early():
    suite = SensorSuite(SensorParams(), HOME, G, HOVER)
    arrivals = [(t, r.t_s) for t, r in run(suite, 2.0) if isinstance(r, GpsReading)]
    assert [round(s, 9) for _, s in arrivals] == [0.0, 0.2, 0.4, 0.6, 0.8, 1.0, 1.2, 1.4, 1.6, 1.8]
    assert all(abs(t - s - 0.15) < 1e-9 for t, s in arrivals)
    assert suite.stats()["gps"]["in_flight"] == 1                     # the 2.0 s fix is still on its way


def test_updates_slower_than_a_sensor_sample_once_each_and_count_what_they_skip():
    suite = SensorSuite(SensorParams(), HOME, G, HOVER)
    delivered = run(suite, 1.0, dt=0.01)                               # 100 Hz updates, a 400 Hz IMU
    imu = of_type(delivered, ImuReading)
    assert len(imu) == 101 and suite.stats()["imu"]["missed"] == 300
    assert suite.stats()["mag"]["missed"] == 0


def test_in_the_order_they_fell_due_and_time_never_goes_back():
    suite = SensorSuite(SensorParams(), HOME, G, HOVER)
    delivered = run(suite, 0.5)
    dues = [(t, r.t_s) for t, r in delivered]
    assert dues == sorted(dues, key=lambda d: d[0])
    with pytest.raises(ValueError, match="went back"):
        suite.update(truth(0.1))


# --- reproducibility -------------------------------------------------------------------------------------------

def test_the_same_seed_gives_the_same_readings_bit_for_bit_and_another_seed_others():
    def readings(seed: int):
        params = dataclasses.replace(SensorParams(), seed=seed)
        suite = SensorSuite(params, HOME, G, HOVER)
        return run(suite, 1.0, rotors=(HOVER,) * 6, pos=(3.0, -2.0, 5.0), vel=(1.0, 0.5, -0.2))

    a, b, c = readings(7), readings(7), readings(8)
    assert a == b
    assert len(a) == len(c) and all(ra != rc for (_, ra), (_, rc) in zip(a, c))


def test_each_sensor_has_its_own_stream():
    """Changing one sensor's parameters leaves every other sensor's readings as they were."""
    base = run(SensorSuite(SensorParams(), HOME, G, HOVER), 1.0)
    params = dataclasses.replace(SensorParams(), imu=dataclasses.replace(ImuParams(), rate_hz=200.0))
    other = run(SensorSuite(params, HOME, G, HOVER), 1.0)
    for cls in (MagReading, BaroReading, GpsReading):
        assert of_type(base, cls) == of_type(other, cls)
    assert of_type(base, ImuReading) != of_type(other, ImuReading)


# --- IMU -------------------------------------------------------------------------------------------------------

def test_imu_white_noise_has_the_datasheet_density_over_the_nyquist_band():
    p = dataclasses.replace(QUIET_IMU, accel_noise_density_mps2_rthz=3.9e-3, gyro_noise_density_radps_rthz=8.7e-5)
    imu = ImuModel(p, G, HOVER, seed=3)
    n = 20000
    r = np.array([[*s.accel_mps2, *s.gyro_radps] for s in (imu.sample(truth(k / 400)) for k in range(n))])
    r[:, 2] += G                                                      # at rest the accelerometer reads -g on z
    sigma = np.array([3.9e-3] * 3 + [8.7e-5] * 3) * math.sqrt(400 / 2)
    # The sample standard deviation of 20000 normal draws is within 3 % of sigma (6 standard errors).
    assert np.all(np.abs(r.std(axis=0) / sigma - 1.0) < 0.03), r.std(axis=0) / sigma
    assert np.all(np.abs(r.mean(axis=0)) < 4 * sigma / math.sqrt(n))


def test_imu_bias_random_walk_grows_as_the_square_root_of_time():
    p = dataclasses.replace(QUIET_IMU, rate_hz=10.0, accel_bias_walk_mps3_rthz=1e-3, gyro_bias_walk_radps2_rthz=2e-5)
    imu = ImuModel(p, G, HOVER, seed=5)
    n = 20000                                                         # 2000 s at 10 Hz
    r = np.array([[*s.accel_mps2, *s.gyro_radps] for s in (imu.sample(truth(k / 10)) for k in range(n))])
    r[:, 2] += G
    walk = np.array([1e-3] * 3 + [2e-5] * 3)
    lags = (0.5, 2.0, 8.0)
    ratios = []
    for lag in lags:
        m = round(lag * 10)
        steps = (r[m::m] - r[:-m:m]) / walk                           # non-overlapping increments
        ratios.append(steps.std() / math.sqrt(lag))
    # 1500 increments of 8 s (6 axes): their spread is within 8 % of walk * sqrt(lag) (about 4 standard errors)
    assert all(abs(x - 1.0) < 0.08 for x in ratios), ratios
    slope = np.polyfit(np.log(lags), np.log([x * math.sqrt(lag) for x, lag in zip(ratios, lags)]), 1)[0]
    assert abs(slope - 0.5) < 0.06, slope


def test_imu_scale_error_and_turn_on_bias_are_drawn_once_with_their_spreads():
    p = dataclasses.replace(QUIET_IMU, accel_scale_sigma=0.002, accel_bias_sigma_mps2=0.05)
    scales, biases = [], []
    for seed in range(300):
        imu = ImuModel(p, G, HOVER, seed=seed)
        free_fall = imu.sample(truth(0.0, accel=(0.0, 0.0, -G))).accel_mps2     # reads the bias alone
        first = imu.sample(truth(0.0025, accel=(10.0, 0.0, -G))).accel_mps2
        later = imu.sample(truth(1.0, accel=(10.0, 0.0, -G))).accel_mps2
        assert first == later                                         # constant in time
        scales.append((first[0] - free_fall[0]) / 10.0 - 1.0)
        biases += list(free_fall)
    # 300 draws: the spread within 15 % (about 3.7 standard errors)
    assert abs(np.std(scales) / 0.002 - 1.0) < 0.15
    assert abs(np.std(biases) / 0.05 - 1.0) < 0.15


def test_imu_reads_the_specific_force_and_the_rates_in_frd():
    imu = ImuModel(QUIET_IMU, G, HOVER)
    level = imu.sample(truth(0.0, rates=(0.1, 0.2, 0.3)))
    assert level.accel_mps2 == pytest.approx((0.0, 0.0, -G), abs=1e-12)
    assert level.gyro_radps == pytest.approx((0.1, -0.2, -0.3), abs=1e-12)
    banked = imu.sample(truth(0.0025, quat=euler_to_quat(0.5, 0.0, 0.0)))      # right wing down, in both frames
    assert banked.accel_mps2 == pytest.approx((0.0, -G * math.sin(0.5), -G * math.cos(0.5)), abs=1e-12)


def test_imu_saturates_at_its_range_and_counts_it():
    imu = ImuModel(QUIET_IMU, G, HOVER)
    r = imu.sample(truth(0.0, accel=(30 * STANDARD_G, 0.0, 0.0), rates=(0.0, 0.0, 50.0)))
    assert r.accel_mps2[0] == 16 * STANDARD_G
    assert r.gyro_radps[2] == -34.9
    assert abs(r.accel_mps2[2] + G) < 1e-12 and imu.clipped == 2


def test_imu_vibration_is_at_the_rotor_frequency_and_grows_with_omega_squared():
    p = dataclasses.replace(QUIET_IMU, rate_hz=1000.0, vibration_accel_mps2=0.5)
    n = 4000

    def vib(omega: float, rotors=True) -> np.ndarray:
        imu = ImuModel(p, G, HOVER, seed=2)
        r = [imu.sample(truth(k / 1000, rotors=(omega,) * 6 if rotors else None)).accel_mps2[0] for k in range(n)]
        return np.array(r)

    hover, half = vib(HOVER), vib(HOVER / 2)
    assert np.all(vib(HOVER, rotors=False) == 0.0) and np.all(vib(0.0) == 0.0)
    assert hover.std() / half.std() == pytest.approx(4.0, rel=0.05)
    spectrum = np.abs(np.fft.rfft(hover))
    peak_hz = np.fft.rfftfreq(n, 1 / 1000)[spectrum.argmax()]
    assert abs(peak_hz - HOVER / (2 * math.pi)) <= 0.25                # one bin
    assert 0.1 < hover.std() < 0.5 * 6 / math.sqrt(2)                 # six rotors in phase at most


# --- magnetometer ----------------------------------------------------------------------------------------------

QUIET_MAG = dataclasses.replace(MagParams(), noise_T=0.0, hard_iron_T=(0.0, 0.0, 0.0))


@pytest.mark.parametrize("roll, pitch, yaw", [(0.0, 0.0, 0.0), (0.3, -0.2, 1.0), (-0.5, 0.4, -2.5)])
def test_mag_field_has_the_intensity_and_the_inclination_at_any_attitude(roll, pitch, yaw):
    mag = MagModel(QUIET_MAG)
    q = euler_to_quat(roll, pitch, yaw)
    b = mag.sample(truth(0.0, quat=q)).field_T
    assert math.sqrt(sum(v * v for v in b)) == pytest.approx(5.809e-5, rel=1e-12)
    # back to the world: R (FRD -> FLU) gives the field, whose angle below the horizontal is the inclination
    r = rotation_matrix(*q)
    flu = (b[0], -b[1], -b[2])
    world = [sum(r[3 * i + j] * flu[j] for j in range(3)) for i in range(3)]
    assert world == pytest.approx(list(earth_field_nwu(QUIET_MAG)), abs=1e-18)
    down = -world[2]
    assert math.degrees(math.asin(down / 5.809e-5)) == pytest.approx(-66.05, abs=1e-9)


@pytest.mark.parametrize("yaw_ned_deg", [0.0, 45.0, 170.0, -100.0])
def test_a_level_compass_heading_plus_the_declination_is_the_true_yaw(yaw_ned_deg):
    mag = MagModel(QUIET_MAG)
    q = euler_to_quat(0.0, 0.0, -math.radians(yaw_ned_deg))         # NWU yaw is minus NED yaw
    bx, by, _ = mag.sample(truth(0.0, quat=q)).field_T
    heading = math.degrees(-math.atan2(by, bx)) + 12.67
    assert (heading - yaw_ned_deg + 180.0) % 360.0 - 180.0 == pytest.approx(0.0, abs=1e-9)


def test_mag_noise_and_hard_iron():
    mag = MagModel(MagParams(), seed=4)
    clean = MagModel(QUIET_MAG).sample(truth(0.0)).field_T
    r = np.array([mag.sample(truth(k / 100)).field_T for k in range(10000)]) - np.array(clean)
    assert r.mean(axis=0) == pytest.approx([3.0e-6, -1.5e-6, 4.0e-6], abs=4 * 3e-7 / 100)
    assert np.all(np.abs(r.std(axis=0) / 3e-7 - 1.0) < 0.04)


# --- barometer -------------------------------------------------------------------------------------------------

def test_isa_pressure_and_its_inverse():
    assert isa_pressure(0.0) == 101325.0
    assert isa_pressure(11000.0) == pytest.approx(22632.1, abs=0.5)    # the standard atmosphere's table
    assert isa_pressure(1000.0) == pytest.approx(89874.6, abs=0.5)
    for h in (-100.0, 0.0, 584.0, 3000.0):
        assert pressure_altitude(isa_pressure(h)) == pytest.approx(h, abs=1e-8)


def test_baro_noise_is_a_tenth_of_a_metre_around_the_true_altitude():
    baro = BaroModel(dataclasses.replace(BaroParams(), drift_m_rthz=0.0), HOME.altitude_amsl_m, HOVER, seed=1)
    h = np.array([pressure_altitude(baro.sample(truth(k / 50, pos=(0.0, 0.0, 12.0))).pressure_pa)
                  for k in range(20000)])
    assert abs(h.mean() - (HOME.altitude_amsl_m + 12.0)) < 4 * 0.1 / math.sqrt(20000)
    assert abs(h.std() / 0.1 - 1.0) < 0.03


def test_baro_drift_grows_as_the_square_root_of_time():
    p = dataclasses.replace(BaroParams(), noise_m=0.0, drift_m_rthz=0.01)
    baro = BaroModel(p, HOME.altitude_amsl_m, HOVER, seed=9)
    h = np.array([pressure_altitude(baro.sample(truth(k / 10)).pressure_pa) for k in range(50000)])
    for lag in (1.0, 10.0):                                           # 500 increments of 10 s: within 4 standard
        m = round(lag * 10)                                           # errors of drift * sqrt(lag)
        steps = h[m::m] - h[:-m:m]
        assert abs(steps.std() / (0.01 * math.sqrt(lag)) - 1.0) < 0.13, lag


def test_baro_ground_effect_reads_low_near_the_ground_with_the_rotors_turning():
    quiet = dataclasses.replace(BaroParams(), noise_m=0.0, drift_m_rthz=0.0)

    def error(z: float, rotors) -> float:
        baro = BaroModel(quiet, HOME.altitude_amsl_m, HOVER)
        return pressure_altitude(baro.sample(truth(0.0, pos=(0.0, 0.0, z), rotors=rotors)).pressure_pa) - \
            (HOME.altitude_amsl_m + z)

    hover = (HOVER,) * 6
    assert error(0.0, hover) == pytest.approx(-0.53, abs=0.02)        # 6 Pa at about 11.2 Pa/m
    assert error(0.0, hover) < error(0.5, hover) < 0.0
    assert error(0.5, hover) == pytest.approx(error(0.0, hover) / 2, rel=0.01)
    assert abs(error(1.5, hover)) < 1e-6 and abs(error(0.0, None)) < 1e-6 and abs(error(0.0, (0.0,) * 6)) < 1e-6


# --- GPS -------------------------------------------------------------------------------------------------------

def test_local_to_wgs84_keeps_distances_on_the_ellipsoid():
    """Checked against the ellipsoid's own geometry: the ECEF chord between home and the point."""
    def ecef(lat, lon, h):
        n = radii_of_curvature(lat)[1]
        la, lo = math.radians(lat), math.radians(lon)
        e2 = 6.69437999014e-3
        return np.array([(n + h) * math.cos(la) * math.cos(lo), (n + h) * math.cos(la) * math.sin(lo),
                         (n * (1 - e2) + h) * math.sin(la)])

    assert local_to_wgs84(HOME, 0.0, 0.0, 0.0) == (HOME.latitude_deg, HOME.longitude_deg, HOME.altitude_amsl_m)
    origin = ecef(HOME.latitude_deg, HOME.longitude_deg, HOME.altitude_amsl_m)
    for x, y, margin in ((1000.0, 0.0, 2e-3), (0.0, -1000.0, 2e-3), (0.0, 1000.0, 2e-3), (-700.0, 700.0, 0.03)):
        lat, lon, alt = local_to_wgs84(HOME, x, y, 0.0)
        assert alt == HOME.altitude_amsl_m
        assert np.linalg.norm(ecef(lat, lon, alt) - origin) == pytest.approx(math.hypot(x, y), abs=margin)
    lat, lon, _ = local_to_wgs84(HOME, 100.0, 100.0, 0.0)
    assert lat > HOME.latitude_deg and lon < HOME.longitude_deg        # north is +x, west is +y
    assert local_to_wgs84(Home(0.0, 179.9999, 0.0), 0.0, -100.0, 0.0)[1] < -179.99    # wraps at 180


def test_gps_error_is_gauss_markov_with_its_spread_and_correlation_time():
    p = dataclasses.replace(GpsParams(), correlation_time_s=1.0, eph_m=0.8, epv_m=1.2)
    gps = GpsModel(p, HOME, seed=11)
    m, n = radii_of_curvature(HOME.latitude_deg)
    h0 = HOME.altitude_amsl_m
    rows = []
    for k in range(30000):                                             # 6000 s at 5 Hz: 6000 correlation times
        r = gps.sample(truth(k / 5, vel=(1.0, 2.0, 3.0)))
        rows.append((math.radians(r.latitude_deg - HOME.latitude_deg) * (m + h0),
                     -math.radians(r.longitude_deg - HOME.longitude_deg) * (n + h0) * math.cos(
                         math.radians(HOME.latitude_deg)), r.altitude_amsl_m - h0, *r.velocity_ned_mps))
    e = np.array(rows)
    sigma = np.array([0.8 / math.sqrt(2)] * 2 + [1.2])
    # about 3000 independent stretches: the spread within 7 % and the autocorrelation within 0.05 of exp(-L / tau)
    assert np.all(np.abs(e[:, :3].std(axis=0) / sigma - 1.0) < 0.07), e[:, :3].std(axis=0) / sigma
    for lag in (1, 5, 10):
        for axis in range(3):
            x = e[:, axis] - e[:, axis].mean()
            rho = (x[lag:] * x[:-lag]).mean() / x.var()
            assert abs(rho - math.exp(-lag / 5)) < 0.05, (lag, axis, rho)
    v = e[:, 3:] - np.array([1.0, -2.0, -3.0])                         # NED of the NWU velocity
    assert np.all(np.abs(v.mean(axis=0)) < 0.005) and np.all(np.abs(v.std(axis=0) / 0.1 - 1.0) < 0.03)
    assert abs((v[1:, 0] * v[:-1, 0]).mean() / v[:, 0].var()) < 0.03  # white


def test_gps_reports_a_3d_fix_with_its_accuracy_and_satellites():
    r = GpsModel(GpsParams(), HOME).sample(truth(0.0))
    assert (r.fix_type, r.satellites, r.eph_m, r.epv_m, r.has_fix) == (3, 12, 0.8, 1.2, True)


# --- faults ----------------------------------------------------------------------------------------------------

def paired(faults: str, seconds: float = 3.0, **state):
    """The readings of the same suite with and without the faults (same seed): the faults' effect alone."""
    f = parse_sensor_faults(faults)
    clean = run(SensorSuite(SensorParams(), HOME, G, HOVER), seconds, **state)
    hit = run(SensorSuite(SensorParams(), HOME, G, HOVER, f), seconds, **state)
    return clean, hit


def test_gps_lost_takes_the_fix_away_exactly_in_its_window():
    clean, hit = paired("gps_lost@1-2")
    for a, b in zip(of_type(clean, GpsReading), of_type(hit, GpsReading)):
        if 1.0 <= a.t_s < 2.0 - 1e-9:
            assert (b.fix_type, b.satellites, b.has_fix) == (1, 0, False) and math.isnan(b.latitude_deg)
        else:
            assert a == b
    assert [r.t_s for r in of_type(hit, GpsReading) if not r.has_fix] == pytest.approx([1.0, 1.2, 1.4, 1.6, 1.8])


def test_gps_glitch_jumps_the_position_by_its_offset_at_its_time():
    clean, hit = paired("gps_glitch@1.2=20")
    m = radii_of_curvature(HOME.latitude_deg)[0] + HOME.altitude_amsl_m
    jumps = [(b.t_s, math.radians(b.latitude_deg - a.latitude_deg) * m, b.longitude_deg - a.longitude_deg,
              b.velocity_ned_mps == a.velocity_ned_mps)
             for a, b in zip(of_type(clean, GpsReading), of_type(hit, GpsReading))]
    for t, north, east, same_velocity in jumps:
        assert north == pytest.approx(20.0 if t >= 1.2 - 1e-9 else 0.0, abs=1e-6) and east == 0.0 and same_velocity
    assert any(t == pytest.approx(1.0) for t, *_ in jumps) and any(t == pytest.approx(1.2) for t, *_ in jumps)


def test_mag_stuck_repeats_the_last_reading_and_mag_offset_adds_its_own():
    clean, hit = paired("mag_stuck@1-1.5,mag_offset@2=2e-5:0:-1e-5")
    for a, b in zip(of_type(clean, MagReading), of_type(hit, MagReading)):
        if 1.0 - 1e-9 <= a.t_s < 1.5 - 1e-9:
            assert b.field_T == [r for r in of_type(clean, MagReading) if r.t_s < 1.0 - 1e-9][-1].field_T
        elif a.t_s >= 2.0 - 1e-9:
            assert np.subtract(b.field_T, a.field_T) == pytest.approx([2e-5, 0.0, -1e-5], abs=1e-18)
        else:
            assert a == b


def test_imu_noise_x_scales_the_white_noise_and_a_bias_step_adds_at_its_time():
    quiet_but_white = dataclasses.replace(QUIET_IMU, accel_noise_density_mps2_rthz=3.9e-3,
                                          gyro_noise_density_radps_rthz=8.7e-5)
    faults = parse_sensor_faults("imu_noise_x@0.5-1=10,imu_bias_step@1.5=0.5:0:0:0:0:0.01")
    clean, hit = ImuModel(quiet_but_white, G, HOVER, 1), ImuModel(quiet_but_white, G, HOVER, 1, faults)
    for k in range(800):
        t = k / 400
        a, b = clean.sample(truth(t)), hit.sample(truth(t))
        da = np.subtract((*b.accel_mps2, *b.gyro_radps), (*a.accel_mps2, *a.gyro_radps))
        if 0.5 <= t < 1.0:
            white = np.subtract((*a.accel_mps2, *a.gyro_radps), (0.0, 0.0, -G, 0.0, 0.0, 0.0))
            assert da == pytest.approx(9.0 * white, rel=1e-9, abs=1e-15)
        elif t >= 1.5:
            assert da == pytest.approx([0.5, 0.0, 0.0, 0.0, 0.0, 0.01], abs=1e-12)
        else:
            assert np.all(da == 0.0)


def test_baro_frozen_repeats_the_last_reading_in_its_window():
    clean, hit = paired("baro_frozen@1-2", pos=(0.0, 0.0, 3.0))
    before = [r for r in of_type(clean, BaroReading) if r.t_s < 1.0 - 1e-9][-1]
    for a, b in zip(of_type(clean, BaroReading), of_type(hit, BaroReading)):
        if 1.0 - 1e-9 <= a.t_s < 2.0 - 1e-9:
            assert (b.pressure_pa, b.temperature_k, b.t_s) == (before.pressure_pa, before.temperature_k, a.t_s)
        else:
            assert a == b


def test_fault_strings_and_tables_give_the_same_spec_and_read_back():
    text = "gps_lost@30-40,gps_glitch@50=20,gps_glitch@60-61=1:2:3,mag_stuck@5,mag_offset@10-20=2e-5:0:0," \
           "imu_noise_x@5-15=10,imu_bias_step@20=0.5:0:0,baro_frozen@70s-80s"
    spec = parse_sensor_faults(text)
    assert parse_sensor_faults(spec.describe()) == spec
    table = {"gps_lost": [{"t_start_s": 30, "t_end_s": 40}],
             "gps_glitch": [{"t_start_s": 50, "offset_m": [20, 0, 0]},
                            {"t_start_s": 60, "t_end_s": 61, "offset_m": [1, 2, 3]}],
             "mag_stuck": [{"t_start_s": 5}],
             "mag_offset": [{"t_start_s": 10, "t_end_s": 20, "offset_T": [2e-5, 0, 0]}],
             "imu_noise_x": [{"t_start_s": 5, "t_end_s": 15, "factor": 10}],
             "imu_bias_step": [{"t_start_s": 20, "accel_mps2": [0.5, 0, 0]}],
             "baro_frozen": [{"t_start_s": 70, "t_end_s": 80}]}
    assert SensorFaultSpec.from_dict(table) == spec
    assert parse_sensor_faults("").empty and parse_sensor_faults(" , ").empty


@pytest.mark.parametrize("text, words", [
    ("gps_jam@10", "unknown kind 'gps_jam'"),
    ("gps_lost", "expected gps_lost@T1"),
    ("gps_lost@soon", "not a time"),
    ("gps_lost@-5", "'' is not a time in seconds (>= 0)"),
    ("gps_lost@20-10", "t_end_s must be after"),
    ("gps_lost@10=3", "takes no value"),
    ("gps_glitch@10", "gps_glitch=N"),
    ("gps_glitch@10=1:2", "gps_glitch=N"),
    ("gps_glitch@10=inf", "finite"),
    ("mag_offset@10=1:2:3", "tesla"),
    ("imu_noise_x@10=-2", "factor"),
    ("imu_noise_x@10=x", "'x' is not a number"),
    ("imu_bias_step@10=1:2:3:4", "imu_bias_step=AX"),
    ("baro_frozen@10=", "'' is not a number"),
])
def test_bad_fault_strings_are_refused_clearly(text, words):
    with pytest.raises(SensorFaultError) as info:
        parse_sensor_faults(text)
    assert words in str(info.value) and isinstance(info.value, ConfigError)


@pytest.mark.parametrize("table, words", [
    ({"gps_jam": []}, "gps_jam"),
    ({"gps_glitch": [{"offset_m": [1, 0, 0]}]}, "t_start_s"),
    ({"gps_glitch": [{"t_start_s": 1, "offset_m": [1, 0]}]}, "offset_m"),
    ({"imu_noise_x": [{"t_start_s": 1, "factor": "big"}]}, "factor"),
    ({"baro_frozen": {"t_start_s": 1}}, "baro_frozen"),
    ("gps_lost@1", "table"),
])
def test_bad_fault_tables_are_refused_by_key(table, words):
    with pytest.raises(SensorFaultError) as info:
        SensorFaultSpec.from_dict(table)
    assert words in str(info.value)


# --- on the simulator ------------------------------------------------------------------------------------------

def test_on_the_simulator_at_rest_the_suite_reads_gravity_home_and_leaves_the_flight_alone():
    sim, twin = Simulator(VEHICLE, physics_dt=1 / 800), Simulator(VEHICLE, physics_dt=1 / 800)
    suite = SensorSuite.of(VEHICLE)
    got = []
    for _ in range(800):
        v0 = sim.velocity()
        sim.advance(1)
        twin.advance(1)
        got += suite.update(Truth.of(sim, v0, sim.dt))
    assert sim.x == twin.x and sim.t == twin.t == 1.0
    accel = np.array([r.accel_mps2 for r in got if isinstance(r, ImuReading)])
    assert len(accel) == 401 and np.abs(accel.mean(axis=0) - [0.0, 0.0, -G]).max() < 0.3
    fix = [r for r in got if isinstance(r, GpsReading)][0]
    assert abs(fix.latitude_deg - HOME.latitude_deg) < 1e-4 and abs(fix.altitude_amsl_m - HOME.altitude_amsl_m) < 6
    assert abs(pressure_altitude([r for r in got if isinstance(r, BaroReading)][0].pressure_pa) - 584.0) < 0.5


def test_the_vehicle_carries_its_sensors_and_the_suite_uses_them():
    v = dataclasses.replace(VehicleParams(), sensors=dataclasses.replace(SensorParams(), gps=GpsParams(rate_hz=10.0)))
    suite = SensorSuite.of(v)
    assert [round(r.t_s, 9) for r in of_type(run(suite, 0.5), GpsReading)] == [0.0, 0.1, 0.2, 0.3]


def test_the_truth_of_a_climbing_simulator_gives_the_specific_force_of_sim_imu():
    sim = Simulator(VEHICLE, physics_dt=1 / 800)
    params = dataclasses.replace(SensorParams(), imu=dataclasses.replace(QUIET_IMU, rate_hz=800.0))
    suite, law = SensorSuite(params, HOME, G, HOVER), Imu(G, None, math.inf)
    sim.set_command([1.3 * HOVER ** 2] * 6)
    for _ in range(400):
        v0 = sim.velocity()
        sim.advance(1)
        truth_now = Truth.of(sim, v0, sim.dt)
        (imu,) = [r for r in suite.update(truth_now) if isinstance(r, ImuReading)]
        assert imu.accel_mps2 == law.step_reading(v0, sim.velocity(), sim.dt, sim.quaternion())
        assert truth_now.rotor_radps == pytest.approx([math.sqrt(w) for w in sim.plant.rotor_speeds_sq(
            sim.x, sim.omega_sq_cmd)], rel=1e-12)
    assert sim.velocity()[2] > 0.5 and imu.accel_mps2[2] < -G - 1.0          # climbing: more than g, upwards
