"""The model stack of N vehicles, stepped one physics step at a time.

This is the one place where the models are composed: dynamics -> sensors -> estimator -> autopilot ->
planner/controller -> mixer -> dynamics. The batch runtime steps thousands of vehicles with it; a UAV
agent process steps one (N = 1). Since every model computes each vehicle on its own and every vehicle
draws from its own random streams, both give the same numbers for the same vehicle.

Order within step k (t = k dt): sensors sample the truth at t; the EKF propagates with the IMU and fuses
what arrived; the autopilot ticks (at its rate); the setpoint is sampled at t; the controller computes
rotor thrusts; RK4 advances the truth to t + dt.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from zuav.models import noise as nz
from zuav.models.autopilot import Autopilot, AutopilotParams
from zuav.models.controller import TrackingLimits, lqr_gain, track
from zuav.models.dynamics import QuadrotorParams, hover_state, mix, step_dynamics
from zuav.models.estimator import Ekf, EkfParams
from zuav.models.frames import GeodeticOrigin, ned_to_enu, rotation_matrices
from zuav.models.sensors.baro import Barometer, BaroParams
from zuav.models.sensors.gnss import GnssFix, GnssParams, GnssReceiver
from zuav.models.sensors.imu import Imu, ImuParams
from zuav.models.sensors.mag import MagParams, Magnetometer, earth_field_enu
from zuav.models.sensors.rangefinder import FlowParams, OpticalFlow, Rangefinder, RangefinderParams
from zuav.scenario import Scenario, Vehicle


@dataclass
class SensorFrame:
    """What the sensors produced in the current step (None where a sensor was not due)."""

    gnss: GnssFix | None = None
    baro_alt: np.ndarray | None = None
    baro_pressure: np.ndarray | None = None
    baro_temperature: np.ndarray | None = None
    mag: np.ndarray | None = None
    range_m: np.ndarray | None = None
    range_valid: np.ndarray | None = None
    flow: np.ndarray | None = None
    flow_quality: np.ndarray | None = None


def _divider(physics_hz: int, rate_hz: float) -> int:
    return max(1, int(round(physics_hz / rate_hz)))


class VehicleStack:
    """N vehicles of a scenario with the full model stack."""

    def __init__(self, scenario: Scenario, vehicles: list[Vehicle] | None = None, *, full_loop: bool = True,
                 ekf_params: EkfParams | None = None) -> None:
        vehicles = list(scenario.vehicles if vehicles is None else vehicles)
        self.scenario = scenario
        self.vehicles = vehicles
        self.ids = [v.id for v in vehicles]
        n = self.n = len(vehicles)
        self.full_loop = full_loop
        hz = scenario.timing.physics_hz
        self.dt = 1.0 / hz
        self.k = 0
        self.params = QuadrotorParams()
        self._p = self.params.as_array()
        self.gain = lqr_gain(self.params)
        self.limits = TrackingLimits().as_array()
        ideal = scenario.sensors.ideal
        seed = scenario.seed
        ids = self.ids
        # truth
        start = np.array([v.start for v in vehicles], float)
        self.state, self.motors = hover_state(n, start)
        self.state[:, 5] = np.radians([v.yaw_deg for v in vehicles])
        self.motors[:] = 0.0
        self.wind = np.tile(np.asarray(scenario.wind, float), (n, 1))
        self.landed = self.state[:, 2] <= 0.0
        self.starts_on_ground = self.landed.copy()  # what the vehicle knows: it is parked on the ground
        self.specific_force = np.zeros((n, 3))
        self.specific_force[:, 2] = self.params.gravity
        self.mean_rates = np.zeros((n, 3))  # body rates averaged over the last step (delta-angle gyro)
        self.rot = rotation_matrices(self.state[:, 3:6])
        # sensors
        self.origin = GeodeticOrigin(scenario.origin.lat_deg, scenario.origin.lon_deg, scenario.origin.alt_m)
        s = scenario.sensors
        imu_p = ImuParams.ideal() if ideal else ImuParams()
        self.imu = Imu(imu_p, nz.NoiseBank(seed, ids, nz.STREAM_IMU, 12),
                       nz.turn_on_draw(seed, ids, nz.STREAM_IMU_TURN_ON, 6))
        gp = GnssParams.ideal() if ideal else GnssParams()
        self.gnss = GnssReceiver(gp, nz.NoiseBank(seed, ids, nz.STREAM_GNSS, 6, chunk=64), self.origin, n)
        bp = BaroParams.ideal() if ideal else BaroParams()
        self.baro = Barometer(bp, nz.NoiseBank(seed, ids, nz.STREAM_BARO, 1, chunk=64), self.origin.alt_m)
        mp = MagParams.ideal() if ideal else MagParams()
        self.field_enu = earth_field_enu(s.mag_declination_deg, s.mag_inclination_deg, s.mag_intensity_ut * 1e-6)
        self.mag = Magnetometer(mp, nz.NoiseBank(seed, ids, nz.STREAM_MAG, 3, chunk=64), self.field_enu)
        rp = RangefinderParams.ideal() if ideal else RangefinderParams()
        self.rangefinder = Rangefinder(rp, nz.NoiseBank(seed, ids, nz.STREAM_RANGE, 1, chunk=64))
        fp = FlowParams.ideal() if ideal else FlowParams()
        self.flow = OpticalFlow(fp, nz.NoiseBank(seed, ids, nz.STREAM_FLOW, 2, chunk=64))
        self.div_gnss = _divider(hz, gp.rate_hz)
        self.div_baro = _divider(hz, bp.rate_hz)
        self.div_mag = _divider(hz, mp.rate_hz)
        self.div_range = _divider(hz, rp.rate_hz)
        self.div_flow = _divider(hz, fp.rate_hz)
        self.div_autopilot = _divider(hz, scenario.timing.autopilot_hz)
        self.sensors = SensorFrame()
        # estimator, autopilot
        self.ekf = Ekf(ekf_params or EkfParams(), n, math.radians(s.mag_declination_deg))
        self.autopilot = Autopilot(AutopilotParams(), start, self.state[:, 5].copy(), self.params.hover_thrust)
        for i, v in enumerate(vehicles):
            wps = np.array(v.mission, float).reshape(-1, 3)
            alt = v.takeoff_alt_m if v.takeoff_alt_m is not None else (wps[0, 2] if len(wps) else 10.0)
            self.autopilot.set_mission(i, wps, v.takeoff_time_s, alt, v.mission_end)
        self.wrench = np.zeros((n, 4))
        self.thrust_cmd = np.zeros((n, 4))
        # the estimate the controller uses when the estimator is bypassed (dynamics + controller only)
        self._truth_view = not full_loop

    @property
    def t(self) -> float:
        return self.k * self.dt

    # -- one step -------------------------------------------------------------------------------
    def sense_and_estimate(self) -> None:
        k, t, dt = self.k, self.t, self.dt
        st = self.state
        self.imu.measure(self.mean_rates, self.specific_force, dt)
        frame = SensorFrame()
        ekf = self.ekf
        if k % self.div_gnss == 0:
            frame.gnss = self.gnss.measure(st[:, 0:3], st[:, 6:9])
        if k % self.div_baro == 0:
            frame.baro_pressure, frame.baro_temperature, frame.baro_alt = self.baro.measure(st[:, 2])
        if k % self.div_mag == 0:
            frame.mag = self.mag.measure(self.rot)
        if k % self.div_range == 0:
            frame.range_m, frame.range_valid = self.rangefinder.measure(st[:, 2], self.rot)
        if k % self.div_flow == 0:
            frame.flow, _, frame.flow_quality = self.flow.measure(st[:, 2], st[:, 6:9], self.rot)
        self.sensors = frame
        # estimator
        if k > 0:
            ekf.predict(self.imu.gyro, self.imu.accel, dt)
        g = frame.gnss
        if g is not None:
            has_fix = g.fix_type >= 3
            pos = self.origin.geodetic_to_enu(g.lat_deg, g.lon_deg, g.alt_m)
            vel = ned_to_enu(g.vel_ned)
            if not ekf.initialised.all() and frame.mag is not None and frame.baro_alt is not None:
                ekf.initialise(has_fix, pos, self.imu.accel, frame.mag, frame.baro_alt, g.eph_m, g.epv_m, t,
                               on_ground=self.starts_on_ground)
            ekf.fuse_gnss(pos, vel, g.eph_m, g.epv_m, g.sacc_m_s, has_fix, t)
        if frame.baro_alt is not None:
            ekf.fuse_baro(frame.baro_alt, np.ones(self.n, dtype=bool))
        if frame.mag is not None:
            ekf.fuse_mag(frame.mag, self.field_enu, np.ones(self.n, dtype=bool))
        if frame.range_m is not None:
            ekf.fuse_range(frame.range_m, frame.range_valid)
        if frame.flow is not None and frame.range_m is not None:
            ekf.fuse_flow(frame.flow, frame.flow_quality, frame.range_m, frame.range_valid)

    def control(self) -> None:
        ap = self.autopilot
        if self._truth_view:
            pos, vel, euler, rates = self.state[:, 0:3], self.state[:, 6:9], self.state[:, 3:6], self.state[:, 9:12]
            eph = np.zeros(self.n)
            ok = np.ones(self.n, dtype=bool)
        else:
            ekf = self.ekf
            pos, vel, euler, rates = ekf.pos, ekf.vel, ekf.euler, ekf.rates
            eph = ekf.pos_sigma_h
            ok = ekf.initialised
        if self.k % self.div_autopilot == 0:
            ap.update(self.t, pos, vel, eph, ok, self.wrench[:, 0], self.div_autopilot * self.dt)
        ap.setpoints(self.t)
        p = self.params
        track(self.gain, p.mass, p.gravity, p.drag_linear, self.limits, pos, vel, euler, rates, ap.p_ref, ap.v_ref, ap.a_ref,
              ap.yaw_ref, ap.armed, self.wrench)
        mix(self.wrench, self._p, self.thrust_cmd)

    def advance(self) -> None:
        step_dynamics(self.state, self.motors, self.thrust_cmd, self.wind, self._p, self.dt, self.landed,
                      self.specific_force, self.rot, self.mean_rates)
        self.k += 1

    def step(self) -> None:
        """One physics step of every vehicle."""
        if self.full_loop:
            self.sense_and_estimate()
        self.control()
        self.advance()
