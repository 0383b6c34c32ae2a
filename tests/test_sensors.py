"""Sensor models against their datasheet parameters and physics."""

import math

import numpy as np
import pytest

from zuav.models.effects import FAULT_DIMS, Effects, FaultState
from zuav.models.frames import GeodeticOrigin, euler_to_rotation, rotation_matrices
from zuav.models.noise import NoiseBank, turn_on_draw
from zuav.models.sensors.base import Truth
from zuav.models.sensors.baro import Barometer, BaroParams, isa_altitude, isa_pressure
from zuav.models.sensors.gnss import GnssFix, GnssParams, GnssReceiver, code_noise_m, receiver_params
from zuav.models.sensors.imu import Imu, ImuParams
from zuav.models.sensors.mag import MagParams, Magnetometer, earth_field_enu
from zuav.models.sensors.rangefinder import FlowParams, OpticalFlow, Rangefinder, RangefinderParams

ORIGIN = GeodeticOrigin(47.397742, 8.545594, 489.4)


def faults(n: int, sensor: str) -> FaultState:
    return FaultState(n, FAULT_DIMS[sensor], [np.random.default_rng(i) for i in range(n)])


def truth(n: int = 1, pos=None, vel=None, rot=None, rates=None, force=None, t: float = 0.0, dt: float = 0.004) -> Truth:
    z = np.zeros((n, 3))
    return Truth(t, dt, z.copy() if pos is None else np.asarray(pos, float), z.copy() if vel is None else np.asarray(vel, float),
                 np.tile(np.eye(3), (n, 1, 1)) if rot is None else rot, z.copy() if rates is None else np.asarray(rates, float),
                 z.copy() if force is None else np.asarray(force, float))


def test_imu_white_noise_matches_density_and_bias_walks():
    p = ImuParams()
    n = 400
    imu = Imu(p, NoiseBank(1, range(1, n + 1), 1, 12), turn_on_draw(1, range(1, n + 1), 7, 6), faults(n, "imu"))
    b0 = imu.gyro_bias.copy()
    dt = 0.004
    samples = []
    none = Effects.none(n)
    for _ in range(250):
        r = imu.measure(truth(n, dt=dt), none)
        samples.append(r.gyro - imu.gyro_bias)
    samples = np.array(samples)
    assert samples.std() == pytest.approx(p.gyro_noise_density / math.sqrt(dt), rel=0.05)
    drift = imu.gyro_bias - b0
    assert drift.std() == pytest.approx(p.gyro_random_walk * math.sqrt(1.0), rel=0.1)
    assert np.abs(b0).std() > 0.5 * p.gyro_turn_on_bias_sigma


def test_imu_saturates_at_its_range_and_ideal_imu_is_exact():
    imu = Imu(ImuParams.ideal(), NoiseBank(1, [1], 1, 12), np.zeros((1, 6)), faults(1, "imu"))
    r = imu.measure(truth(rates=[[100.0, 0.1, 0.0]], force=[[0.0, 0.0, 500.0]]), Effects.none(1))
    assert r.gyro[0, 0] == pytest.approx(ImuParams().gyro_range)
    assert r.gyro[0, 1] == 0.1
    assert r.accel[0, 2] == pytest.approx(18 * 9.80665)


def test_isa_pressure_at_known_altitudes():
    assert isa_pressure(np.array(0.0)) == pytest.approx(101325.0)
    assert isa_pressure(np.array(1000.0)) == pytest.approx(89874.6, rel=1e-4)  # ISO 2533 table
    assert isa_altitude(isa_pressure(np.array(1234.5))) == pytest.approx(1234.5)


def test_barometer_reports_pressure_altitude_with_datasheet_noise():
    baro = Barometer(BaroParams(), NoiseBank(2, range(1, 2001), 3, 1), 489.4, faults(2000, "baro"))
    pos = np.zeros((2000, 3))
    pos[:, 2] = 10.0
    r = baro.measure(truth(2000, pos=pos), Effects.none(2000))
    p, alt = r.pressure_pa, r.pressure_alt_m
    assert alt.mean() == pytest.approx(499.4, abs=0.02)
    assert (p - isa_pressure(np.array(499.4))).std() == pytest.approx(1.2, rel=0.1)


def test_magnetometer_points_north_and_down_in_body_axes_when_level_facing_north():
    field = earth_field_enu(0.0, 60.0, 50e-6)
    mag = Magnetometer(MagParams.ideal(), NoiseBank(1, [1], 4, 3), field, faults(1, "mag"))
    rot = rotation_matrices(np.array([[0.0, 0.0, math.pi / 2]]))  # nose to north
    body = mag.measure(truth(rot=rot), Effects.none(1)).field_flu[0]
    assert body[0] == pytest.approx(25e-6)  # forward = north
    assert body[1] == pytest.approx(0.0, abs=1e-12)
    assert body[2] == pytest.approx(-50e-6 * math.sin(math.radians(60)))


def test_gnss_round_trips_position_and_reports_ned_velocity():
    rx = GnssReceiver(GnssParams.ideal(), NoiseBank(1, [1, 2], 2, 6), ORIGIN, 2, faults(2, "gnss"))
    pos = np.array([[100.0, -50.0, 20.0], [0.0, 0.0, 0.0]])
    vel = np.array([[1.0, 2.0, 3.0], [0.0, 0.0, 0.0]])
    fix = rx.measure(truth(2, pos=pos, vel=vel), Effects.none(2))
    back = ORIGIN.geodetic_to_enu(fix.lat_deg, fix.lon_deg, fix.alt_m)
    assert np.abs(back - pos).max() < 1e-6
    assert fix.vel_ned[0] == pytest.approx([2.0, 1.0, -3.0])
    assert fix.lat_deg[1] == pytest.approx(47.397742) and fix.alt_m[1] == pytest.approx(489.4)
    assert np.all(fix.fix_type == 3) and np.all(fix.satellites_used == 12)
    assert np.all(fix.hdop < 1.5)


def test_gnss_noise_matches_its_reported_accuracy():
    n = 3000
    rx = GnssReceiver(GnssParams(), NoiseBank(5, range(1, n + 1), 2, 6), ORIGIN, n, faults(n, "gnss"))
    fix = rx.measure(truth(n), Effects.none(n))
    enu = ORIGIN.geodetic_to_enu(fix.lat_deg, fix.lon_deg, fix.alt_m)
    assert enu[:, 0].std() == pytest.approx(fix.eph_m[0], rel=0.06)
    assert enu[:, 2].std() == pytest.approx(fix.epv_m[0], rel=0.06)


def test_gnss_jamming_drops_weak_satellites_first_then_the_fix_and_reacquires_with_hysteresis():
    rx = GnssReceiver(GnssParams(), NoiseBank(1, [1], 2, 6), ORIGIN, 1, faults(1, "gnss"))

    def jam(power_dbm=None):
        eff = Effects.none(1)
        if power_dbm is not None:
            eff.gnss_jam_power_dbm[:] = power_dbm
        return eff

    clean = rx.measure(truth(), jam())
    moderate = rx.measure(truth(), jam(-95.0))
    assert 0 < moderate.satellites_used[0] < clean.satellites_used[0]
    lost = ~rx.tracked[0]
    assert rx.cn0_nominal[lost].max() < rx.cn0_nominal[~lost].min()  # low-elevation ones first
    assert moderate.eph_m[0] > clean.eph_m[0]
    jammed = rx.measure(truth(), jam(-80.0))
    assert jammed.fix_type[0] == 0 and jammed.satellites_used[0] == 0 and jammed.eph_m[0] > 100
    # between the tracking and the acquisition threshold nothing is re-acquired
    partial = rx.measure(truth(), jam(-93.0))
    assert partial.satellites_used[0] == 0
    fresh = GnssReceiver(GnssParams(), NoiseBank(1, [1], 2, 6), ORIGIN, 1, faults(1, "gnss"))
    assert fresh.measure(truth(), jam(-93.0)).satellites_used[0] > 0
    again = rx.measure(truth(), jam())
    assert again.satellites_used[0] == clean.satellites_used[0] and again.fix_type[0] == 3


def test_code_noise_follows_the_dll_jitter_table():
    # ../shared/reference/attacks-remoteid.md §1.4: 45 dB-Hz -> 0.82 m, 30 dB-Hz -> 4.79 m
    assert code_noise_m(45.0) == pytest.approx(0.82, abs=0.02)
    assert code_noise_m(30.0) == pytest.approx(4.79, abs=0.05)


def test_rangefinder_measures_slant_range_and_flags_out_of_range():
    rf = Rangefinder(RangefinderParams.ideal(), NoiseBank(1, [1, 2, 3], 5, 1), faults(3, "range"))
    rot = rotation_matrices(np.array([[0.2, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]))
    r = rf.measure(truth(3, pos=[[0, 0, 5.0], [0, 0, 20.0], [0, 0, 0.0]], rot=rot), Effects.none(3))
    d, valid = r.distance_m, r.valid
    assert d[0] == pytest.approx(5.0 / math.cos(0.2))
    assert valid.tolist() == [True, False, False]


def test_optical_flow_is_body_velocity_over_distance():
    of = OpticalFlow(FlowParams.ideal(), NoiseBank(1, [1], 6, 2), faults(1, "flow"))
    rot = rotation_matrices(np.array([[0.0, 0.0, math.pi / 2]]))  # facing north
    r = of.measure(truth(pos=[[0, 0, 2.0]], vel=[[0.0, 1.0, 0.0]], rot=rot), Effects.none(1))
    assert r.flow_rad_s[0] == pytest.approx([0.5, 0.0]) and r.quality[0] == 255


def test_noise_streams_do_not_depend_on_the_other_vehicles_in_the_batch():
    alone = NoiseBank(7, [3], 1, 4, chunk=8)
    crowd = NoiseBank(7, [1, 2, 3, 4], 1, 4, chunk=8)
    for _ in range(20):
        assert np.array_equal(alone.draw()[0], crowd.draw()[2])


def test_geodetic_conversions_match_pymap3d():
    pymap3d = pytest.importorskip("pymap3d")
    rng = np.random.default_rng(4)
    for lat0, lon0, h0 in [(47.397742, 8.545594, 489.4), (-33.9, 151.2, 20.0), (78.2, 15.6, 5.0), (0.0, -179.9, 0.0)]:
        origin = GeodeticOrigin(lat0, lon0, h0)
        enu = rng.normal(size=(500, 3)) * [2000.0, 2000.0, 300.0]
        lat, lon, alt = origin.enu_to_geodetic(enu)
        rl, rn, ra = pymap3d.enu2geodetic(enu[:, 0], enu[:, 1], enu[:, 2], lat0, lon0, h0)
        assert np.abs(lat - rl).max() < 1e-9 and np.abs(((lon - rn + 180) % 360) - 180).max() < 1e-9
        assert np.abs(alt - ra).max() < 1e-4
        back = origin.geodetic_to_enu(lat, lon, alt)
        assert np.abs(back - enu).max() < 1e-4


def test_gnss_errors_are_gauss_markov_with_px4s_correlation_and_keep_their_reported_sigma():
    from zuav.models.sensors.gnss import PX4_POS_TAU_S, PX4_VEL_TAU_S

    n, p = 2000, GnssParams(pos_error_tau_s=PX4_POS_TAU_S, vel_error_tau_s=PX4_VEL_TAU_S)
    rx = GnssReceiver(p, NoiseBank(9, range(1, n + 1), 2, 6), ORIGIN, n, faults(n, "gnss"))
    errs = []
    for _ in range(30):
        fix = rx.measure(truth(n), Effects.none(n))
        errs.append(ORIGIN.geodetic_to_enu(fix.lat_deg, fix.lon_deg, fix.alt_m)[:, 0])
    e = np.array(errs)  # (epochs, vehicles)
    assert e.std() == pytest.approx(fix.eph_m[0], rel=0.05)  # stationary: the reported accuracy holds
    lag1 = np.mean(e[1:] * e[:-1]) / np.mean(e * e)
    assert lag1 == pytest.approx(math.exp(-1.0 / p.rate_hz / p.pos_error_tau_s), abs=0.03)  # PX4's 0.76 at 8 Hz


def test_barometer_offset_is_drawn_per_vehicle_at_power_on_from_the_datasheet_accuracy():
    n = 4000
    p = BaroParams(pressure_noise_pa=0.0)
    baro = Barometer(p, NoiseBank(2, range(1, n + 1), 3, 2), 489.4, faults(n, "baro"),
                     turn_on_draw(2, range(1, n + 1), 8, 2))
    r1 = baro.measure(truth(n), Effects.none(n))
    r2 = baro.measure(truth(n), Effects.none(n))
    offset = r1.pressure_pa - isa_pressure(np.array(489.4))
    assert offset.std() == pytest.approx(p.offset_sigma_pa, rel=0.05)
    assert np.array_equal(r1.pressure_pa, r2.pressure_pa)  # fixed over the flight (no drift by default)


@pytest.mark.parametrize("params", [GnssParams(), receiver_params("ublox-m8", GnssParams(capture="per-satellite")),
                                    GnssParams(pos_error_tau_s=0.456, vel_error_tau_s=0.203)],
                         ids=["default", "ublox-per-satellite", "correlated"])
def test_the_gnss_steady_epoch_gives_the_fixes_of_the_general_path(params):
    """GnssReceiver.measure's short path (nothing acts on the receiver and it tracks every satellite it
    can) against its general path, on the same noise, through clean epochs, jamming that drops satellites
    and the fix, reacquisition, spoofing and a fault: every field of every fix the same to the bit, and the
    short path taken on the clean epochs once the receiver tracks its full set again."""
    n = 3
    fast = GnssReceiver(params, NoiseBank(4, range(1, n + 1), 2, 6), ORIGIN, n,
                        FaultState(n, FAULT_DIMS["gnss"], [np.random.default_rng(i) for i in range(n)], tracking=False))
    ref = GnssReceiver(params, NoiseBank(4, range(1, n + 1), 2, 6), ORIGIN, n,
                       FaultState(n, FAULT_DIMS["gnss"], [np.random.default_rng(i) for i in range(n)], tracking=False))
    steady_calls = []
    real = fast._steady_epoch
    fast._steady_epoch = lambda k: steady_calls.append(k) or real(k)
    pos = np.array([[0.0, 0.0, 10.0], [50.0, -20.0, 30.0], [-5.0, 7.0, 2.0]])
    vel = np.array([[1.0, 0.0, 0.0], [0.0, 2.0, -0.5], [0.3, 0.3, 0.0]])

    def effects(epoch):
        eff = Effects.none(n)
        if 10 <= epoch < 14:  # moderate, then fix-killing jamming on vehicle 1
            eff.gnss_jam_power_dbm[1] = -95.0 if epoch < 12 else -80.0
        if 20 <= epoch < 30:  # a spoofer over vehicles 0 and 2
            eff.gnss_spoof_power_dbm[[0, 2]] = -100.0
            eff.gnss_spoof_pos_offset_enu[0] = [5.0, 0.0, 0.0]
            eff.gnss_spoof_time_offset_s[2] = 2.0
        if 35 <= epoch < 38:
            eff.set_fault("gnss", 2, "offset", value=[1.0, 2.0, 3.0, 0.0, 0.0, 0.0])
        return eff

    clean = []
    for epoch in range(60):
        tr = truth(n, pos=pos + epoch * 0.1 * vel, vel=vel, t=epoch * 0.1)
        eff = effects(epoch)
        ref._tracked_full = False  # the reference always takes the general path
        before = len(steady_calls)
        a, b = fast.measure(tr, eff), ref.measure(tr, eff)
        if len(steady_calls) > before:
            clean.append(epoch)
        for name in GnssFix.__dataclass_fields__:
            x, y = getattr(a, name), getattr(b, name)
            assert x.dtype == y.dtype and np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), (epoch, name)
        assert np.array_equal(fast.tracked, ref.tracked) and np.array_equal(fast.lost_t, ref.lost_t), epoch
    assert clean[:10] == list(range(10))  # before anything acts
    # after the jamming and the spoofing, every clean epoch once the receiver has its satellites back (the
    # first epoch after the jamming reacquires what the textbook receiver lost; the u-blox one loses none);
    # none from a fault on: a sensor that had one keeps passing its samples through FaultState.apply
    assert set(range(15, 20)) | set(range(30, 35)) <= set(clean)
    assert not set(clean) & (set(range(10, 14)) | set(range(20, 30)) | set(range(35, 60)))


def test_counter_normals_are_standard_normal_and_each_draw_depends_on_its_coordinates_alone():
    """zuav.models.noise.counter_normals (the attackers' tracker noise): a target's draw at a step is the same
    whichever other targets are drawn with it and in whatever order; over many keys the draws are standard
    normal (Kolmogorov-Smirnov, mean and variance within their sampling error) and uncorrelated between
    components, neighbouring rows and successive counters; the compiled mixer is the Python one."""
    from scipy import stats

    from zuav.models.noise import _mix, _mix_int, counter_normals

    for h, w in [(0, 0), (123, 2**63 - 1), (2**64 - 1, 5), (0x9E3779B97F4A7C15, 2**32)]:
        assert _mix_int(h, w) == int(_mix(np.uint64(h), np.uint64(w)))
    key = [7, 123456789]
    a = counter_normals(key, [3, 9, 5, 200], 41, 3)
    b = counter_normals(key, [5, 3], 41, 3)
    assert np.array_equal(a[2], b[0]) and np.array_equal(a[0], b[1])
    assert not np.array_equal(counter_normals(key, [3], 42, 3), a[:1])  # another step, another draw
    assert not np.array_equal(counter_normals([8, 123456789], [3], 41, 3), a[:1])  # another key
    assert counter_normals(key, [3, 4], 41, 5).shape == (2, 5) and counter_normals(key, [], 41, 3).shape == (0, 3)
    n_rows, n_steps = 2000, 20
    for seed in range(6):
        draws = np.stack([counter_normals([seed, 2**63 - 1 - seed], np.arange(1, n_rows + 1), k, 3)
                          for k in range(n_steps)])  # (steps, rows, 3)
        flat = draws.ravel()
        n = flat.size
        assert stats.kstest(flat, "norm").pvalue > 1e-4, seed
        assert abs(flat.mean()) < 4.5 / math.sqrt(n) and abs(flat.var() - 1.0) < 4.5 * math.sqrt(2.0 / n), seed
        lim = 4.5 / math.sqrt(n_rows * n_steps)
        for x, y in ((draws[..., 0], draws[..., 1]), (draws[..., 1], draws[..., 2]),  # components
                     (draws[:, :-1, 0], draws[:, 1:, 0]),  # neighbouring rows
                     (draws[:-1, :, 0], draws[1:, :, 0])):  # successive counters
            assert abs(np.corrcoef(x.ravel(), y.ravel())[0, 1]) < lim, seed
