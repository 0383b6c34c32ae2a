"""Autopilot: flight modes, missions flown leg by leg through the planner, land detection, failsafes.

It flies on the *estimate*, never on truth (DESIGN.md §5). Every flight task is a queue of target
points followed by an action: a mission is its waypoints then LAND (or RTL / HOLD), a takeoff the
point above the vehicle then MISSION or HOLD, a return to launch the climb, the flight home, then LAND.
A leg is one rest-to-rest motion primitive from the current *setpoint* state (so the reference stays
continuous) to the next target; its duration respects PX4's default speed and acceleration limits and
passes the planner's thrust, body-rate and floor-plane tests. Stopping (HOLD) uses a primitive with a
free end position, fixed zero end velocity and acceleration.

Mode logic runs at a lower rate than control (PX4's commander/navigator run at tens of Hz); the
setpoint is sampled at the control rate by :func:`sample_setpoints`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import math

import numba
import numpy as np

from zuav.models import planner

from zuav.models.modes import (COMMAND_KINDS, END_ACTIONS, GROUND_COMMANDS, HOLD, LAND, MISSION, MODE_NAMES,  # noqa: F401
                               ON_GROUND, RTL, TAKEOFF, THEN_HOLD, THEN_LAND, THEN_MISSION, THEN_RTL)

COMMANDS = COMMAND_KINDS
# [D] a velocity setpoint is reached over this (smooth at MPC_ACC_HOR for the speeds asked; the flock's
# FLOCK_LEG_S in zuav.runtime.stack is the same choice)
OFFBOARD_LEG_S = 1.0


@dataclass(frozen=True)
class AutopilotParams:
    cruise_speed: float = 5.0  # m/s, PX4 MPC_XY_CRUISE
    horizontal_accel: float = 3.0  # m/s^2, PX4 MPC_ACC_HOR
    climb_speed: float = 3.0  # m/s, PX4 MPC_Z_VEL_MAX_UP
    descent_speed: float = 1.5  # m/s, PX4 MPC_Z_VEL_MAX_DN
    vertical_accel: float = 3.0  # m/s^2, PX4 MPC_ACC_DOWN_MAX (MPC_ACC_UP_MAX is 4)
    land_speed: float = 0.7  # m/s, PX4 MPC_LAND_SPEED
    land_slow_alt: float = 2.0  # m, PX4 MPC_LAND_ALT2 default is 2 m (slow descent below it)
    touchdown_speed: float = 0.3  # m/s [D] descent kept after the landing leg until the land detector fires
    acceptance_radius: float = 2.0  # m, PX4 NAV_ACC_RAD
    # flying through a waypoint (PX4 FlightTaskAutoLineSmoothVel::_getSpeedAtTarget): only when the
    # altitude stays within NAV_MC_ALT_RAD, at sqrt(a R tan(alpha / 2)) (TrajMath computeMaxSpeedInWaypoint,
    # alpha the angle between the legs, R the acceptance radius) with a = MPC_XY_TRAJ_P x MPC_ACC_HOR
    through_alt_rad: float = 0.8  # m, PX4 NAV_MC_ALT_RAD
    turn_accel_scale: float = 0.5  # PX4 MPC_XY_TRAJ_P
    jerk: float = 4.0  # m/s^3, PX4 MPC_JERK_AUTO (the speed a leg may still stop from: computeMaxSpeedFromDistance)
    fly_through: bool = True  # [D] False: every waypoint a stop (rest-to-rest legs, zuav before issue #18)
    land_trigger_s: float = 1.0  # s, PX4 LNDMC_TRIG_TIME
    land_max_vz: float = 0.5  # m/s, PX4 LNDMC_Z_VEL_MAX
    land_thrust_ratio: float = 0.6  # [D] collective below this fraction of hover thrust means ground contact
    failsafe_eph_m: float = 5.0  # m, PX4 COM_POS_FS_EPH: position estimate unusable above this
    failsafe_hold_s: float = 5.0  # s, PX4 COM_FAIL_ACT_T: hold before the failsafe action (land)
    rtl_altitude: float = 30.0  # m [D] (PX4's RTL_RETURN_ALT is 60 m, high for small scenarios)
    thrust_min: float = 2.0  # m/s^2 mass-normalised, planner feasibility [D] (keeps attitude authority)
    thrust_max: float = 16.0  # m/s^2, 80 % of the default vehicle's 20 N / 1 kg, leaving margin to control
    body_rate_max: float = 10.0  # rad/s [D], well inside the gyro range
    min_leg_s: float = 1.0  # s [D]
    planning_tilt_deg: float = 30.0  # [D] tilt a leg may use against the wind, leaving 15 deg of MPC_TILTMAX_AIR
    #   to the controller for gusts and corrections
    min_ground_speed: float = 1.0  # m/s [D] slowest leg the wind may force
    min_headway: float = 0.2  # m/s [D] toward the target: held at the tilt limit with less is "not getting there"
    saturation_timeout_s: float = 20.0  # s [D] held back by the tilt limit this long (leaky timer): give up. Longer
    #   than light turbulence's gusts beyond the limit last (L_u / V ~ 10 s at 12 m in 7 m/s, MIL-F-8785C)
    mean_wind_tau_s: float = 30.0  # s [D] averaging time of the mean wind estimate (3x the Dryden u gust's L_u / V)
    mean_wind_min_height: float = 6.0  # m [D] averaged from about 20 ft up (MIL-F-8785C's shear reference height)
    mean_wind_margin: float = 0.97  # [D] mean wind beyond this fraction of the hold airspeed: cannot hold; land
    mean_wind_min_weight: float = 0.5  # [D] the mean wind counts once its weight 1 - exp(-t/tau) passes this
    #   (about 21 s of history at mean_wind_tau_s = 30 s)
    planning_air_fraction: float = 0.85  # [D] airspeed a leg may plan for in steady wind, as a fraction of the hold
    #   airspeed (40 deg of 45: the rest for the primitive's accelerations and corrections)
    gust_margin_sigmas: float = 2.0  # [D] ... less this many standard deviations of the measured gusts, but never
    #   less than planning_tilt_deg allows
    leg_timeout_s: float = 30.0  # s [D] past a leg's planned end without reaching its target: give the leg up
    xy_err_max: float = 2.0  # m, PX4 MPC_XY_ERR_MAX: the trajectory waits for a vehicle this far behind it
    disarm_preflight_s: float = 10.0  # s, PX4 COM_DISARM_PRFLT: armed on the ground without taking off


@dataclass
class Event:
    t: float
    vehicle: int  # index in the batch
    kind: str
    detail: str


def _max_speed_from_distance(jerk: float, accel: float, distance: float, final_speed: float) -> float:
    """The fastest a vehicle may go and still slow to final_speed within distance (PX4 TrajMath
    computeMaxSpeedFromDistance: a constant deceleration after a jerk-limited ramp)."""
    b = 4.0 * accel * accel / jerk
    c = -2.0 * accel * distance - final_speed * final_speed
    return max(0.5 * (-b + math.sqrt(b * b - 4.0 * c)), final_speed)


@numba.njit(cache=True)
def sample_setpoints(t, t_start, duration, p0, v0, a0, alpha, beta, gamma, post_vel, p_ref, v_ref, a_ref):
    """Sample every vehicle's current primitive at time t; past its end, hold (or keep post_vel)."""
    for v in range(p0.shape[0]):
        tau = t - t_start[v]
        extra = 0.0
        if tau > duration[v]:
            extra = tau - duration[v]
            tau = duration[v]
        elif tau < 0.0:
            tau = 0.0
        for i in range(3):
            al, be, ga = alpha[v, i], beta[v, i], gamma[v, i]
            p_ref[v, i] = (al / 120.0 * tau ** 5 + be / 24.0 * tau ** 4 + ga / 6.0 * tau ** 3
                           + a0[v, i] / 2.0 * tau ** 2 + v0[v, i] * tau + p0[v, i]) + post_vel[v, i] * extra
            v_ref[v, i] = (al / 24.0 * tau ** 4 + be / 6.0 * tau ** 3 + ga / 2.0 * tau ** 2 + a0[v, i] * tau
                           + v0[v, i])
            a_ref[v, i] = al / 6.0 * tau ** 3 + be / 2.0 * tau ** 2 + ga * tau + a0[v, i]
            if extra > 0.0 and post_vel[v, i] != 0.0:  # past its end the setpoint moves at post_vel
                v_ref[v, i] = post_vel[v, i]


@numba.njit(cache=True)
def stretch_time(t_start, p_ref, v_ref, pos, armed, mode, dt, err_max):
    """Slow the trajectory's clock for vehicles behind it, as PX4's PositionSmoothing does.

    The time a setpoint advances in dt is dt (1 - min(e / MPC_XY_ERR_MAX, 1)), e the horizontal distance
    from the vehicle to the setpoint, unless the vehicle is ahead of it (setpoint - vehicle against the
    setpoint's velocity). The untaken time moves the primitive's start later. Take-off and landing are
    not stretched: PX4 climbs off the ground on its own take-off ramp and descends at MPC_LAND_SPEED,
    whatever the horizontal error (a landing in wind too strong to hold must still come down).
    """
    for v in range(t_start.shape[0]):
        if not armed[v] or mode[v] == TAKEOFF or mode[v] == LAND:
            continue
        ex = p_ref[v, 0] - pos[v, 0]
        ey = p_ref[v, 1] - pos[v, 1]
        if ex * v_ref[v, 0] + ey * v_ref[v, 1] < 0.0:
            continue
        stretch = 1.0 - min(np.sqrt(ex * ex + ey * ey) / err_max, 1.0)
        t_start[v] += dt * (1.0 - stretch)


@numba.njit(cache=True)
def quiet_tick(t, dt, lim, armed, leg_active, t_start, duration, failsafe, mode, ready, ready_since, takeoff_time,
               est_ok, est_eph, failsafe_since, est_pos, est_vel, target, post_vel, steered, touchdown, collective,
               land_timer, new_timer):
    """True when no vehicle meets any condition of Autopilot.update's mode logic in this tick (nearly every
    tick): the tick then only advances the land detector's timers (new_timer). The conditions are the
    update's own, in its terms; lim holds its limits (Autopilot._tick_limits)."""
    leg_timeout, disarm_s, fs_eph, fs_hold, acc, land_vz, land_collective, land_trigger = (
        lim[0], lim[1], lim[2], lim[3], lim[4], lim[5], lim[6], lim[7])
    quiet = True
    for i in range(armed.shape[0]):
        a = armed[i]
        if a and leg_active[i] and t > t_start[i] + duration[i] + leg_timeout and not failsafe[i] and mode[i] != LAND:
            quiet = False
        if ready[i] and t - ready_since[i] >= disarm_s and takeoff_time[i] > t:
            quiet = False
        if not a and t >= takeoff_time[i] and est_ok[i]:
            quiet = False
        if a and not failsafe[i] and (est_eph[i] > fs_eph or not est_ok[i]):
            quiet = False
        if failsafe[i] and a and mode[i] == HOLD and t - failsafe_since[i] >= fs_hold:
            quiet = False
        if a and leg_active[i] and t_start[i] + duration[i] <= t and not steered[i]:
            d0, d1, d2 = est_pos[i, 0] - target[i, 0], est_pos[i, 1] - target[i, 1], est_pos[i, 2] - target[i, 2]
            near = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) <= acc or (mode[i] == LAND and abs(d2) <= acc)
            through = abs(post_vel[i, 0]) + abs(post_vel[i, 1]) + abs(post_vel[i, 2]) > 0.0
            if near or (through and mode[i] != LAND):
                quiet = False
        contact = a and touchdown[i] and abs(est_vel[i, 2]) < land_vz and collective[i] < land_collective
        new_timer[i] = land_timer[i] + dt if contact else 0.0
        if new_timer[i] >= land_trigger:
            quiet = False
    return quiet


@numba.njit(cache=True)
def average_wind(wind_sum, wind_var, weight, wind_estimate, armed, height, min_height, a, limit2, min_weight, strong,
                 matured):
    """Advance every vehicle's mean wind and gust variance (exponentially weighted, with their weight, by
    a, from min_height up; reset while disarmed); set strong where the mean's square passes limit2 once
    min_weight of history exists, and matured where the weight passed min_weight just now. Returns how
    many are strong and how many matured."""
    count = 0
    fresh = 0
    for v in range(wind_sum.shape[0]):
        strong[v] = False
        matured[v] = False
        if not armed[v]:
            wind_sum[v, 0] = wind_sum[v, 1] = wind_var[v] = weight[v] = 0.0
            continue
        if height[v] >= min_height:
            wind_sum[v, 0] += a * (wind_estimate[v, 0] - wind_sum[v, 0])
            wind_sum[v, 1] += a * (wind_estimate[v, 1] - wind_sum[v, 1])
            if weight[v] <= min_weight < weight[v] + a * (1.0 - weight[v]):
                matured[v] = True
                fresh += 1
            weight[v] += a * (1.0 - weight[v])
            dx = wind_estimate[v, 0] - wind_sum[v, 0] / weight[v]
            dy = wind_estimate[v, 1] - wind_sum[v, 1] / weight[v]
            wind_var[v] += a * (dx * dx + dy * dy - wind_var[v])
        if weight[v] > min_weight:
            mx, my = wind_sum[v, 0] / weight[v], wind_sum[v, 1] / weight[v]
            if mx * mx + my * my > limit2:
                strong[v] = True
                count += 1
    return count, fresh


class Autopilot:
    """Mode logic of N vehicles. Per-vehicle work happens only for vehicles whose state changes."""

    def __init__(self, params: AutopilotParams, home: np.ndarray, yaw: np.ndarray, hover_thrust: float,
                 terrain=None) -> None:
        n = home.shape[0]
        self.params = params
        # the ground on the vehicle's map (zuav.models.scene.Terrain; None: the plane z = 0): where a landing
        # ends, what "above the ground" means for a leg and for the wind's profile
        self.terrain = terrain if terrain is not None and not terrain.flat else None
        self.n = n
        self.hover_thrust = hover_thrust
        self._limits_of: tuple | None = None  # (params, hover thrust, their limits for quiet_tick)
        self.home = home.copy()
        self.mode = np.full(n, ON_GROUND, dtype=np.int64)
        self.armed = np.zeros(n, dtype=bool)  # flying a task (motors under control)
        self.ready = np.zeros(n, dtype=bool)  # armed on the ground, waiting to take off (arm command)
        self.ready_since = np.zeros(n)
        self.yaw_ref = yaw.copy()
        self.t_start = np.zeros(n)  # moves later while the vehicle is behind its setpoint (stretch_time)
        self.duration = np.ones(n)
        self.legs = np.zeros(n, dtype=np.int64)  # primitives installed so far (a new leg is a new number)
        self.p0 = home.copy()
        self.v0 = np.zeros((n, 3))
        self.a0 = np.zeros((n, 3))
        self.alpha = np.zeros((n, 3))
        self.beta = np.zeros((n, 3))
        self.gamma = np.zeros((n, 3))
        self.post_vel = np.zeros((n, 3))
        self.p_ref = home.copy()
        self.v_ref = np.zeros((n, 3))
        self.a_ref = np.zeros((n, 3))
        self.queue: list[list[np.ndarray]] = [[] for _ in range(n)]
        self.then = np.full(n, THEN_HOLD, dtype=np.int64)
        self.target = home.copy()
        self.leg_active = np.zeros(n, dtype=bool)
        self.touchdown = np.zeros(n, dtype=bool)
        self.land_timer = np.zeros(n)
        self.failsafe = np.zeros(n, dtype=bool)
        self.failsafe_since = np.zeros(n)
        self.takeoff_time = np.full(n, np.inf)
        self.takeoff_alt = np.full(n, 10.0)
        self.missions: list[np.ndarray] = [np.zeros((0, 3)) for _ in range(n)]
        self.mission_end = np.full(n, THEN_LAND, dtype=np.int64)
        self.mission_progress = np.zeros(n, dtype=np.int64)  # waypoints reached
        self.mission_active = np.zeros(n, dtype=bool)
        self.takeoff_then_mission = np.ones(n, dtype=bool)  # a take-off command ends in hold (PX4), the scenario's in its mission
        self.events: list[Event] = []
        self.saturated_for = np.zeros(n)
        self._new_timer = np.zeros(n)
        self.wind_estimate = np.zeros((n, 3))  # ENU m/s, set by the runtime: the controller's disturbance estimate
        self.max_airspeed = np.inf  # set by the runtime: g tan(planning tilt) m / KDV
        self.hold_airspeed = np.inf  # set by the runtime: g tan(MPC_TILTMAX_AIR) m / KDV, the strongest wind held
        # mean wind: an exponentially weighted mean of wind_estimate with its weight (bias-corrected, so that
        # it is the plain mean of what was seen until mean_wind_tau_s has passed)
        self._wind_sum = np.zeros((n, 2))
        self._wind_weight = np.zeros(n)
        self._wind_var = np.zeros(n)  # weighted mean square of the gusts about the mean (horizontal)
        self._strong = np.zeros(n, dtype=bool)
        self._matured = np.zeros(n, dtype=bool)
        self._pending: list[int] = []
        # a waypoint to be flown through that the vehicle was not near when its leg ended (a gust held it
        # back): the next plan stops on it instead
        self.stop_next = np.zeros(n, dtype=bool)
        # a planner outside the mission logic flies this leg (avoidance's candidate, the flock's velocity):
        # the leg's end does not advance the task; that planner hands the leg back
        self.steered = np.zeros(n, dtype=bool)

    # -- configuration and commands ----------------------------------------------------------
    def set_mission(self, i: int, waypoints: np.ndarray, takeoff_time: float, takeoff_alt: float,
                    end: str = "land") -> None:
        self.missions[i] = np.asarray(waypoints, float).reshape(-1, 3)
        self.takeoff_time[i] = takeoff_time
        self.takeoff_alt[i] = takeoff_alt
        self.mission_end[i] = END_ACTIONS[end]

    def _set_mode(self, i: int, mode: int, t: float, detail: str = "") -> None:
        if self.mode[i] != mode:
            self.events.append(Event(t, i, "mode", f"{MODE_NAMES[self.mode[i]]}->{MODE_NAMES[mode]}"
                                     + (f" ({detail})" if detail else "")))
            self.mode[i] = mode

    def command(self, i: int, t: float, kind: str, target=None, altitude: float | None = None,
                waypoints=None, speed: float | None = None, mission_end: str | None = None,
                velocity=None) -> None:
        """High-level commands (what the bus 'cmd' key and ground stations send), dispatched through
        the table below; their arguments are checked before this (zuav.models.commands)."""
        handler = _COMMAND_TABLE.get(kind)
        if handler is None:
            raise ValueError(f"unknown command {kind!r}; expected one of {', '.join(COMMAND_KINDS)}")
        if kind == "velocity":  # a stream of setpoints: flown while holding in the air, else ignored (PX4),
            handler(self, i, t, velocity=velocity)  # without a command_rejected event per setpoint
            return
        if not self.armed[i] and kind not in GROUND_COMMANDS:
            self.events.append(Event(t, i, "command_rejected", f"{kind}: vehicle is on the ground"))
            return
        handler(self, i, t, target=target, altitude=altitude, waypoints=waypoints, speed=speed,
                mission_end=mission_end, velocity=velocity)
        self._plan_pending(t)

    def ground(self, pos: np.ndarray) -> np.ndarray:
        """(N,) the ground's height on the map under each of pos (N, >=2)."""
        if self.terrain is None:
            return np.zeros(len(pos))
        return self.terrain.heights(pos)

    def height(self, pos: np.ndarray) -> np.ndarray:
        """(N,) the height above the ground on the map of each of pos (N, 3)."""
        return pos[:, 2] if self.terrain is None else pos[:, 2] - self.terrain.heights(pos)

    def set_params(self, **changes) -> None:
        """Change tuning parameters in flight (MAVLink PARAM_SET, DO_CHANGE_SPEED); the next leg uses them."""
        from dataclasses import replace

        self.params = replace(self.params, **changes)

    def _cmd_takeoff(self, i, t, altitude=None, **_):
        if not self.armed[i]:
            # a commanded altitude is above the take-off point (PX4's MIS_TAKEOFF_ALT, relative to home)
            self.takeoff_alt[i] = self.home[i, 2] + altitude if altitude is not None else self.takeoff_alt[i]
            self.takeoff_time[i] = t
            self.mission_active[i] = False
            self.takeoff_then_mission[i] = False

    def _cmd_arm(self, i, t, **_):
        if not self.armed[i] and not self.ready[i]:
            self.ready[i] = True
            self.ready_since[i] = t
            self.events.append(Event(t, i, "armed", "on the ground"))

    def _cmd_disarm(self, i, t, **_):
        if self.armed[i]:
            self.events.append(Event(t, i, "command_rejected", "disarm: vehicle is in the air (a forced disarm "
                                                               "is terminate)"))
        elif self.ready[i]:
            self.ready[i] = False
            self.events.append(Event(t, i, "disarmed", "on the ground"))

    def _cmd_terminate(self, i, t, **_):
        """Motors off now, wherever the vehicle is (PX4's forced disarm, MAV_CMD_DO_FLIGHTTERMINATION)."""
        airborne = bool(self.armed[i])
        self.ready[i] = False
        self.takeoff_time[i] = np.inf
        if airborne:
            self.armed[i] = False
            self.queue[i] = []
            self.leg_active[i] = False
            self.touchdown[i] = False
            self.mission_active[i] = False
            self.events.append(Event(t, i, "terminated", "motors stopped in the air"))
            self._set_mode(i, ON_GROUND, t, "terminated")

    def crash(self, i: int, t: float, detail: str) -> None:
        """The referee found vehicle i crashed (zuav.models.referee): motors off, nothing flies it again."""
        self.ready[i] = False
        self.takeoff_time[i] = np.inf
        self.armed[i] = False
        self.queue[i] = []
        self.leg_active[i] = False
        self.touchdown[i] = False
        self.mission_active[i] = False
        self.post_vel[i] = 0.0
        self.steered[i] = False
        self.events.append(Event(t, i, "crashed", detail))
        self._set_mode(i, ON_GROUND, t, "crashed")

    def steer(self, rows, t: float, velocity) -> np.ndarray:
        """Velocity setpoints from outside the mission logic (PX4's offboard velocity setpoints: the
        ``velocity`` command, zuav.gym's actions): each vehicle in ``rows`` holding in the air flies a
        primitive from its current setpoint to ``velocity`` (ENU m/s, one row per vehicle) over
        OFFBOARD_LEG_S with a free end position, as the flock's legs are flown, and keeps that velocity
        until the next one. The horizontal speed is capped at the hold airspeed, climb and descent at
        MPC_Z_VEL_MAX_UP / _DN. A vehicle taking off, landing, returning, in a failsafe or down is not
        steered (PX4 leaves offboard for them). Returns the mask of the rows steered."""
        rows = np.asarray(rows, dtype=np.int64).reshape(-1)
        vel = np.array(velocity, float).reshape(-1, 3)
        ok = self.armed[rows] & (self.mode[rows] == HOLD) & ~self.touchdown[rows] & ~self.failsafe[rows] \
            & np.isfinite(vel).all(axis=1)
        if not ok.any():
            return ok
        idx, vf = rows[ok], vel[ok]
        p = self.params
        h = np.linalg.norm(vf[:, 0:2], axis=1)
        vf[:, 0:2] *= np.minimum(1.0, min(float(self.hold_airspeed), 1e9) / np.maximum(h, 1e-9))[:, None]
        vf[:, 2] = np.clip(vf[:, 2], -p.descent_speed, p.climb_speed)
        prim = planner.generate(self.p_ref[idx], self.v_ref[idx], self.a_ref[idx], self.p_ref[idx], vf, 0.0,
                                OFFBOARD_LEG_S, fix_pos=False)
        end = prim.position(prim.duration)
        for row, i in enumerate(idx):
            self._install(int(i), t, prim, row)
            self.post_vel[i] = vf[row]
            self.steered[i] = True
            self.leg_active[i] = True
            self.target[i] = end[row]
        return ok

    def _cmd_velocity(self, i, t, velocity=None, **_):
        self.steer([i], t, np.asarray(velocity, float).reshape(1, 3))

    def respawn(self, i: int, t: float, pos: np.ndarray, yaw: float) -> None:
        """The simulator puts vehicle i back in the air, holding at pos (a learning environment's restart of
        one vehicle of a stack, zuav.gym): armed, in hold, every task, failsafe and timer cleared."""
        p = np.asarray(pos, float).reshape(3)
        self.armed[i], self.ready[i], self.takeoff_time[i] = True, False, np.inf
        self.failsafe[i] = self.touchdown[i] = self.steered[i] = self.stop_next[i] = False
        self.leg_active[i] = self.mission_active[i] = False
        self.land_timer[i] = self.saturated_for[i] = 0.0
        self.queue[i] = []
        self.post_vel[i] = 0.0
        self.p_ref[i], self.v_ref[i], self.a_ref[i], self.yaw_ref[i] = p, 0.0, 0.0, yaw
        prim = planner.generate(p, np.zeros(3), np.zeros(3), p, 0.0, 0.0, self.params.min_leg_s, fix_pos=False)
        self._install(i, t, prim, 0)
        self.target[i] = p
        self.events.append(Event(t, i, "respawn", f"put back in the air at {np.round(p, 1).tolist()}"))
        self._set_mode(i, HOLD, t, "respawn")

    def _cmd_speed(self, i, t, speed=None, **_):
        self.set_params(cruise_speed=float(speed))
        self.events.append(Event(t, i, "speed", f"cruise speed {float(speed):.1f} m/s"))

    def _cmd_goto(self, i, t, target=None, **_):
        self._start_task(i, t, [np.asarray(target, float)], THEN_HOLD, HOLD, "goto")

    def _cmd_hold(self, i, t, **_):
        self._stop(i, t)
        self._set_mode(i, HOLD, t, "command")

    def _cmd_land(self, i, t, **_):
        self._land(i, t)

    def _cmd_rtl(self, i, t, **_):
        self._rtl(i, t)

    def _cmd_mission(self, i, t, waypoints=None, mission_end=None, **_):
        if waypoints is not None:
            self.missions[i] = np.asarray(waypoints, float).reshape(-1, 3)
        if mission_end is not None:
            self.mission_end[i] = END_ACTIONS[mission_end]
        if self.armed[i]:
            self._start_mission(i, t)
        else:
            self.takeoff_time[i] = min(self.takeoff_time[i], t)
            self.takeoff_then_mission[i] = True

    # what a finished task does next, per THEN_* action
    def _then_hold(self, i, t):
        self._set_mode(i, HOLD, t)

    def _then_land(self, i, t):
        self._land(i, t)

    def _then_mission(self, i, t):
        self._start_mission(i, t)

    def _then_rtl(self, i, t):
        self._rtl(i, t)

    # -- tasks ----------------------------------------------------------------------------------
    def _start_task(self, i, t, points, then, mode, detail=""):
        self.queue[i] = [np.asarray(q, float) for q in points]
        self.then[i] = then
        self.touchdown[i] = False
        self.post_vel[i] = 0.0
        self.stop_next[i] = False
        self.steered[i] = False
        self._set_mode(i, mode, t, detail)
        self._pending.append(i)

    def _start_mission(self, i, t):
        wps = self.missions[i]
        self.mission_active[i] = len(wps) > 0
        self.mission_progress[i] = 0
        self._start_task(i, t, list(wps), self.mission_end[i], MISSION)

    def _land(self, i, t, here=None):
        """Descend fast to the slow-down height, then at the landing speed to the ground (PX4's land
        mode slows to MPC_LAND_SPEED below MPC_LAND_ALT2); from the setpoint, or from ``here``."""
        if here is not None:  # start from where the vehicle is, not from a setpoint it cannot reach
            self.p_ref[i] = here
            self.v_ref[i] = 0.0
            self.a_ref[i] = 0.0
        sp = self.p_ref[i]
        ground = self.ground(sp[None, :])[0]
        pts = [np.array([sp[0], sp[1], ground])]
        if sp[2] > ground + self.params.land_slow_alt + 0.5:
            pts.insert(0, np.array([sp[0], sp[1], ground + self.params.land_slow_alt]))
        self._start_task(i, t, pts, THEN_HOLD, LAND)

    def _rtl(self, i, t):
        alt = max(self.p_ref[i, 2], self.home[i, 2] + self.params.rtl_altitude)  # RTL_RETURN_ALT: above home
        pts = [np.array([self.p_ref[i, 0], self.p_ref[i, 1], alt]), np.array([self.home[i, 0], self.home[i, 1], alt])]
        self._start_task(i, t, pts, THEN_LAND, RTL)

    def _stop(self, i, t):
        """Brake to rest along the current setpoint (free end position, zero end velocity/acceleration)."""
        p = self.params
        self.queue[i] = []
        self.leg_active[i] = False
        self.steered[i] = False
        speed = float(np.linalg.norm(self.v_ref[i]))
        duration = max(p.min_leg_s, 2.0 * speed / p.horizontal_accel)
        prim = planner.generate(self.p_ref[i], self.v_ref[i], self.a_ref[i], self.p_ref[i], 0.0, 0.0, duration,
                                fix_pos=False)
        self._install(i, t, prim, 0)
        self.target[i] = prim.position(prim.duration)[0]

    # -- planning -------------------------------------------------------------------------------
    def _plan_pending(self, t: float) -> None:
        """Plan the next leg of every vehicle whose task changed, all in one vectorised batch."""
        if not self._pending:
            return
        idx = np.array(sorted(set(self._pending)), dtype=np.int64)
        self._pending.clear()
        idx = idx[~self.steered[idx]]  # another planner flies these legs (it hands them back by clearing steered)
        has_goal = np.array([bool(self.queue[i]) for i in idx], dtype=bool)
        self.leg_active[idx[~has_goal]] = False
        idx = idx[has_goal]
        if idx.size == 0:
            return
        p = self.params
        goal = np.array([self.queue[i][0] for i in idx])
        start = self.p_ref[idx]
        up = goal[:, 2] >= start[:, 2]
        vz = np.where(up, p.climb_speed, p.descent_speed)
        vz = np.where((self.mode[idx] == LAND) & (goal[:, 2] <= self.ground(goal) + 1e-9), p.land_speed, vz)
        d = goal - start
        vertical = np.maximum.reduce([1.875 * np.abs(d[:, 2]) / vz,
                                      np.sqrt(10.0 / np.sqrt(3.0) * np.abs(d[:, 2]) / p.vertical_accel),
                                      np.full(idx.size, p.min_leg_s)])
        duration = np.maximum(
            planner.rest_to_rest_duration(np.hypot(d[:, 0], d[:, 1]), self._ground_speed(idx, d), p.horizontal_accel,
                                          p.min_leg_s), vertical)
        end_vel = self._through_velocity(idx, start, goal, d)
        # a mission leg that starts or ends moving (a waypoint flown through): long enough to stay within
        # cruise speed and MPC_ACC_HOR; every other leg is rest to rest, as before
        moving = (np.abs(end_vel).sum(axis=1) > 0.0) | ((self.mode[idx] == MISSION)
                                                         & (np.hypot(self.v_ref[idx, 0], self.v_ref[idx, 1]) > 0.05))
        if moving.any():
            duration[moving] = np.maximum(self._moving_duration(idx[moving], start[moving], goal[moving],
                                                                end_vel[moving]), vertical[moving])
        todo = np.arange(idx.size)
        refused: list[int] = []
        for attempt in range(10):
            sel = idx[todo]
            prim = planner.generate(start[todo], self.v_ref[sel], self.a_ref[sel], goal[todo], end_vel[todo], 0.0,
                                    duration[todo])
            verdict = planner.input_feasibility(prim, p.thrust_min, p.thrust_max, p.body_rate_max)
            if self.terrain is None:
                above = planner.plane_feasibility(prim, (0.0, 0.0, -1e-6), (0.0, 0.0, 1.0))
            else:  # above the lower of the ground at its ends (the leg's own course over a hill is not checked)
                low = np.minimum(self.ground(start[todo]), self.ground(goal[todo]))
                p0 = prim.p0.copy()
                p0[:, 2] -= low  # each leg against its own plane: shift it down to z = 0
                above = planner.plane_feasibility(dataclasses.replace(prim, p0=p0), (0.0, 0.0, -1e-6),
                                                  (0.0, 0.0, 1.0))
            ok = (verdict == planner.FEASIBLE) & above
            last = attempt == 9
            if last:  # no lengthening made it feasible: only a landing is flown anyway (land always wins)
                landing = self.mode[sel] == LAND
                for row in np.flatnonzero(~ok):
                    i = int(sel[row])
                    why = "below the ground" if not above[row] else planner.VERDICT_NAMES[verdict[row]]
                    if landing[row]:
                        self.events.append(Event(t, i, "leg_infeasible", f"landing leg {why}; flown anyway"))
                    else:
                        self.events.append(Event(t, i, "leg_refused", f"no feasible leg to "
                                                 f"{np.round(goal[todo[row]], 1).tolist()} ({why}); holding"))
                        refused.append(i)
                ok = ok | landing
            for row in np.flatnonzero(ok):
                self._install(int(sel[row]), t, prim, row)
                i = int(sel[row])
                if self.mode[i] != LAND:  # a leg flown through its end goes on at its end velocity
                    self.post_vel[i] = end_vel[todo[row]]
            todo = todo[~ok]
            if todo.size == 0:
                break
            duration[todo] *= 1.3
        self.target[idx] = goal
        self.leg_active[idx] = True
        for i in refused:  # refused legs: stop on the current setpoint and hold
            self.queue[i] = []
            self.leg_active[i] = False
            self._stop(i, t)
            self._set_mode(i, HOLD, t, "leg refused")

    def _through_velocity(self, idx: np.ndarray, start: np.ndarray, goal: np.ndarray, d: np.ndarray) -> np.ndarray:
        """(M, 3) the velocity each leg ends with: zero at a stop; through a mission waypoint that another
        follows at the same altitude, PX4's corner speed along the bisector of the two legs."""
        p = self.params
        out = np.zeros((idx.size, 3))
        if not p.fly_through:
            return out
        for row, i in enumerate(idx):
            if self.mode[i] != MISSION or len(self.queue[i]) < 2 or self.stop_next[i]:
                continue
            nxt = np.asarray(self.queue[i][1], float)
            if abs(d[row, 2]) > p.through_alt_rad or abs(nxt[2] - goal[row, 2]) > p.through_alt_rad:
                continue  # PX4 stops where the altitude changes
            inn, out_ = goal[row, 0:2] - start[row, 0:2], nxt[0:2] - goal[row, 0:2]
            li, lo = math.hypot(*inn), math.hypot(*out_)
            if lo < p.acceptance_radius:
                continue  # the next waypoint on top of this one: stop (PX4's waypoint_overlap)
            if li < p.acceptance_radius:  # planned again close to the waypoint: the way it is heading
                inn = self.v_ref[i, 0:2]
                li = math.hypot(*inn)
                if li < 0.1:
                    continue
            ui, uo = inn / li, out_ / lo
            cos_a = float(np.clip(-(ui @ uo), -1.0, 1.0))  # the angle at the corner between the legs (pi: straight)
            alpha = min(math.acos(cos_a), math.pi - 1e-6)
            turn = math.sqrt(p.turn_accel_scale * p.horizontal_accel * p.acceptance_radius * math.tan(alpha / 2.0))
            speed = min(turn, _max_speed_from_distance(p.jerk, p.horizontal_accel, lo, 0.0),
                        float(self._ground_speed(np.array([i]), np.array([[*out_, 0.0]]))[0]),
                        float(self._ground_speed(np.array([i]), d[row:row + 1])[0]))
            bisector = ui + uo
            norm = math.hypot(*bisector)
            if norm < 1e-6 or speed <= 0.0:
                continue
            out[row, 0:2] = speed * bisector / norm
        return out

    def _moving_duration(self, idx: np.ndarray, start: np.ndarray, goal: np.ndarray, end_vel: np.ndarray) -> np.ndarray:
        """Durations of legs that start or end moving: the shortest (in steps of 5 %) whose speed stays within
        the leg's cruise ground speed and whose horizontal acceleration within MPC_ACC_HOR."""
        p = self.params
        d = goal - start
        dist = np.hypot(d[:, 0], d[:, 1])
        vc = self._ground_speed(idx, d)
        s0 = np.hypot(self.v_ref[idx, 0], self.v_ref[idx, 1])
        sf = np.hypot(end_vel[:, 0], end_vel[:, 1])
        # a trapezoid at cruise: the time lost accelerating to it and slowing from it
        t = dist / vc + ((vc - np.minimum(s0, vc)) ** 2 + (vc - np.minimum(sf, vc)) ** 2) / (2.0 * p.horizontal_accel * vc)
        t = np.maximum(t, p.min_leg_s)
        tau = np.linspace(0.0, 1.0, 21)
        todo = np.arange(idx.size)
        # a leg that starts moving away from its target (after an avoidance detour) may never pass: a longer
        # leg carries the start velocity farther out. Such a leg takes the duration that came closest.
        best_t, best_excess = t.copy(), np.full(idx.size, np.inf)
        for _ in range(40):
            prim = planner.generate(start[todo], self.v_ref[idx[todo]], self.a_ref[idx[todo]], goal[todo],
                                    end_vel[todo], 0.0, t[todo])
            at = tau[:, None] * prim.duration[None, :]  # (21, M): each row at its own times
            speed = np.stack([np.linalg.norm(prim.velocity(at[k])[:, 0:2], axis=1) for k in range(tau.size)])
            acc = np.stack([np.linalg.norm(prim.acceleration(at[k])[:, 0:2], axis=1) for k in range(tau.size)])
            excess = np.maximum(speed.max(axis=0) / (1.05 * np.maximum(vc[todo], np.maximum(s0[todo], sf[todo]))),
                                acc.max(axis=0) / (1.05 * p.horizontal_accel))
            better = excess < best_excess[todo]
            best_excess[todo[better]] = excess[better]
            best_t[todo[better]] = t[todo[better]]
            ok = excess <= 1.0
            todo = todo[~ok]
            if todo.size == 0:
                break
            t[todo] *= 1.05
        t[todo] = best_t[todo]
        return t

    def _ground_speed(self, idx: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Cruise ground speed per leg, slowed where the wind leaves less airspeed than cruise needs.

        A is the planning airspeed (:attr:`planning_airspeed`: what the tilt limit leaves after a margin
        for the gusts measured); against a head wind h with cross wind c the ground speed is
        sqrt(A^2 - c^2) - h, h and c from the mean wind estimate (the controller's disturbance estimate,
        averaged over mean_wind_tau_s).
        """
        p = self.params
        w = self.mean_wind[idx]
        dist = np.hypot(d[:, 0], d[:, 1])
        u = d[:, 0:2] / np.maximum(dist, 1e-9)[:, None]
        along = np.einsum("ni,ni->n", w, u)
        cross = np.linalg.norm(w - along[:, None] * u, axis=1)
        air = self.planning_airspeed[idx]
        speed = np.sqrt(np.maximum(air * air - cross * cross, 0.0)) + along
        return np.clip(speed, p.min_ground_speed, p.cruise_speed)

    @property
    def planning_airspeed(self) -> np.ndarray:
        """(N,) airspeed a leg is planned for: in steady air planning_air_fraction of the hold airspeed, less
        gust_margin_sigmas of the gusts measured about the mean wind; planning_tilt_deg's until the mean
        wind has history, and never less."""
        p = self.params
        sigma = np.sqrt(self._wind_var / np.maximum(self._wind_weight, 1e-9))
        adaptive = p.planning_air_fraction * self.hold_airspeed - p.gust_margin_sigmas * sigma
        known = self._wind_weight > p.mean_wind_min_weight
        return np.where(known, np.clip(adaptive, self.max_airspeed, p.planning_air_fraction * self.hold_airspeed),
                        self.max_airspeed)

    @property
    def mean_wind(self) -> np.ndarray:
        """(N, 2) horizontal mean wind estimate [m/s] ENU; the instantaneous estimate until there is one."""
        seen = self._wind_weight > 1e-9
        mean = self._wind_sum / np.maximum(self._wind_weight, 1e-9)[:, None]
        return np.where(seen[:, None], mean, self.wind_estimate[:, 0:2])

    def _too_windy(self, t: float, est_pos: np.ndarray) -> None:
        p = self.params
        for i in np.flatnonzero(self._strong & (self.mode != LAND) & ~self.failsafe):
            self.failsafe[i] = True
            self.failsafe_since[i] = t
            self.events.append(Event(t, i, "saturated", f"mean wind {np.hypot(*self.mean_wind[i]):.1f} m/s: beyond "
                                     f"{p.mean_wind_margin:.0%} of the {self.hold_airspeed:.1f} m/s this vehicle holds at "
                                     "its tilt limit; landing here"))
            self._land(i, t, here=est_pos[i])

    def _install(self, i: int, t: float, prim: planner.Primitives, row: int) -> None:
        self.legs[i] += 1
        self.post_vel[i] = 0.0  # a new primitive ends at rest unless its planner says otherwise
        self.t_start[i] = t
        self.duration[i] = prim.duration[row]
        self.p0[i] = prim.p0[row]
        self.v0[i] = prim.v0[row]
        self.a0[i] = prim.a0[row]
        self.alpha[i] = prim.alpha[row]
        self.beta[i] = prim.beta[row]
        self.gamma[i] = prim.gamma[row]

    # -- the periodic tick -----------------------------------------------------------------------
    @property
    def _tick_limits(self) -> np.ndarray:
        p, hover = self.params, self.hover_thrust
        if self._limits_of is None or self._limits_of[0] is not p or self._limits_of[1] != hover:
            lim = np.array([p.leg_timeout_s, p.disarm_preflight_s, p.failsafe_eph_m, p.failsafe_hold_s,
                            p.acceptance_radius, p.land_max_vz, p.land_thrust_ratio * hover, p.land_trigger_s], float)
            self._limits_of = (p, hover, lim)
        return self._limits_of[2]

    def update(self, t: float, est_pos: np.ndarray, est_vel: np.ndarray, est_eph: np.ndarray,
               est_ok: np.ndarray, collective_cmd: np.ndarray, dt: float, saturated: np.ndarray | None = None) -> None:
        """Run the mode logic at time t (called at the autopilot rate, every dt seconds).

        saturated (N,): the controller's tilt limit holds the vehicle back; for saturation_timeout_s in a
        row (or a leg overdue by leg_timeout_s) the vehicle gives up and lands where it is.
        """
        p = self.params
        strong, matured = average_wind(self._wind_sum, self._wind_var, self._wind_weight, self.wind_estimate,
                                       self.armed, self.height(est_pos), p.mean_wind_min_height,
                                       min(dt / p.mean_wind_tau_s, 1.0), (p.mean_wind_margin * self.hold_airspeed) ** 2,
                                       p.mean_wind_min_weight, self._strong, self._matured)
        if strong:
            self._too_windy(t, est_pos)
        if matured:  # the wind is known now: a leg planned on planning_tilt_deg alone is planned again
            self._pending.extend(int(i) for i in np.flatnonzero(self._matured & self.leg_active
                                                                 & ((self.mode == MISSION) | (self.mode == RTL))))
        if saturated is not None and (saturated.any() or self.saturated_for.any()):
            # held back *and* making no headway toward the target (flying upwind at the tilt limit is fine)
            to_target = self.target[:, 0:2] - est_pos[:, 0:2]
            dist = np.maximum(np.linalg.norm(to_target, axis=1), 1e-6)
            headway = np.einsum("ni,ni->n", to_target, est_vel[:, 0:2]) / dist
            stuck = saturated & self.armed & ((headway < p.min_headway) | (dist < p.acceptance_radius))
            # leaky: noise makes the limit bind on and off, so time held back counts up, free time down
            self.saturated_for = np.where(stuck, self.saturated_for + dt, np.maximum(self.saturated_for - dt, 0.0))
            for i in np.flatnonzero((self.saturated_for >= p.saturation_timeout_s) & (self.mode != LAND)
                                    & ~self.failsafe & self.armed):
                self.failsafe[i] = True
                self.failsafe_since[i] = t
                self.events.append(Event(t, i, "saturated", f"tilt limit held for {p.saturation_timeout_s:.0f} s: "
                                                           "no headway (wind too strong, or a wrong estimate); landing here"))
                self._land(i, t, here=est_pos[i])
        if quiet_tick(t, dt, self._tick_limits, self.armed, self.leg_active, self.t_start, self.duration, self.failsafe,
                      self.mode, self.ready, self.ready_since, self.takeoff_time, np.asarray(est_ok, bool), est_eph,
                      self.failsafe_since, est_pos, est_vel, self.target, self.post_vel, self.steered, self.touchdown,
                      np.asarray(collective_cmd, float), self.land_timer, self._new_timer):
            self.land_timer[:] = self._new_timer  # what the loops below would do, and nothing else
            self._plan_pending(t)
            return
        overdue = self.armed & self.leg_active & (t > self.t_start + self.duration + p.leg_timeout_s) & ~self.failsafe
        for i in np.flatnonzero(overdue & (self.mode != LAND)):
            self.failsafe[i] = True
            self.failsafe_since[i] = t
            self.events.append(Event(t, i, "leg_timeout", f"target {np.round(self.target[i], 1).tolist()} not reached "
                                                          f"{p.leg_timeout_s:.0f} s after the leg's end; landing here"))
            self._land(i, t, here=est_pos[i])
        leg_done = self.t_start + self.duration <= t
        # armed on the ground and not taking off: disarm itself (PX4 COM_DISARM_PRFLT)
        for i in np.flatnonzero(self.ready & (t - self.ready_since >= p.disarm_preflight_s)
                                & (self.takeoff_time > t)):
            self.ready[i] = False
            self.events.append(Event(t, i, "disarmed", f"no take-off within {p.disarm_preflight_s:.0f} s of arming"))
        # takeoff when due and the estimator is ready
        due = (~self.armed) & (t >= self.takeoff_time) & est_ok
        for i in np.flatnonzero(due):
            self.armed[i] = True
            self.ready[i] = False
            self.failsafe[i] = False
            self.p_ref[i] = est_pos[i]
            self.p_ref[i, 2] = max(est_pos[i, 2], self.ground(est_pos[i:i + 1])[0])
            self.v_ref[i] = 0.0
            self.a_ref[i] = 0.0
            self.events.append(Event(t, i, "armed", ""))
            self.takeoff_time[i] = np.inf
            then = THEN_MISSION if len(self.missions[i]) and self.takeoff_then_mission[i] else THEN_HOLD
            goal = np.array([self.p_ref[i, 0], self.p_ref[i, 1], self.takeoff_alt[i]])
            self._start_task(i, t, [goal], then, TAKEOFF)
        # failsafe: estimate unusable -> hold, then land (PX4 COM_POS_FS_EPH / COM_FAIL_ACT_T)
        bad = self.armed & ((est_eph > p.failsafe_eph_m) | ~est_ok)
        for i in np.flatnonzero(bad & ~self.failsafe):
            self.failsafe[i] = True
            self.failsafe_since[i] = t
            why = f"eph {est_eph[i]:.1f} m" if est_eph[i] > p.failsafe_eph_m else "no aiding within EKF2_NOAID_TOUT"
            self.events.append(Event(t, i, "failsafe", f"position estimate unusable ({why})"))
            self._stop(i, t)
            self._set_mode(i, HOLD, t, "failsafe")
        for i in np.flatnonzero(self.failsafe & self.armed & (self.mode == HOLD)):
            if t - self.failsafe_since[i] >= p.failsafe_hold_s:
                self.events.append(Event(t, i, "failsafe_action", "land"))
                self._land(i, t)
        # legs that are over: next target, or the task's follow-up action
        near = np.linalg.norm(est_pos - self.target, axis=1) <= p.acceptance_radius
        # landing accepts its altitude steps wherever the wind has carried the vehicle
        near |= (self.mode == LAND) & (np.abs(est_pos[:, 2] - self.target[:, 2]) <= p.acceptance_radius)
        through = np.abs(self.post_vel).sum(axis=1) > 0.0
        free = ~self.steered
        for i in np.flatnonzero(self.armed & self.leg_active & leg_done & ~near & through & (self.mode != LAND) & free):
            self.stop_next[i] = True  # the setpoint would run on past a waypoint the vehicle has not reached
            self._pending.append(i)
        for i in np.flatnonzero(self.armed & self.leg_active & leg_done & near & free):
            self.target_reached(i, t)
        # land detector: touching down, slow vertically, collective well below hover, for a while
        contact = self.armed & self.touchdown & (np.abs(est_vel[:, 2]) < p.land_max_vz) \
            & (collective_cmd < p.land_thrust_ratio * self.hover_thrust)
        self.land_timer = np.where(contact, self.land_timer + dt, 0.0)
        for i in np.flatnonzero(self.land_timer >= p.land_trigger_s):
            self.armed[i] = False
            self.touchdown[i] = False
            self.post_vel[i] = 0.0
            self.land_timer[i] = 0.0
            self.events.append(Event(t, i, "landed", ""))
            self._set_mode(i, ON_GROUND, t)
        self._plan_pending(t)

    def target_reached(self, i: int, t: float) -> None:
        """Vehicle i reached its task's current target (its leg ended near it, or a planner that steers it
        says so, zuav.runtime.stack's flock): the next target is planned, or the task's follow-up runs."""
        self.stop_next[i] = False
        self.queue[i].pop(0)
        if self.mode[i] == MISSION:
            self.mission_progress[i] += 1
            self.events.append(Event(t, i, "waypoint_reached", str(int(self.mission_progress[i]))))
        if self.queue[i]:
            self._pending.append(i)
            return
        self.leg_active[i] = False
        self.steered[i] = False
        if self.mode[i] == LAND:
            self.touchdown[i] = True
            self.post_vel[i] = (0.0, 0.0, -self.params.touchdown_speed)
        else:
            _END_ACTION_TABLE[self.then[i]](self, i, t)

    def setpoints(self, t: float, pos: np.ndarray | None = None, dt: float = 0.0) -> None:
        """Sample the current setpoints into p_ref, v_ref, a_ref; given the vehicles' estimated positions
        and the control period, the trajectory first waits for vehicles behind it (:func:`stretch_time`)."""
        if pos is not None:
            stretch_time(self.t_start, self.p_ref, self.v_ref, pos, self.armed, self.mode, dt,
                         self.params.xy_err_max)
        sample_setpoints(t, self.t_start, self.duration, self.p0, self.v0, self.a0, self.alpha, self.beta,
                         self.gamma, self.post_vel, self.p_ref, self.v_ref, self.a_ref)

    @property
    def tracking(self) -> np.ndarray:
        """Vehicles whose true position is meant to follow the plan now (airborne, not touching down)."""
        return self.armed & ~self.touchdown


# One table per dispatch, in the order of zuav.models.modes (a test keeps them complete)
_COMMAND_TABLE = {"takeoff": Autopilot._cmd_takeoff, "goto": Autopilot._cmd_goto, "mission": Autopilot._cmd_mission,
                  "hold": Autopilot._cmd_hold, "land": Autopilot._cmd_land, "rtl": Autopilot._cmd_rtl,
                  "arm": Autopilot._cmd_arm, "disarm": Autopilot._cmd_disarm, "terminate": Autopilot._cmd_terminate,
                  "speed": Autopilot._cmd_speed, "velocity": Autopilot._cmd_velocity}
_END_ACTION_TABLE = {THEN_HOLD: Autopilot._then_hold, THEN_LAND: Autopilot._then_land,
                     THEN_MISSION: Autopilot._then_mission, THEN_RTL: Autopilot._then_rtl}
