"""The model stack of N vehicles, stepped one physics step at a time.

This is the one place where the models are composed: dynamics -> sensors -> estimator -> autopilot ->
planner/controller -> mixer -> dynamics. The batch runtime steps thousands of vehicles with it; a UAV
agent process steps one (N = 1). Since every model computes each vehicle on its own and every vehicle
draws from its own random streams, both give the same numbers for the same vehicle.

Order within step k (t = k dt), written once in :meth:`VehicleStack.step`: sensors sample the truth
at t and the effects that reach them; the EKF propagates with the IMU and fuses what arrived; the
autopilot ticks (at its rate); the setpoint is sampled at t; the controller computes rotor thrusts;
RK4 advances the truth to t + dt. Runtimes observe the step (``observe``), they never copy it.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable

import numpy as np

from zuav.models import noise as nz
from zuav.models.autopilot import Autopilot, AutopilotParams, Event
from zuav.models.controller import TrackingLimits, lqr_gain, observe_wind, track
from zuav.models.detectors import Detectors
from zuav.models.dynamics import QuadrotorParams, hover_state, mix, step_dynamics
from zuav.models.effects import FAULT_DIMS, Effects, FaultState
from zuav.models.estimator import Ekf, EkfParams
from zuav.models.imu_vote import ImuSelector
from zuav.models.frames import GeodeticOrigin, ned_to_enu, rotation_matrices
from zuav.models.sensors.baro import Barometer, BaroParams
from zuav.models.sensors.gnss import PX4_POS_TAU_S, PX4_VEL_TAU_S, GnssParams, GnssReceiver, receiver_params
from zuav.models.sensors.imu import SECOND_IMU_RESONANCE_HZ, Imu, ImuParams, ImuReading, imu_part
from zuav.models.sensors.mag import MagParams, Magnetometer, earth_field_enu
from zuav.models.sensors.base import Truth
from zuav.models.sensors.rangefinder import FlowParams, OpticalFlow, Rangefinder, RangefinderParams
from zuav.models import planner
from zuav.models.autopilot import MISSION
from zuav.models.avoidance import Avoidance, track_returns
from zuav.models.referee import Referee
from zuav.models.scene import Obstacles, Terrain
from zuav.models.sensors.camera import Camera, CameraParams, ImageFlow
from zuav.models.sensors.lidar import Lidar, LidarParams
from zuav.models.swarm import Swarm, flock_velocity
from zuav.models.timekeeping import VehicleClocks
from zuav.runtime.metrics import AttackLog, FlightMetrics
from zuav.runtime.stack_kernels import (STAGE_BARO_CHECK, STAGE_DONE, STAGE_FLOW_CHECK, STAGE_PREDICTED, STAGE_RANGE_CHECK,
                                        control_step, dynamics_step, imu_step, sensor_step, step_arrays)
from zuav.models.wind import DrydenParams, DrydenTurbulence, WindField
from zuav.scenario import Scenario, Vehicle, detector_params, turbulence_w20

# the detector a stage of sensor_step stops at (Detectors.residual_done's name)
_STAGE_DETECTOR = {STAGE_BARO_CHECK: "baro_gnss", STAGE_RANGE_CHECK: "range_gnss", STAGE_FLOW_CHECK: "gnss_flow"}
# the sensors due at the steps sensor_step takes (the 50-Hz ones with the IMU, and GNSS or not; no lidar, camera,
# second IMU)
_FUSED_SENSORS = ("imu", "baro", "mag", "range", "flow")


FLOCK_LEG_S = 1.0  # [D] a flocking vehicle reaches the velocity it asks for over this (smooth at MPC_ACC_HOR)


def _divider(physics_hz: int, rate_hz: float | None) -> int:
    return 1 if rate_hz is None else max(1, int(round(physics_hz / rate_hz)))


def _fault_state(scenario: Scenario, ids, sensor: str, seeds) -> FaultState:
    """Fault bookkeeping of one sensor. Its history (for stuck and delay faults) is kept from the start
    only for sensors the scenario schedules faults on; otherwise it starts when a fault first arrives."""
    gens = [nz.vehicle_generator(seed, vid, nz.STREAM_FAULTS + 16 * SENSOR_ORDER.index(sensor))
            for seed, vid in zip(seeds, ids)]
    scheduled = {f.vehicle for f in scenario.faults if f.sensor == sensor}
    return FaultState(len(ids), FAULT_DIMS[sensor], gens, tracking=np.array([vid in scheduled for vid in ids]))


# -- the sensor table: one builder per sensor, in the order they sample ------------------------------
def _imu(scn: Scenario, ids, origin: GeodeticOrigin, n: int, seeds: list[int]):
    p = imu_part(scn.sensors.imu_part, scn.sensors.ideal)
    return Imu(p, nz.NoiseBank(seeds, ids, nz.STREAM_IMU, 12), nz.turn_on_draw(seeds, ids, nz.STREAM_IMU_TURN_ON, 6),
               _fault_state(scn, ids, "imu", seeds), clock_draw=_clock_draw(p, seeds, ids, nz.STREAM_IMU_CLOCK))


def _clock_draw(p: ImuParams, seeds, ids, stream: int):
    return nz.turn_on_draw(seeds, ids, stream, 1)[:, 0] if p.clock_sigma > 0.0 else None


def _imu2(scn: Scenario, ids, origin: GeodeticOrigin, n: int, seeds: list[int]):
    """A second IMU of another make, built for every vehicle when any has ``redundant_imu``."""
    if not any(v.redundant_imu for v in scn.vehicles):
        return None
    p = imu_part(scn.sensors.imu2_part, scn.sensors.ideal)
    if scn.sensors.imu2_part == "zuav-default":
        p = dataclasses.replace(p, gyro_resonance_hz=(SECOND_IMU_RESONANCE_HZ,) * 3)
    return Imu(p, nz.NoiseBank(seeds, ids, nz.STREAM_IMU2, 12), nz.turn_on_draw(seeds, ids, nz.STREAM_IMU2_TURN_ON, 6),
               _fault_state(scn, ids, "imu2", seeds), name="imu2",
               clock_draw=_clock_draw(p, seeds, ids, nz.STREAM_IMU2_CLOCK))


def _gnss(scn: Scenario, ids, origin: GeodeticOrigin, n: int, seeds: list[int]):
    p = receiver_params(scn.sensors.gnss_receiver, GnssParams.ideal() if scn.sensors.ideal else GnssParams())
    p = dataclasses.replace(p, capture=scn.sensors.gnss_capture)
    if scn.sensors.gnss_correlated_errors:
        p = dataclasses.replace(p, pos_error_tau_s=PX4_POS_TAU_S, vel_error_tau_s=PX4_VEL_TAU_S)
    return GnssReceiver(p, nz.NoiseBank(seeds, ids, nz.STREAM_GNSS, 6, chunk=64), origin, n,
                        _fault_state(scn, ids, "gnss", seeds))


def _baro(scn: Scenario, ids, origin: GeodeticOrigin, n: int, seeds: list[int]):
    p = BaroParams.ideal() if scn.sensors.ideal else BaroParams()
    return Barometer(p, nz.NoiseBank(seeds, ids, nz.STREAM_BARO, 2, chunk=64), origin.alt_m,
                     _fault_state(scn, ids, "baro", seeds), nz.turn_on_draw(seeds, ids, nz.STREAM_BARO_TURN_ON, 2))


def _mag(scn: Scenario, ids, origin: GeodeticOrigin, n: int, seeds: list[int]):
    p = MagParams.ideal() if scn.sensors.ideal else MagParams()
    s = scn.sensors
    field = earth_field_enu(s.mag_declination_deg, s.mag_inclination_deg, s.mag_intensity_ut * 1e-6)
    return Magnetometer(p, nz.NoiseBank(seeds, ids, nz.STREAM_MAG, 3, chunk=64), field, _fault_state(scn, ids, "mag", seeds))


def _range(scn: Scenario, ids, origin: GeodeticOrigin, n: int, seeds: list[int]):
    p = RangefinderParams.ideal() if scn.sensors.ideal else RangefinderParams()
    return Rangefinder(p, nz.NoiseBank(seeds, ids, nz.STREAM_RANGE, 1, chunk=64), _fault_state(scn, ids, "range", seeds))


def _flow(scn: Scenario, ids, origin: GeodeticOrigin, n: int, seeds: list[int]):
    p = FlowParams.ideal() if scn.sensors.ideal else FlowParams()
    return OpticalFlow(p, nz.NoiseBank(seeds, ids, nz.STREAM_FLOW, 2, chunk=64), _fault_state(scn, ids, "flow", seeds))


# a builder may return None: that sensor is not fitted (imu2 without redundant IMUs)
SENSOR_TABLE: dict[str, Callable] = {"imu": _imu, "gnss": _gnss, "baro": _baro, "mag": _mag, "range": _range,
                                     "flow": _flow, "imu2": _imu2}
SENSOR_ORDER = tuple(SENSOR_TABLE)


class VehicleStack:
    """N vehicles of a scenario with the full model stack."""

    def __init__(self, scenario: Scenario, vehicles: list[Vehicle] | None = None, *, full_loop: bool = True,
                 ekf_params: EkfParams | None = None, seeds: list[int] | None = None) -> None:
        vehicles = list(scenario.vehicles if vehicles is None else vehicles)
        self.scenario = scenario
        self.vehicles = vehicles
        self.ids = [v.id for v in vehicles]
        # each vehicle's random streams come from (seed, id): the scenario's seed, or per vehicle when the
        # variants of a campaign share one stack (zuav.runtime.stacked)
        self.seeds = seeds = nz.seeds_of(scenario.seed if seeds is None else seeds, self.ids)
        n = self.n = len(vehicles)
        self.full_loop = full_loop
        hz = scenario.timing.physics_hz
        self.dt = 1.0 / hz
        self.k = 0
        self.params = QuadrotorParams()
        self._p = self.params.as_array()
        self.gain = lqr_gain(self.params)
        self.limits = TrackingLimits().as_array()
        ids = self.ids
        # truth
        start = np.array([v.start for v in vehicles], float)
        self.state, self.motors = hover_state(n, start)
        self.state[:, 5] = np.radians([v.yaw_deg for v in vehicles])
        self.motors[:] = 0.0
        self.mean_wind = np.tile(np.asarray(scenario.wind, float), (n, 1))
        turbulence = DrydenTurbulence(DrydenParams(turbulence_w20(scenario)),
                                      nz.NoiseBank(seeds, ids, nz.STREAM_WIND, 3), self.mean_wind)
        self.wind_field = WindField(self.mean_wind, turbulence, scenario.wind_profile)
        self.wind = self.mean_wind.copy()  # mean plus turbulence near the ground's profile: what drag acts on
        # the ground (zuav.models.scene): the plane z = 0, or the scenario's terrain; a start at or below it
        # is parked on it (the scenario puts such starts on the terrain's height there)
        self.terrain = Terrain(scenario.terrain)
        self.ground_start = self.terrain.heights(start)
        self.landed = self.state[:, 2] <= self.ground_start + 1e-9
        self.state[self.landed, 2] = self.ground_start[self.landed] - self.params.static_sag_m  # resting on its feet
        if not self.terrain.flat:  # on a slope, tilted as the ground under it (its yaw as the scenario says)
            self.state[self.landed, 3:5] = self.terrain.attitude_on(start[self.landed], self.state[self.landed, 5])
        self.starts_on_ground = self.landed.copy()  # what the vehicle knows: it is parked on the ground
        self.specific_force = np.zeros((n, 3))
        self.specific_force[:, 2] = self.params.gravity
        self.mean_rates = np.zeros((n, 3))  # body rates averaged over the last step (delta-angle gyro)
        self.rot = rotation_matrices(self.state[:, 3:6])
        # sensors, from the table; each samples every `dividers[name]` physics steps
        self.origin = GeodeticOrigin(scenario.origin.lat_deg, scenario.origin.lon_deg, scenario.origin.alt_m)
        self.sensors = {name: s for name, build in SENSOR_TABLE.items()
                        if (s := build(scenario, ids, self.origin, n, seeds)) is not None}
        # the scene (zuav.models.scene): what the referee judges, the downward sensors and the lidar see
        self.scene = Obstacles(scenario.obstacles, self.terrain)
        if len(self.scene) or not self.terrain.flat:
            self.sensors["range"].scene = self.sensors["flow"].scene = self.scene
        if any(v.lidar for v in vehicles):  # a 2-D lidar on the vehicles that have one (zuav.models.sensors.lidar)
            li = scenario.lidar
            lp = LidarParams(li.range_m, 0.0 if scenario.sensors.ideal else li.noise_m, li.fov_deg, li.bins, li.rate_hz,
                             scenario.referee.airframe_radius_m)
            self.sensors["lidar"] = Lidar(lp, nz.NoiseBank(seeds, ids, nz.STREAM_LIDAR, li.bins, chunk=16), self.scene,
                                          np.array([v.lidar for v in vehicles]))
        self.lidar = self.sensors.get("lidar")
        self._fit_cameras(scenario, vehicles, ids, seeds)
        self.last_scan = None  # (ranges (N, bins), estimated position (N, 3), attitude (N, 3, 3)) of the last scan
        self.prev_scan = None  # the one before
        self._tracked: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # vehicle -> its last scan's (points, velocities)
        self.dividers = {name: _divider(hz, s.rate_hz) for name, s in self.sensors.items()}
        self.imu, self.gnss, self.mag = self.sensors["imu"], self.sensors["gnss"], self.sensors["mag"]
        self.field_enu = self.mag.field_enu
        self.div_autopilot = _divider(hz, scenario.timing.autopilot_hz)
        self.readings: dict[str, object] = {}  # what the sensors delivered in the current step
        self.clean_effects = Effects.clean(n)
        self.effects = self.clean_effects  # what reaches the sensors; a runtime sets it each step
        self._imu_gyro = np.zeros((n, 3))  # the last IMU sample delivered (held while the IMU is off)
        self._imu_accel = np.zeros((n, 3))
        self._imu_accel[:, 2] = self.params.gravity
        redundant = np.array([v.redundant_imu for v in vehicles])
        self.imu_selector = ImuSelector(redundant) if "imu2" in self.sensors else None
        # estimator, autopilot
        self.ekf = Ekf(ekf_params or self._ekf_params(), n, math.radians(scenario.sensors.mag_declination_deg))
        self.autopilot = Autopilot(AutopilotParams(), start, self.state[:, 5].copy(), self.params.hover_thrust,
                                   terrain=self.terrain)
        # the steady airspeed a tilt holds against SIH's linear drag: g tan(tilt) m / KDV
        per_tan = self.params.gravity * self.params.mass / self.params.drag_linear
        self.autopilot.max_airspeed = per_tan * math.tan(math.radians(self.autopilot.params.planning_tilt_deg))
        self.autopilot.hold_airspeed = per_tan * math.tan(TrackingLimits().tilt_max_rad)
        for i, v in enumerate(vehicles):
            wps = np.array(v.mission, float).reshape(-1, 3)
            # takeoff_alt_m is above the start (PX4's MIS_TAKEOFF_ALT, relative to home); a mission's first
            # waypoint is ENU
            alt = start[i, 2] + v.takeoff_alt_m if v.takeoff_alt_m is not None else (
                wps[0, 2] if len(wps) else start[i, 2] + 10.0)
            self.autopilot.set_mission(i, wps, v.takeoff_time_s, alt, v.mission_end)
        self.wrench = np.zeros((n, 4))
        self.thrust_cmd = np.zeros((n, 4))
        # (stack) -> rotor thrusts (N, 4): set when an external autopilot replaces zuav's controller and
        # mode logic (PX4 HIL, ArduPilot JSON); sensors, estimator, dynamics and effects stay zuav's
        self.external_control = None
        self.integral = np.zeros((n, 3))  # the controller's velocity-error integral [m/s^2]
        self.wind_estimate = np.zeros((n, 3))  # the controller's wind estimate [m/s] ENU
        self._wind_tau = TrackingLimits().wind_observer_tau_s
        self._zero_bias = np.zeros((n, 3))
        self.saturated = np.zeros(n, dtype=bool)  # the tilt limit holds the vehicle back
        self.metrics = FlightMetrics(n, self.state[:, 0:3])
        ref = scenario.referee
        self.referee = Referee(ids, start, self.scene, ref.airframe_radius_m, ref.near_miss_m,
                               fence=scenario.geofence)
        step_s = 1.0 / scenario.timing.autopilot_hz
        self.avoidance = Avoidance(scenario.avoidance, self.scene, np.array([v.avoidance for v in vehicles])) \
            if any(v.avoidance for v in vehicles) else None
        self.div_avoid = self.div_autopilot * max(1, int(round(scenario.timing.autopilot_hz / scenario.avoidance.rate_hz)))
        self.swarm = Swarm(scenario, vehicles, ids, seeds, step_s) if any(v.net or v.flock for v in vehicles) else None
        self.heard_rid: list[list] = [[] for _ in range(n)]  # (t, pos, vel) of the Remote ID tracks each believes
        self._judged_t: float | None = None  # the last lockstep boundary the vehicles were judged at
        self._judged_pos = np.zeros((n, 3))
        self.clocks = VehicleClocks(n)  # GNSS time and the RTC, against the true time (zuav.models.timekeeping)
        self.detectors = Detectors(n, detector_params(scenario.detectors),
                                   nominal_cn0_dbhz=float(np.mean(self.gnss.cn0_nominal)))
        self.attack_log = AttackLog(n)
        self._logged_effects: Effects | None = None
        # the estimate the controller uses when the estimator is bypassed (dynamics + controller only)
        self._truth_view = not full_loop
        # the common steps as one kernel each (zuav.runtime.stack_kernels): with the estimate in the loop, on
        # flat ground, one IMU; _imu_only[k % its length]: no sensor but the IMU is due at step k
        self._fused = full_loop and self.terrain.flat and self.imu_selector is None
        others = [d for name, d in self.dividers.items() if name != "imu"]
        period = math.lcm(*others) if others else 1
        self._imu_only = [all(r % d for d in others) for r in range(period)]
        # _sensor_steps[k % period] (sensor_step): 1 if exactly the IMU and the 50-Hz sensors are due at step k,
        # 2 if they and the GNSS receiver are, else 0
        due = [sorted(name for name, d in self.dividers.items() if r % d == 0) for r in range(period)]
        self._sensor_steps = [1 if names == sorted(_FUSED_SENSORS) else 2 if names == sorted((*_FUSED_SENSORS, "gnss"))
                              else 0 for names in due]
        self._det_off = np.empty(n)  # sensor_step's detectors' distances from their bounds
        self._imu_reading = ImuReading(self.imu.gyro, self.imu.accel, self.imu.all_present, None)
        self._arrays = None  # their StepArrays, built on the first step that uses them

    def _fit_cameras(self, scenario: Scenario, vehicles: list[Vehicle], ids, seeds) -> None:
        """The downward and forward cameras on the vehicles that fit them (zuav.models.sensors.camera); with
        ``[cameras] flow_from_images`` the flow sensor computes from the downward camera's frames."""
        cams = scenario.cameras
        for mount, stream in (("down", nz.STREAM_CAMERA_DOWN), ("front", nz.STREAM_CAMERA_FRONT)):
            fitted = np.array([mount in v.cameras for v in vehicles])
            if not fitted.any():
                continue
            c = getattr(cams, mount)
            cp = CameraParams(mount, c.width, c.height, c.fov_deg, c.rate_hz, c.color,
                              0.0 if scenario.sensors.ideal else c.noise)
            self.sensors[f"camera_{mount}"] = Camera(cp, nz.NoiseBank(seeds, ids, stream, c.width * c.height, chunk=4),
                                                     self.scene, fitted, self.sensors["flow"].params.dazzle_irradiance_w_m2)
        if cams.flow_from_images and "camera_down" in self.sensors:
            self.sensors["flow"] = ImageFlow(self.sensors["flow"], self.sensors["camera_down"])

    def _ekf_params(self) -> list[EkfParams]:
        """Each vehicle's EKF noises: PX4's defaults, or matched to the sensors this stack simulates (with
        ideal sensors there is no noise to match, and PX4's are kept)."""
        px4 = EkfParams()
        if self.scenario.sensors.ideal or all(v.ekf == "px4" for v in self.vehicles):
            return [px4] * self.n
        s = self.sensors
        matched = EkfParams.matched(s["imu"].params, s["gnss"].params, s["mag"].params, s["range"].params,
                                    s["flow"].params)
        return [matched if v.ekf == "matched" else px4 for v in self.vehicles]

    @property
    def t(self) -> float:
        return self.k * self.dt

    # -- one step -------------------------------------------------------------------------------
    def truth(self) -> Truth:
        st = self.state
        return Truth(self.t, self.dt, st[:, 0:3], st[:, 6:9], self.rot, self.mean_rates, self.specific_force)

    def sense(self, effects: Effects) -> dict[str, object]:
        """Every sensor due in this step measures the truth and the effects that reach it."""
        truth = self.truth()
        k = self.k
        self.readings = {name: s.measure(truth, effects) for name, s in self.sensors.items()
                         if k % self.dividers[name] == 0}
        return self.readings

    def estimate(self, readings: dict[str, object]) -> None:
        """The EKF predicts on the IMU and fuses what arrived (GNSS, baro, mag, range, then flow)."""
        ekf, t = self.ekf, self.t
        imu = readings.get("imu")
        if imu is not None:
            gyro, accel, present = imu.gyro, imu.accel, imu.present
            if self.imu_selector is not None:
                gyro, accel, present = self._vote(imu, readings["imu2"])
            if present is self.imu.all_present or present.all():
                self._imu_gyro[:] = gyro
                self._imu_accel[:] = accel
            else:  # an IMU that delivered nothing: the filter predicts on its last sample
                np.copyto(self._imu_gyro, gyro, where=present[:, None])
                np.copyto(self._imu_accel, accel, where=present[:, None])
        if self.k > 0:
            ekf.predict(self._imu_gyro, self._imu_accel, self.dt)
        g, baro, mag = readings.get("gnss"), readings.get("baro"), readings.get("mag")
        rng, flow = readings.get("range"), readings.get("flow")
        scan = readings.get("lidar")
        if scan is not None:  # placed later with the pose the vehicle believed it had when it scanned
            self.prev_scan, self.last_scan = self.last_scan, (scan.ranges_m, ekf.pos.copy(), ekf.rot.copy())
            self._tracked.clear()
        if g is not None:
            self._fuse_gnss(g, mag, baro, t)
        if baro is not None:
            ekf.fuse_baro(baro.pressure_alt_m, baro.present, t)
            self.detectors.update_baro(t, self.dividers["baro"] * self.dt, ekf, baro.present)
            self._detector_events()
        if mag is not None:
            ekf.fuse_mag(mag.field_flu, self.field_enu, mag.present)
        if rng is not None:
            # the ground the rangefinder should see from the estimated pose, on the vehicle's terrain map
            # (None: the plane z = 0)
            ground = None if self.terrain.flat else self.terrain.ground_seen(ekf.pos, ekf.rot)
            ekf.fuse_range(rng.distance_m, rng.valid, ground, t)
            self.detectors.update_range(t, self.dividers["range"] * self.dt, ekf, rng.distance_m, rng.valid,
                                        ekf.params.range_max_height, ground)
            self._detector_events()
        if flow is not None and rng is not None:
            ekf.fuse_flow(flow.flow_rad_s, flow.quality, rng.distance_m, rng.valid)
            used = ekf.flow_usable(flow.quality, rng.distance_m, rng.valid, flow.present)
            ekf.flow_aided(t, used)
            self.detectors.update_flow(t, self.dividers["flow"] * self.dt, flow, rng.distance_m, used, ekf.rot)
            self._detector_events()
        if imu is not None and self.k > 0:
            self._vertical_accel_health(imu, t)

    def _fuse_gnss(self, g, mag, baro, t: float) -> None:
        """The fix: the filter's initialisation (with the magnetometer and barometer of the step) or its GNSS
        fusion, the RTC set from GNSS time, the GNSS detectors."""
        ekf = self.ekf
        has_fix = (g.fix_type >= 3) & g.present
        pos = self.origin.geodetic_to_enu(g.lat_deg, g.lon_deg, g.alt_m)
        vel = ned_to_enu(g.vel_ned)
        if not ekf.initialised.all() and mag is not None and baro is not None:
            ekf.initialise(has_fix & mag.present & baro.present, pos, self._imu_accel, mag.field_flu,
                           baro.pressure_alt_m, g.eph_m, g.epv_m, t, on_ground=self.starts_on_ground,
                           ground_z=self.ground_start)
        ekf.fuse_gnss(pos, vel, g.eph_m, g.epv_m, g.sacc_m_s, has_fix, t)
        stepped = self.clocks.on_fix(t, g.time_s, has_fix)
        if stepped.any():  # PX4's GPS driver sets the RTC (zuav.models.timekeeping)
            self.autopilot.events.extend(
                Event(t, int(i), "clock_set", f"RTC set from GNSS time: {self.clocks.rtc_offset_s[i]:+.1f} s off "
                                              "the true time") for i in np.flatnonzero(stepped))
        self.detectors.update_gnss(t, ekf, g, has_fix)
        self._detector_events()

    def _estimate_imu_only(self) -> None:
        """estimate(sense(effects)) of a step where only the IMU is due and nothing acts on it (no tone, no
        fault), with the filter already predicting: one kernel (zuav.runtime.stack_kernels.imu_step)."""
        ekf, t = self.ekf, self.t
        self.readings = {"imu": self._imu_reading}
        accel_noise = ekf.accel_noise()  # before the check below marks this step's clipping
        ekf.accel_clipping = ekf._no_clipping  # as Ekf.check_vertical_accel without clipping
        flags = imu_step(self._arrays, t, *self.imu.noise.draw_at(), accel_noise)
        ekf._euler_stale = True
        reset = ekf.vertical_accel_checked(t, flags)
        if flags & 3:
            self._vertical_accel_events(reset, t)

    def _estimate_sensors(self, effects: Effects, gnss: bool) -> None:
        """estimate(sense(effects)) of a step where the IMU, barometer, magnetometer, rangefinder and flow
        sensor are due (with ``gnss``, the GNSS receiver too) and nothing acts on the IMU: the sensors measure
        as in sense(), the rest is one kernel (zuav.runtime.stack_kernels.sensor_step), back in Python for the
        fix's fusion (after the prediction, as in estimate) and for a detector that found something."""
        ekf, det, t = self.ekf, self.detectors, self.t
        truth = self.truth()
        sensors = self.sensors
        self.readings = readings = {"imu": self._imu_reading}
        if gnss:  # in sense()'s order
            readings["gnss"] = sensors["gnss"].measure(truth, effects)
        for name in _FUSED_SENSORS[1:]:
            readings[name] = sensors[name].measure(truth, effects)
        baro, mag, rng, flow = readings["baro"], readings["mag"], readings["range"], readings["flow"]
        accel_noise = ekf.accel_noise()  # before the check below marks this step's clipping
        ekf.accel_clipping = ekf._no_clipping  # as Ekf.check_vertical_accel without clipping
        noise, k = self.imu.noise.draw_at()
        start = 0
        while True:
            r = sensor_step(self._arrays, t, noise, k, accel_noise, start, gnss, baro.pressure_alt_m, baro.present,
                            mag.field_flu, mag.present, rng.distance_m, rng.valid, flow.flow_rad_s, flow.quality,
                            flow.present)
            stage, bits = r >> 4, r & 15
            if stage == STAGE_DONE:
                break
            if stage == STAGE_PREDICTED:  # the fix, on the predicted state
                ekf._euler_stale = True
                self._fuse_gnss(readings["gnss"], mag, baro, t)
            else:
                det.residual_done(bits, _STAGE_DETECTOR[stage], t, self._det_off)
                self._detector_events()
            start = stage  # go on after it
        ekf._euler_stale = True
        reset = ekf.vertical_accel_checked(t, bits)
        if bits & 3:
            self._vertical_accel_events(reset, t)

    def _control_off_tick(self) -> None:
        """control(), the metrics' update and the referee's ground check on a step that is not an autopilot
        tick, flat ground, the estimate in the loop, zuav's controller: one kernel
        (zuav.runtime.stack_kernels.control_step)."""
        ekf, ref, t = self.ekf, self.referee, self.t
        obs = ref.obstacles
        if obs.moving:
            obs.at(t)  # the moving obstacles' places, in its geo
        hits = control_step(self._arrays, t, ekf._euler_stale, self.autopilot.params.xy_err_max)
        ekf._euler_stale = False
        if hits:
            ref.judge_hits(t, self.state)

    def _vertical_accel_health(self, imu, t: float) -> None:
        """PX4's vertical-acceleration check after the step's fusions (zuav.models.estimator), its alarm
        when bad_acc_vertical is declared and an event for each height reset it causes."""
        self._vertical_accel_events(self.ekf.check_vertical_accel(t, self.dt, imu.accel_clipped), t)

    def _vertical_accel_events(self, reset: np.ndarray, t: float) -> None:
        ekf = self.ekf
        if ekf.any_newly_bad:
            self.detectors.alarm(ekf.newly_bad.copy(), "bad_acc_vertical", t, "vertical innovations say the inertial solution is "
                                 "falling (EKF2 bad_acc_vertical)")
            self._detector_events()
        if ekf.any_height_reset:
            self.autopilot.events.extend(
                Event(t, int(i), "height_reset", f"height reset to the {ekf.height_reset_to[i]} height: the vertical "
                                                 "solution failed (EKF2 isHeightResetRequired)")
                for i in np.flatnonzero(reset))

    def _vote(self, a, b):
        sel = self.imu_selector
        out = sel.choose(self.dt, a, b)
        if sel.disagreeing.any():
            self.detectors.alarm(sel.disagreeing, "imu_vote", self.t, "the IMUs' gyros disagree beyond EKF2_SEL_IMU_RAT")
        for i, which, why in sel.switches:
            self.autopilot.events.append(Event(self.t, i, "imu_switch", f"to IMU {which + 1}: {why}"))
        sel.switches.clear()
        self._detector_events()
        return out

    def _detector_events(self) -> None:
        if self.detectors.new_alarms:
            self.autopilot.events.extend(Event(self.t, i, "alarm", f"{name}: {detail}")
                                         for i, name, detail in self.detectors.take_alarms())

    def control(self) -> None:
        if self.external_control is not None:  # an external autopilot (zuav.mavlink.hil) flies it
            self.thrust_cmd[:] = self.external_control(self)
            if self.referee.any_crashed:
                self.thrust_cmd[self.referee.crashed] = 0.0
            return
        ap, p = self.autopilot, self.params
        if self._truth_view:
            pos, vel, euler, rates = self.state[:, 0:3], self.state[:, 6:9], self.state[:, 3:6], self.state[:, 9:12]
            rot, force, bias = self.rot, self.specific_force, self._zero_bias
        else:
            ekf = self.ekf
            pos, vel, euler, rates = ekf.pos, ekf.vel, ekf.euler, ekf.rates
            rot, force, bias = ekf.rot, self._imu_accel, ekf.accel_bias
        # the wind, from the accelerometer, attitude and the rotor thrusts last asked for (after the
        # mixer's saturation), fed forward below; held while the feet are on the ground (below 10 cm)
        if not self.terrain.flat:  # its feet on the ground: by the height above the terrain on its map
            above = pos.copy()
            above[:, 2] = ap.height(pos)
        else:
            above = pos
        observe_wind(rot, force, bias, above, vel, self.thrust_cmd, p.mass, p.drag_linear, ap.armed, 0.1,
                     self.dt / self._wind_tau, self.wind_estimate)
        if self.k % self.div_autopilot == 0:
            if self._truth_view:
                eph, ok = np.zeros(self.n), np.ones(self.n, dtype=bool)
            else:  # a filter without aiding for EKF2_NOAID_TOUT has no usable position either
                eph, ok = self.ekf.pos_sigma_h, self.ekf.initialised & ~self.ekf.aiding_timed_out(self.t)
            ap.wind_estimate[:] = self.wind_estimate
            ap.update(self.t, pos, vel, eph, ok, self.wrench[:, 0] * rot[:, 2, 2], self.div_autopilot * self.dt,
                      self.saturated)
            if self.swarm is not None:
                self._flock(self.t, pos, vel)
            if self.avoidance is not None and self.k % self.div_avoid == 0:
                self.avoidance.tick(self.t, ap, pos, self.lidar_tracks, self._known_drones)
        ap.setpoints(self.t, pos, self.dt)
        track(self.gain, p.mass, p.gravity, p.drag_linear, self.limits, pos, vel, euler, rates, ap.p_ref, ap.v_ref, ap.a_ref,
              ap.yaw_ref, ap.armed, self.integral, self.saturated, self.dt, self.wind_estimate, self.wrench)
        mix(self.wrench, self._p, self.thrust_cmd)
        if self.referee.any_crashed:  # a crashed vehicle stays down, whoever flies it
            self.thrust_cmd[self.referee.crashed] = 0.0

    def advance(self) -> None:
        if self.wind_field.varies:  # its profile by the height above the ground
            height = self.state[:, 2] if self.terrain.flat else self.state[:, 2] - self.terrain.heights(self.state)
            self.wind = self.wind_field.step(height, self.state[:, 6:9], self.dt)
        if self._arrays is not None:  # the same RK4 step (zuav.runtime.stack_kernels)
            dynamics_step(self._arrays, self.wind)
            self.k += 1
            return
        step_dynamics(self.state, self.motors, self.thrust_cmd, self.wind, self._p, self.dt, self.landed,
                      self.specific_force, self.rot, self.mean_rates, self.terrain.grid, self.terrain.hdr)
        self.k += 1

    def step(self, effects: Effects | None = None, observe: Callable[["VehicleStack"], None] | None = None) -> None:
        """One physics step of every vehicle: the only place the step order lives.

        Sensors sample the truth at t with ``effects`` (default: the stack's ``effects``); the EKF
        predicts and fuses; the autopilot ticks at its rate; the controller computes rotor thrusts;
        the run metrics are updated; ``observe(stack)`` sees that state (what runtimes log or publish:
        the readings of this step, the setpoint at t); RK4 advances the truth to t + dt.
        """
        effects = self.effects if effects is None else effects
        k = self.k
        fused = self._fused and self.external_control is None  # (zuav.runtime.stack_kernels)
        if fused and self._arrays is None:
            self._arrays = step_arrays(self)
        if not self.full_loop:
            pass
        elif (fused and k > 0 and not effects.acoustic and not self.imu.faults.tracking
              and effects.fault("imu") is None and (self._imu_only[k % len(self._imu_only)]
                                                    or self._sensor_steps[k % len(self._sensor_steps)])):
            if self._imu_only[k % len(self._imu_only)]:  # only the IMU is due (else it and the 50-Hz sensors)
                self._estimate_imu_only()
            else:
                self._estimate_sensors(effects, self._sensor_steps[k % len(self._sensor_steps)] == 2)
        else:
            self.estimate(self.sense(effects))
        ap, ekf, ref = self.autopilot, self.ekf, self.referee
        if fused and k % self.div_autopilot:
            self._control_off_tick()
        else:
            self.control()
            self.metrics.update(self.state[:, 0:3], ekf.pos, ap.p_ref, ap.armed, ekf.initialised, self.saturated,
                                self.dt, ap.touchdown)  # tracking: armed and not touching down
            ref.check(self.t, self.state, ap.mode, ap.armed)
        if ref.new_crashes:
            self.apply_crashes()
        if self.k % self.div_autopilot == 0:
            ref.check_geofence(self.t, self.state[:, 0:3])
        if self.full_loop and self.k % self.div_autopilot == 0:
            self.metrics.consistency(self.state[:, 0:3], ekf.pos, ekf.cov[:, 0:3, 0:3], ekf.initialised)
        if effects is not self._logged_effects:  # a new effects input (once per lockstep step)
            self._logged_effects = effects
            if effects.sources or self.attack_log.open:
                self.attack_log.update(self.t, effects.sources)
                start = self.detectors.attack_start  # time to detect counts from each vehicle's first attack
                for _, _, reached in effects.sources:
                    np.minimum(start, np.where(reached, self.t, np.inf), out=start)
        if observe is not None:
            observe(self)
        self.advance()

    # -- seeing, avoiding, talking ----------------------------------------------------------------
    def lidar_points(self, i: int) -> np.ndarray | None:
        """(P, 3) vehicle i's last lidar returns in ENU, placed with its estimate (None: no lidar)."""
        if self.last_scan is None or not self.lidar.fitted[i]:
            return None
        ranges, pos, rot = self.last_scan
        return self.lidar.points_enu(ranges[i], pos[i], rot[i])

    def lidar_tracks(self, i: int) -> tuple[np.ndarray, np.ndarray] | None:
        """Vehicle i's last returns and their velocities from the scan before (zuav.models.avoidance)."""
        if i in self._tracked:
            return self._tracked[i]
        pts = self.lidar_points(i)
        if pts is None:
            return None
        prev = None
        if self.prev_scan is not None:
            ranges, pos, rot = self.prev_scan
            prev = self.lidar.points_enu(ranges[i], pos[i], rot[i])
        out = (pts, track_returns(pts, prev, 1.0 / self.lidar.rate_hz))
        self._tracked[i] = out
        return out

    def _known_drones(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """The drones vehicle i knows of, predicted to now: those it hears on the inter-UAV network and (a
        distributed UAV with rid_separation) those it hears on Remote ID."""
        pos, vel = (np.zeros((0, 3)), np.zeros((0, 3))) if self.swarm is None else self.swarm.known(i, self.t)
        rid = self.heard_rid[i]
        if rid:
            pos = np.concatenate([pos, np.array([p + v * (self.t - t) for t, p, v in rid])])
            vel = np.concatenate([vel, np.array([v for _, _, v in rid])])
        return pos, vel

    def exchange(self, emissions_of=lambda group: (), twin: "VehicleStack | None" = None,
                 forged_of=lambda group: ()) -> None:
        """At a lockstep boundary (batch runtimes): the lidar sees the vehicles where they are now, the
        broadcasts of this boundary go through the channel (``emissions_of(group)``: the RF in effect over
        the step from now in that variant's world), and what is due is delivered. A twin hears and sees the
        same."""
        if self.lidar is None and self.swarm is None:
            return
        truth = self.state[:, 0:3]
        groups = self.referee.groups
        for st in (self, twin) if twin is not None else (self,):
            if st.lidar is not None:
                st.lidar.group = groups
                st.lidar.set_peers(truth, np.arange(self.n), groups)
        if self.swarm is not None:
            sw = self.swarm
            got = sw.exchange(self.t, self.ekf.pos, self.ekf.vel, truth, emissions_of, groups)
            if twin is not None and twin.swarm is not None:  # the real broadcasts; a forged one is the attack's
                for row, sender, msg in got:
                    twin.swarm.neighbours[row].offer(sender, msg)
            for g in sorted({int(x) for x in groups}):  # forged broadcasts of the step before, after the real ones
                for f in forged_of(g):
                    # the drone it names, in this world (two-way ranging reaches it, not the injector)
                    named = [j for j in np.flatnonzero(groups == g) if sw.ids[j] == f.claimed]
                    for r in np.flatnonzero(sw.talks & (groups == g)):
                        if f.claimed != sw.ids[r]:
                            sw.inject(int(r), f, truth[r], list(emissions_of(g)), self.ekf.pos[r],
                                      truth[named[0]] if named else None)
            self.swarm.deliver(self.t)

    def _flock(self, t: float, pos: np.ndarray, vel: np.ndarray) -> None:
        """The flock's vehicles in a mission fly the flocking velocity toward their current waypoint
        (zuav.models.swarm), a primitive to it every autopilot tick; their waypoints are reached within
        [flock].goal_radius_m."""
        ap, sw, spec = self.autopilot, self.swarm, self.scenario.flock
        for t_ev, row, kind, detail in sw.events:
            ap.events.append(Event(t_ev, row, kind, detail))
        sw.events.clear()
        rows = np.flatnonzero(sw.flocks & ap.armed & (ap.mode == MISSION) & ~ap.touchdown)
        rows = [int(i) for i in rows if ap.queue[i]]
        if not rows:
            return
        want, keep = [], []
        p = ap.params
        for i in rows:
            goal = np.asarray(ap.queue[i][0], float)
            if math.hypot(*(goal[0:2] - pos[i, 0:2])) < spec.goal_radius_m and abs(goal[2] - pos[i, 2]) < 2.0:
                ap.target_reached(i, t)  # the mission's own bookkeeping (its follow-up after the last one)
                if not ap.queue[i]:
                    continue
                goal = np.asarray(ap.queue[i][0], float)
            sw.check(i, t)
            nb_pos, nb_vel = sw.known(i, t)
            v = flock_velocity(pos[i], vel[i], goal, nb_pos, nb_vel, spec)
            v[2] = float(np.clip(0.8 * (goal[2] - pos[i, 2]), -p.descent_speed, p.climb_speed))
            want.append(v)
            keep.append(i)
        if not keep:
            return
        idx = np.array(keep)
        vf = np.array(want)
        prim = planner.generate(ap.p_ref[idx], ap.v_ref[idx], ap.a_ref[idx], ap.p_ref[idx], vf, 0.0, FLOCK_LEG_S,
                                fix_pos=False)
        for row, i in enumerate(keep):
            ap._install(i, t, prim, row)
            ap.post_vel[i] = vf[row]
            ap.steered[i] = True
            ap.leg_active[i] = True
            ap.target[i] = ap.queue[i][0]

    def steer(self, rows, velocity: np.ndarray) -> np.ndarray:
        """Velocity setpoints for the vehicles in ``rows`` now (zuav.models.autopilot.Autopilot.steer): what
        the ``velocity`` command does, for many vehicles at once."""
        return self.autopilot.steer(rows, self.t, velocity)

    def respawn(self, rows, pos: np.ndarray) -> None:
        """Put the vehicles in ``rows`` back in the air at ``pos`` (ENU m, one row each), at rest and level
        with their yaw, rotors at hover, holding there; their filters start again on the truth and the
        referee takes them as flying. A learning environment's restart of one vehicle of a stack
        (zuav.gym.vector), not physics: the sensors keep their biases and their random streams."""
        rows = np.asarray(rows, dtype=np.int64).reshape(-1)
        pos = np.asarray(pos, float).reshape(-1, 3)
        if rows.size == 0:
            return
        p = self.params
        t = self.t
        for row, i in enumerate(rows):
            yaw = float(self.state[i, 5])
            self.state[i] = 0.0
            self.state[i, 0:3] = pos[row]
            self.state[i, 5] = yaw
            self.motors[i] = self.thrust_cmd[i] = p.hover_thrust / 4.0
            self.landed[i] = self.saturated[i] = False
            self.specific_force[i] = (0.0, 0.0, p.gravity)
            self.mean_rates[i] = self.integral[i] = self.wind_estimate[i] = 0.0
            self.referee.revive(int(i))
            self.autopilot.respawn(int(i), t, pos[row], yaw)
        self.rot[rows] = rotation_matrices(self.state[rows, 3:6])
        self.ekf.restart(rows, self.state[rows, 0:3], self.state[rows, 6:9], self.rot[rows], t)

    def apply_crashes(self) -> None:
        """The referee's new crashes: the motors stop and stay stopped (zuav.models.referee)."""
        for i, detail in self.referee.take_crashes():
            self.autopilot.crash(i, self.t, detail)

    def judge_vehicles(self) -> None:
        """At a lockstep step's boundary (batch runtimes; the distributed UAV judges itself against the
        truth it hears): every vehicle against the others since the last boundary."""
        now = self.state[:, 0:3].copy()
        if self._judged_t is not None and self.n > 1 and self.t > self._judged_t:
            self.referee.pairs(self._judged_t, self.t, self._judged_pos, now)
            if self.referee.new_crashes:
                self.apply_crashes()
        self._judged_t, self._judged_pos = self.t, now

    def run(self, steps: int, effects: Effects | None = None,
            observe: Callable[["VehicleStack"], None] | None = None) -> None:
        for _ in range(steps):
            self.step(effects, observe)
