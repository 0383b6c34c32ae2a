"""The referee: what happened to each vehicle, judged on the truth (never on what the vehicle believes).

* **Ground impact.** A touchdown faster than the feet absorb (within CRASH_HEIGHT_M of the ground,
  descending faster than CRASH_SPEED_M_S, or tilted beyond CRASH_TILT_DEG), or any contact with the
  ground while the autopilot is flying (hold, mission, return): it was not landing, so it hit the ground.
* **Obstacles.** The vehicle's body (a sphere of the airframe's radius about its centre) touches an
  obstacle of the scenario: a vertical cylinder, a box (a footprint rotated by its yaw, from its base to
  its top) or a sphere; each may move along a scripted path.
* **Other vehicles.** Two vehicles closer than twice the airframe's radius. The check runs once per
  lockstep step on the positions at the step's ends, with the closest approach of the straight lines
  between them (exact for constant velocities, a few cm off in a 40 ms turn): both runtimes have exactly
  these positions (the distributed UAV gets the others' from the clock with each step request), so
  both judge alike. The same check gives each vehicle's minimum separation and its near misses (closer
  than ``near_miss_m``: one record per encounter, at its closest).
* **Geofence.** The true position beyond the scenario's ``[geofence]`` (horizontal distance from the
  vehicle's start, altitude): one record per excursion.

A crash stops the vehicle's motors (the autopilot disarms, as PX4's flight termination: in the air it
falls) and it stays down; the first crash is the vehicle's ``crash`` {cause, with, t_s, speed_m_s}.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from zuav.models.scene import BOX, CYLINDER, SHAPES, SPHERE, Obstacles, _distance, terrain_at  # noqa: F401 (re-exported)

# A touchdown the feet do not absorb [D]: within CRASH_HEIGHT_M of the ground, descending faster than
# CRASH_SPEED_M_S (a drop from ~0.5 m; PX4's landing descends at MPC_LAND_SPEED = 0.7 m/s) or tilted
# beyond CRASH_TILT_DEG (on its side)
CRASH_HEIGHT_M = 0.3
CRASH_SPEED_M_S = 3.0
CRASH_TILT_DEG = 60.0
CONTACT_M = 0.02  # [D] the feet touch the ground (the static sag is 1 mm, zuav.models.dynamics)
# [D] the airframe's radius: rotor hubs at sqrt(0.2^2 + 0.2^2) = 0.28 m from the centre (PX4 SIH_L_ROLL,
# SIH_L_PITCH) plus a 9-inch (0.114 m radius) propeller, the size a 1 kg quadrotor with 5 N rotors flies
AIRFRAME_RADIUS_M = 0.4
# [D] closer than this is a near miss: two seconds of closing at PX4's MPC_XY_CRUISE (5 m/s)
NEAR_MISS_M = 10.0

# modes in which touching the ground is expected (zuav.models.modes: on_ground, takeoff, land)
_GROUND_MODES = (0, 1, 4)


@numba.njit(cache=True)
def _ground_and_obstacles(state, mode, armed, crashed, kinds, geo, poly, nverts, radius, cos_tilt, hit_kind,
                          hit_obstacle, tgrid, thdr):
    """Per vehicle not yet crashed: hit_kind 1 a hard touchdown, 2 contact while flying, 3 an obstacle
    (hit_obstacle its index); 0 nothing. geo (M, 10): cx, cy, cz, a, b, cos yaw, sin yaw, base, top, -.
    The ground is the terrain (tgrid, thdr; zuav.models.scene.terrain_at): the height above it is measured
    along its normal (on a slope the feet, in the body's plane through its centre, rest on it). Returns
    how many vehicles hit something."""
    flat = tgrid.shape[0] == 1 and tgrid.shape[1] == 1
    hits = 0
    for v in range(state.shape[0]):
        hit_kind[v] = 0
        if crashed[v]:
            continue
        if flat:
            z = state[v, 2] - tgrid[0, 0]
        else:
            h, gx, gy = terrain_at(tgrid, thdr, state[v, 0], state[v, 1])
            z = (state[v, 2] - h) / math.sqrt(1.0 + gx * gx + gy * gy)
        if z < CRASH_HEIGHT_M:
            tilt = math.cos(state[v, 3]) * math.cos(state[v, 4])
            if state[v, 8] < -CRASH_SPEED_M_S or tilt < cos_tilt:
                hit_kind[v] = 1
                hits += 1
                continue
            if z < CONTACT_M and armed[v] and mode[v] != 0 and mode[v] != 1 and mode[v] != 4:
                hit_kind[v] = 2
                hits += 1
                continue
        for o in range(kinds.shape[0]):
            q = int(geo[o, 9])
            d = _distance(state[v, 0], state[v, 1], state[v, 2], kinds[o], geo[o, 0], geo[o, 1], geo[o, 2], geo[o, 3],
                          geo[o, 4], geo[o, 5], geo[o, 6], geo[o, 7], geo[o, 8], poly[q], nverts[q])
            if d < radius:
                hit_kind[v] = 3
                hit_obstacle[v] = o
                hits += 1
                break
    return hits


@numba.njit(cache=True)
def _fence(pos, starts, max_horizontal, max_altitude, outside, d, alt, new):
    """Each vehicle's horizontal distance d and height alt from its start; ``outside`` becomes whether it
    is beyond either limit, ``new`` whether it went out in this tick. Returns how many did."""
    count = 0
    for v in range(pos.shape[0]):
        d[v] = math.hypot(pos[v, 0] - starts[v, 0], pos[v, 1] - starts[v, 1])
        alt[v] = pos[v, 2] - starts[v, 2]
        out = d[v] > max_horizontal or alt[v] > max_altitude
        new[v] = out and not outside[v]
        count += new[v]
        outside[v] = out
    return count


@numba.njit(cache=True)
def _approach(d0x, d0y, d0z, d1x, d1y, d1z, contact):
    """Two points moving straight from separation d0 to d1 over [0, 1]: the smallest separation and when
    (s in [0, 1]), and the first s at which it is below ``contact`` (-1: never)."""
    vx, vy, vz = d1x - d0x, d1y - d0y, d1z - d0z
    vv = vx * vx + vy * vy + vz * vz
    dv = d0x * vx + d0y * vy + d0z * vz
    s = 0.0
    if vv > 0.0:
        s = min(1.0, max(0.0, -dv / vv))
    mx, my, mz = d0x + s * vx, d0y + s * vy, d0z + s * vz
    dmin = math.sqrt(mx * mx + my * my + mz * mz)
    first = -1.0
    c0 = d0x * d0x + d0y * d0y + d0z * d0z - contact * contact
    if c0 <= 0.0:
        first = 0.0
    elif dmin < contact and vv > 0.0:
        disc = dv * dv - vv * c0
        first = max(0.0, (-dv - math.sqrt(max(disc, 0.0))) / vv)
    return dmin, s, first


@numba.njit(cache=True)
def _all_pairs(p0, p1, groups, contact, near_m, min_sep, near):
    """Every pair of one group once (approach is symmetric to the bit): each vehicle's smallest separation
    so far (min_sep) and the pairs closer than near_m in this step (near, both ways)."""
    n = p0.shape[0]
    for i in range(n):
        for j in range(i + 1, n):
            if groups[j] != groups[i]:
                continue
            dmin, s, first = _approach(p0[j, 0] - p0[i, 0], p0[j, 1] - p0[i, 1], p0[j, 2] - p0[i, 2],
                                       p1[j, 0] - p1[i, 0], p1[j, 1] - p1[i, 1], p1[j, 2] - p1[i, 2], contact)
            if dmin < min_sep[i]:
                min_sep[i] = dmin
            if dmin < min_sep[j]:
                min_sep[j] = dmin
            if dmin < near_m:
                near[i, j] = True
                near[j, i] = True


def approach(p0_a, p1_a, p0_b, p1_b, contact: float) -> tuple[float, float, float]:
    """Vehicle b relative to vehicle a, both moving straight from p0 to p1 over one step: (smallest
    separation, its fraction of the step, the fraction at which they first touch or -1)."""
    return _approach(p0_b[0] - p0_a[0], p0_b[1] - p0_a[1], p0_b[2] - p0_a[2],
                     p1_b[0] - p1_a[0], p1_b[1] - p1_a[1], p1_b[2] - p1_a[2], contact)


class Referee:
    """Every vehicle of a stack: crashes (ground, obstacles, other vehicles), separation, near misses and
    geofence excursions. ``groups`` (N,): vehicles judged against each other only within their group
    (the variants flown side by side in a campaign stack)."""

    def __init__(self, ids, starts: np.ndarray, obstacles=(), radius_m: float = AIRFRAME_RADIUS_M,
                 near_miss_m: float = NEAR_MISS_M, fence=None, groups=None) -> None:
        n = len(ids)
        self.n, self.ids = n, [int(i) for i in ids]
        self.starts = np.asarray(starts, float).reshape(n, 3)
        self.obstacles = obstacles if isinstance(obstacles, Obstacles) else Obstacles(obstacles)
        self.radius, self.near_miss_m = float(radius_m), float(near_miss_m)
        self.fence = fence
        self.groups = np.zeros(n, dtype=np.int64) if groups is None else np.asarray(groups, dtype=np.int64)
        self.crashed = np.zeros(n, dtype=bool)
        self.any_crashed = False  # some vehicle is down (kept with crashed: set by _crash, revive)
        self.crash: list[dict | None] = [None] * n
        self.collisions: list[list[dict]] = [[] for _ in range(n)]
        self.near_misses: list[list[dict]] = [[] for _ in range(n)]
        self.geofence_breaches: list[list[dict]] = [[] for _ in range(n)]
        self.min_separation = np.full(n, np.inf)
        self._open_miss: list[dict[int, dict]] = [{} for _ in range(n)]  # other id -> its open encounter
        self._touching: list[set[int]] = [set() for _ in range(n)]  # other ids in contact (one record each)
        self._outside = np.zeros(n, dtype=bool)
        self._fence_d, self._fence_alt, self._fence_new = np.zeros(n), np.zeros(n), np.zeros(n, dtype=bool)
        self._hit_kind = np.zeros(n, dtype=np.int64)
        self._hit_obstacle = np.zeros(n, dtype=np.int64)
        self._cos_tilt = math.cos(math.radians(CRASH_TILT_DEG))
        self.new_crashes: list[tuple[int, str]] = []  # (vehicle index, detail) since last read

    def revive(self, i: int) -> None:
        """Vehicle i is flying again (the simulator put it back in the air: zuav.gym): not crashed, in
        contact with nothing. What it met before stays on its record."""
        self.crashed[i] = False
        self.any_crashed = bool(self.crashed.any())
        self._touching[i] = set()
        self._hit_kind[i] = 0

    # -- every physics step -----------------------------------------------------------------------
    def check(self, t: float, state: np.ndarray, mode: np.ndarray, armed: np.ndarray) -> None:
        if _ground_and_obstacles(state, mode, armed, self.crashed, *self.ground_arguments(t)):
            self.judge_hits(t, state)

    def ground_arguments(self, t: float) -> tuple:
        """_ground_and_obstacles' arguments after state, mode, armed and crashed (the scene at t)."""
        obs = self.obstacles
        return (obs.kinds, obs.at(t), obs.poly, obs.nverts, self.radius, self._cos_tilt, self._hit_kind,
                self._hit_obstacle, obs.terrain.grid, obs.terrain.hdr)

    def judge_hits(self, t: float, state: np.ndarray) -> None:
        """The crashes of the vehicles _ground_and_obstacles found hitting something."""
        for i in np.flatnonzero(self._hit_kind):
            kind = self._hit_kind[i]
            speed = float(np.linalg.norm(state[i, 6:9]))
            if kind == 3:
                with_, detail = self.obstacles.names[self._hit_obstacle[i]], "hit an obstacle"
                self.collisions[i].append({"with": with_, "t_s": round(t, 6), "speed_m_s": round(speed, 6)})
                cause = "collision"
            elif kind == 1:
                with_, cause = "ground", "ground_impact"
                detail = f"touchdown at {-state[i, 8]:.1f} m/s" if state[i, 8] < -CRASH_SPEED_M_S else "on its side"
            else:
                with_, cause, detail = "ground", "ground_impact", "touched the ground while flying"
            self._crash(i, t, cause, with_, speed, detail)

    def _crash(self, i: int, t: float, cause: str, with_: str, speed: float, detail: str) -> None:
        if self.crashed[i]:
            return
        self.crashed[i] = True
        self.any_crashed = True
        self.crash[i] = {"cause": cause, "with": with_, "t_s": round(t, 6), "speed_m_s": round(speed, 6)}
        self.new_crashes.append((int(i), f"{cause}: {detail} ({with_}) at {speed:.1f} m/s"))

    # -- every autopilot tick ---------------------------------------------------------------------
    def check_geofence(self, t: float, pos: np.ndarray) -> None:
        f = self.fence
        if f is None:
            return
        d, alt, new = self._fence_d, self._fence_alt, self._fence_new
        if not _fence(pos, self.starts, float(f.max_horizontal_m), float(f.max_altitude_m), self._outside, d, alt, new):
            return
        for i in np.flatnonzero(new):
            what = (f"{d[i]:.0f} m from its start (fence {f.max_horizontal_m:.0f} m)" if d[i] > f.max_horizontal_m
                    else f"{alt[i]:.0f} m above its start (fence {f.max_altitude_m:.0f} m)")
            self.geofence_breaches[i].append({"t_s": round(t, 6), "detail": what})

    # -- every lockstep step ----------------------------------------------------------------------
    def pair(self, i: int, other: int, t0: float, t1: float, p0_i, p1_i, p0_o, p1_o) -> None:
        """Vehicle i against another vehicle (by id) over [t0, t1], from both ends' positions (the
        distributed UAV, for each vehicle it hears): separation, near misses, contact."""
        dmin, s, first = approach(p0_i, p1_i, p0_o, p1_o, 2.0 * self.radius)
        if dmin < self.min_separation[i]:
            self.min_separation[i] = dmin
        self._book(i, other, t0, t1, dmin, s, first, p0_i, p1_i, p0_o, p1_o)

    def pairs(self, t0: float, t1: float, p0: np.ndarray, p1: np.ndarray) -> None:
        """Every vehicle against every other of its group over one lockstep step (batch runtimes): the
        same numbers as :meth:`pair` for each pair, the bookkeeping only for pairs near each other."""
        near = np.zeros((self.n, self.n), dtype=np.bool_)
        _all_pairs(p0, p1, self.groups, 2.0 * self.radius, max(self.near_miss_m, 2.0 * self.radius),
                   self.min_separation, near)
        for i in range(self.n):
            js = np.flatnonzero(near[i])
            for j in js:
                dmin, s, first = approach(p0[i], p1[i], p0[j], p1[j], 2.0 * self.radius)
                self._book(i, self.ids[j], t0, t1, dmin, s, first, p0[i], p1[i], p0[j], p1[j])
            if self._open_miss[i] or self._touching[i]:  # encounters that ended in this step
                here = {self.ids[j] for j in js}
                for other in [o for o in self._open_miss[i] if o not in here]:
                    del self._open_miss[i][other]
                self._touching[i] &= here

    def _book(self, i, other, t0, t1, dmin, s, first, p0_i, p1_i, p0_o, p1_o) -> None:
        dt = t1 - t0
        t_min = t0 + s * dt
        miss = self._open_miss[i].get(other)
        if dmin < self.near_miss_m:
            if miss is None:
                miss = {"with": f"uav/{other}", "t_s": round(t_min, 6), "distance_m": round(dmin, 6)}
                self._open_miss[i][other] = miss
                self.near_misses[i].append(miss)
            elif dmin < miss["distance_m"]:
                miss.update(t_s=round(t_min, 6), distance_m=round(dmin, 6))
        elif miss is not None:
            del self._open_miss[i][other]
        if first < 0.0:
            self._touching[i].discard(other)
            return
        if other in self._touching[i]:
            return
        self._touching[i].add(other)
        rel = [(p1_o[k] - p0_o[k]) - (p1_i[k] - p0_i[k]) for k in range(3)]
        speed = math.sqrt(rel[0] ** 2 + rel[1] ** 2 + rel[2] ** 2) / dt if dt > 0 else 0.0
        tc = t0 + first * dt
        self.collisions[i].append({"with": f"uav/{other}", "t_s": round(tc, 6), "speed_m_s": round(speed, 6)})
        self._crash(i, tc, "collision", f"uav/{other}", speed, "hit another vehicle")

    def take_crashes(self) -> list[tuple[int, str]]:
        out, self.new_crashes = self.new_crashes, []
        return out

    def summary(self, i: int) -> dict:
        m = float(self.min_separation[i])
        return {"crashed": bool(self.crashed[i]), "crash": self.crash[i], "collisions": list(self.collisions[i]),
                "min_separation_m": round(m, 6) if math.isfinite(m) else None,
                "near_misses": list(self.near_misses[i]), "geofence_breaches": list(self.geofence_breaches[i])}
