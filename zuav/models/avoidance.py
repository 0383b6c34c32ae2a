"""Avoidance: the motion-primitive planner rejects legs that come too close to what the vehicle knows.

At ``[avoidance].rate_hz`` every vehicle with ``avoidance = true`` that is flying a leg (mission, return,
go-to) checks its plan over the next ``horizon_s``: the current primitive from now (and its continuation
at the leg's end velocity). Against:

* its map: the obstacles marked ``mapped`` (standing ones by default), at their positions at each sample
  time (a mapped moving obstacle's schedule is known);
* its lidar: the last scan's returns placed with the vehicle's *estimate* (a spoofed vehicle misplaces
  them as it misplaces itself), taken as columns standing from the ground, of unknown height, and
  moving at the velocity of their cluster between the last two scans (:func:`track_returns`); returns
  where the beam meets the ground are the ground (zuav.models.sensors.lidar);
* the drones it hears of (zuav.models.swarm): their shared positions predicted at their velocity.

A plan closer than ``clearance_m`` to an obstacle or a return, or ``separation_m`` to a drone, is
replaced: candidate primitives (Mueller et al. 2015, zuav.models.planner) from the current setpoint state
to a velocity at 16 headings around the goal's bearing and three speeds, with free end position, each held
at its end velocity to the horizon, are sampled; the feasible ones (thrust, body rates) that keep clear
are scored by how far they turn from the goal and from the current heading and how much speed they give
up (a candidate must keep clear only as far ahead as it could still brake; once it has chosen a side of
an obstacle it keeps it), and the best is flown ("steered": the mission logic leaves the leg alone). Every tick the straight
way to the goal is checked again, and once clear the mission's own leg is planned again from the moving
state. With no clear candidate the vehicle brakes to a stop on its setpoint and waits; a vehicle kept
waiting past the mission's leg timeout lands (zuav.models.autopilot).

This is not the seed paper's deflector (kept as ``method = "seed-deflector"``, the baseline: a push of at
most 1/r metre, which stalls in front of an obstacle); it plans on the vehicle's knowledge and never on
truth (DESIGN.md §5).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from zuav.models import planner
from zuav.models.autopilot import LAND, TAKEOFF, Event
from zuav.models.scene import Obstacles, _distance, terrain_at

# a 2-D scan's return stands for an obstacle from the ground up, of unknown height: a tilted scanner meets a
# mast low down (at 20 m ahead and 20 deg of pitch, 7 m below the vehicle), so the column has no top
LIDAR_BAND_M = math.inf
SAMPLES = 13  # [D] positions checked along the horizon (every 1/3 s at 4 s)
OFFSETS_DEG = (0.0, 20.0, -20.0, 40.0, -40.0, 60.0, -60.0, 80.0, -80.0, 100.0, -100.0, 130.0, -130.0, 160.0, -160.0,
               180.0)  # [D] candidate headings about the goal's bearing
SPEED_FRACTIONS = (1.0, 0.5, 0.25)  # [D] of the cruise speed
HANDBACK_DEG = 15.0  # [D] the mission's leg is planned again once the vehicle heads within this of its goal
CANDIDATE_S = 2.0  # [D] a candidate reaches its velocity over this (about MPC_ACC_HOR from cruise to a turn)


@numba.njit(cache=True)
def margins(points, taus, reach, geo_s, kinds, poly, nverts, clearance, lidar, lidar_vel, band, nb, separation, out,
            tgrid, thdr):
    """out (C,): the smallest margin of each candidate path points (C, S, 3) over its samples (at taus (S,)
    from now): distance to a mapped obstacle (geo_s (S, M, 10) at each sample's time) less clearance, to a
    lidar column (P, 3) moving at lidar_vel (P, 3) less clearance, to a drone (nb (S, K, 3) predicted) less
    separation, and with a terrain on the map (tgrid, thdr: zuav.models.scene.terrain_at) the height above
    it less clearance; only the samples within reach (C,) seconds count. Positive: clear."""
    hilly = not (tgrid.shape[0] == 1 and tgrid.shape[1] == 1)
    for c in range(points.shape[0]):
        m = np.inf
        for s in range(points.shape[1]):
            if taus[s] > reach[c]:
                break
            px, py, pz = points[c, s, 0], points[c, s, 1], points[c, s, 2]
            if hilly:
                d = pz - terrain_at(tgrid, thdr, px, py)[0] - clearance
                if d < m:
                    m = d
            for o in range(kinds.shape[0]):
                g = geo_s[s, o]
                q = int(g[9])
                d = _distance(px, py, pz, kinds[o], g[0], g[1], g[2], g[3], g[4], g[5], g[6], g[7], g[8], poly[q],
                              nverts[q]) - clearance
                if d < m:
                    m = d
            tau = taus[s]
            for q in range(lidar.shape[0]):
                if pz < lidar[q, 2] + band:  # band = inf by default: a 2-D scan cannot tell how tall it is
                    # where the return is now and where its track puts it (a mismatched track must not
                    # move a standing obstacle out of the way)
                    qx, qy = lidar[q, 0] + tau * lidar_vel[q, 0], lidar[q, 1] + tau * lidar_vel[q, 1]
                    d = min(math.sqrt((px - qx) ** 2 + (py - qy) ** 2),
                            math.sqrt((px - lidar[q, 0]) ** 2 + (py - lidar[q, 1]) ** 2)) - clearance
                    if d < m:
                        m = d
            for k in range(nb.shape[1]):
                d = math.sqrt((px - nb[s, k, 0]) ** 2 + (py - nb[s, k, 1]) ** 2 + (pz - nb[s, k, 2]) ** 2) - separation
                if d < m:
                    m = d
        out[c] = m


def clusters(points: np.ndarray, gap_m: float = 1.5) -> np.ndarray:
    """(P,) a cluster label per return of one scan (in bin order): neighbouring returns closer than gap_m."""
    lab = np.zeros(len(points), dtype=np.int64)
    for k in range(1, len(points)):
        step = math.hypot(points[k, 0] - points[k - 1, 0], points[k, 1] - points[k - 1, 1])
        lab[k] = lab[k - 1] + (step > gap_m)
    return lab


def track_returns(points: np.ndarray, previous: np.ndarray | None, dt: float, match_m: float = 3.0,
                  max_speed: float = 20.0) -> np.ndarray:
    """(P, 3) a velocity per return: its cluster's centroid against the nearest centroid of the previous
    scan's clusters (within match_m, at most max_speed); zero when unmatched. [D] a nearest-neighbour tracker,
    the least that tells a crossing obstacle from a standing one."""
    vel = np.zeros_like(points)
    if previous is None or not len(points) or not len(previous) or dt <= 0.0:
        return vel
    lab, plab = clusters(points), clusters(previous)
    prev_c = np.array([previous[plab == c].mean(axis=0) for c in range(plab.max() + 1)])
    for c in range(lab.max() + 1):
        sel = lab == c
        cen = points[sel].mean(axis=0)
        d = np.hypot(prev_c[:, 0] - cen[0], prev_c[:, 1] - cen[1])
        j = int(np.argmin(d))
        if d[j] < match_m:
            v = (cen - prev_c[j]) / dt
            v[2] = 0.0
            if math.hypot(v[0], v[1]) <= max_speed:
                vel[sel] = v
    return vel


class Avoidance:
    """Avoidance for the vehicles of a stack that have it (``enabled`` (N,))."""

    def __init__(self, spec, scene: Obstacles, enabled: np.ndarray) -> None:
        self.spec = spec
        self.enabled = np.asarray(enabled, dtype=bool)
        mapped = [o for o in scene.specs if (o.mapped if o.mapped is not None else not o.path)]
        self.map = Obstacles(mapped, scene.terrain)
        self.taus = np.linspace(0.0, spec.horizon_s, SAMPLES)
        self.steering = np.zeros(self.enabled.shape[0], dtype=bool)  # flying an avoidance candidate
        self.detours = np.zeros(self.enabled.shape[0], dtype=np.int64)  # candidates flown (replans included)
        self.brakes = np.zeros(self.enabled.shape[0], dtype=np.int64)
        self.side = np.zeros(self.enabled.shape[0], dtype=np.int64)  # the side of the goal's bearing it steers round
        self._geo_cache: tuple[float, np.ndarray] | None = None

    # -- knowledge ---------------------------------------------------------------------------------
    def _geo_at(self, t: float) -> np.ndarray:
        """(S, M, 10) the map at each sample time from t."""
        if self._geo_cache is not None and self._geo_cache[0] == t:
            return self._geo_cache[1]
        if self.map.moving:
            geo = np.stack([self.map.at(t + tau).copy() for tau in self.taus])
        else:
            geo = np.broadcast_to(self.map.geo, (self.taus.size,) + self.map.geo.shape)
        geo = np.ascontiguousarray(geo)
        self._geo_cache = (t, geo)
        return geo

    def _margins(self, t: float, paths: np.ndarray, lidar, nb_pos: np.ndarray, nb_vel: np.ndarray,
                 taus: np.ndarray | None = None, reach: np.ndarray | None = None) -> np.ndarray:
        lidar, lidar_vel = lidar
        reach = np.full(paths.shape[0], np.inf) if reach is None else np.asarray(reach, float)
        taus = self.taus if taus is None else taus
        nb = nb_pos[None, :, :] + taus[:, None, None] * nb_vel[None, :, :]
        out = np.empty(paths.shape[0])
        geo = self._geo_at(t) if taus is self.taus else np.ascontiguousarray(
            np.broadcast_to(self.map.at(t), (taus.size,) + self.map.geo.shape))
        margins(np.ascontiguousarray(paths), np.ascontiguousarray(taus, dtype=float), reach, geo, self.map.kinds, self.map.poly,
                self.map.nverts, self.spec.clearance_m, np.ascontiguousarray(lidar.reshape(-1, 3)),
                np.ascontiguousarray(lidar_vel.reshape(-1, 3)), LIDAR_BAND_M, np.ascontiguousarray(nb),
                self.spec.separation_m, out, self.map.terrain.grid, self.map.terrain.hdr)
        return out

    # -- the tick ----------------------------------------------------------------------------------
    def tick(self, t: float, ap, est_pos: np.ndarray, lidar_points, neighbours) -> None:
        """lidar_points(i) -> ((P, 3) returns in ENU, (P, 3) their velocities) or None; neighbours(i) ->
        (pos (K, 3), vel (K, 3))."""
        self.steering &= ap.steered  # a new task (a command, a failsafe) took the leg back
        flying = self.enabled & ap.armed & ap.leg_active & ~ap.touchdown & (ap.mode != LAND) & (ap.mode != TAKEOFF)
        replan = []
        for i in np.flatnonzero(flying):
            if not ap.queue[i]:
                continue
            pts = lidar_points(i)
            lidar = (np.zeros((0, 3)), np.zeros((0, 3))) if pts is None else pts
            nb_pos, nb_vel = neighbours(i)
            goal = np.asarray(ap.queue[i][0], float)
            if self.steering[i] and self.spec.method == "seed-deflector":
                if t >= ap.t_start[i] + ap.duration[i]:  # at the deflection point: on to the goal
                    self.steering[i] = False
                    ap.steered[i] = False
                    replan.append(int(i))
                continue
            if self.steering[i]:
                # hand the leg back once the straight way is clear and the vehicle heads along it (a leg
                # planned from a sideways velocity swings wide); until then the candidates steer it round
                if self._line_clear(t, ap, i, est_pos[i], goal, lidar, nb_pos, nb_vel) and self._heading_to(ap, i, goal):
                    self.steering[i] = False
                    self.side[i] = 0
                    ap.steered[i] = False
                    ap.stop_next[i] = False
                    replan.append(int(i))
                    continue
                left = ap.t_start[i] + ap.duration[i] - t
                if left > 0.5 and self._plan_clear(t, ap, i, lidar, nb_pos, nb_vel):
                    continue
            elif self._plan_clear(t, ap, i, lidar, nb_pos, nb_vel):
                continue
            self._choose(t, ap, int(i), goal, lidar, nb_pos, nb_vel)
        if replan:
            ap._pending.extend(replan)
            ap._plan_pending(t)

    @staticmethod
    def _heading_to(ap, i: int, goal: np.ndarray) -> bool:
        v = ap.v_ref[i, 0:2]
        d = goal[0:2] - ap.p_ref[i, 0:2]
        sv, sd = math.hypot(*v), math.hypot(*d)
        return sv < 0.5 or sd < ap.params.acceptance_radius or float(v @ d) / (sv * sd) > math.cos(math.radians(HANDBACK_DEG))

    def _plan_path(self, ap, i: int, t: float) -> np.ndarray:
        """(S, 3) the current plan's positions over the horizon from t (its primitive, then its end velocity)."""
        tau = t + self.taus - ap.t_start[i]
        extra = np.maximum(tau - ap.duration[i], 0.0)
        tau = np.clip(tau, 0.0, ap.duration[i])[:, None]
        pos = (ap.alpha[i] / 120 * tau ** 5 + ap.beta[i] / 24 * tau ** 4 + ap.gamma[i] / 6 * tau ** 3
               + ap.a0[i] / 2 * tau ** 2 + ap.v0[i] * tau + ap.p0[i])
        return pos + ap.post_vel[i][None, :] * extra[:, None]

    def _reach(self, ap, speed) -> np.ndarray:
        """How far ahead (s) a path at ``speed`` must keep clear: the time to brake from it at MPC_ACC_HOR
        twice over plus a second, within the horizon (a slow path need not be clear as far)."""
        return np.clip(2.0 * np.asarray(speed, float) / ap.params.horizontal_accel + 1.0, 1.5, self.spec.horizon_s)

    def _plan_clear(self, t, ap, i, lidar, nb_pos, nb_vel) -> bool:
        reach = self._reach(ap, [max(math.hypot(*ap.v_ref[i, 0:2]), math.hypot(*ap.post_vel[i, 0:2]))])
        return self._margins(t, self._plan_path(ap, i, t)[None], lidar, nb_pos, nb_vel, reach=reach)[0] > 0.0

    def _line_clear(self, t, ap, i, pos, goal, lidar, nb_pos, nb_vel) -> bool:
        """The straight way from the estimate to the goal (within the horizon at cruise) keeps clear."""
        d = goal - pos
        dist = float(np.linalg.norm(d))
        speed = ap.params.cruise_speed
        reach = min(dist, speed * self.spec.horizon_s * 1.5)
        s = np.linspace(0.0, reach, SAMPLES)
        path = pos[None, :] + (d / max(dist, 1e-9))[None, :] * s[:, None]
        return self._margins(t, path[None], lidar, nb_pos, nb_vel, taus=s / speed)[0] > 0.0

    def _deflect(self, t, ap, i, goal, lidar, nb_pos, nb_vel) -> None:
        """The seed's deflector (seed-repo-review.md §5): the first look-ahead pose that collides, pushed
        away from the nearest thing it knows by sign(p - o) / max(|p - o|, r) per horizontal axis (at most
        1/r metre), flown to over 1 s; then the mission's leg again. A baseline, not the design."""
        path = self._plan_path(ap, i, t)
        reach = self._reach(ap, [max(math.hypot(*ap.v_ref[i, 0:2]), math.hypot(*ap.post_vel[i, 0:2]))])
        first = None
        for s in range(path.shape[0]):
            if self.taus[s] > reach[0]:
                break
            if self._margins(t, path[s:s + 1][None], lidar, nb_pos, nb_vel, taus=self.taus[s:s + 1])[0] <= 0.0:
                first = path[s]
                break
        if first is None:
            return
        centres, radii = [], []
        geo = self.map.at(t)
        for o in range(len(self.map)):
            g = geo[o]
            r = g[3] if self.map.kinds[o] != 1 else 0.5 * math.hypot(g[3], g[4])
            centres.append(g[0:3])
            radii.append(max(r, 0.5))
        for q in np.asarray(lidar[0]).reshape(-1, 3):
            centres.append(q)
            radii.append(0.5)
        for q in nb_pos:
            centres.append(q)
            radii.append(0.5)
        if not centres:
            return
        c = np.array(centres)
        k = int(np.argmin(np.hypot(c[:, 0] - first[0], c[:, 1] - first[1])))
        target = first.copy()
        for ax in (0, 1):
            d = first[ax] - c[k, ax]
            if d != 0.0:
                target[ax] = first[ax] + math.copysign(1.0, d) / max(abs(d), radii[k])
        prim = planner.generate(ap.p_ref[i], ap.v_ref[i], ap.a_ref[i], target, 0.0, 0.0, 1.0)
        ap._install(i, t, prim, 0)
        ap.post_vel[i] = 0.0
        ap.steered[i] = True
        ap.leg_active[i] = True
        if not self.steering[i]:
            ap.events.append(Event(t, i, "avoidance", f"seed deflector: to {np.round(target, 1).tolist()}"))
        self.steering[i] = True
        self.detours[i] += 1

    def _choose(self, t, ap, i, goal, lidar, nb_pos, nb_vel) -> None:
        if self.spec.method == "seed-deflector":
            return self._deflect(t, ap, i, goal, lidar, nb_pos, nb_vel)
        p = ap.params
        p0, v0, a0 = ap.p_ref[i].copy(), ap.v_ref[i].copy(), ap.a_ref[i].copy()
        bearing = math.atan2(goal[1] - p0[1], goal[0] - p0[0])
        heading = math.atan2(v0[1], v0[0]) if math.hypot(v0[0], v0[1]) > 0.3 else bearing
        offs = np.radians(OFFSETS_DEG)
        ang = np.repeat(bearing + offs, len(SPEED_FRACTIONS))
        frac = np.tile(SPEED_FRACTIONS, len(OFFSETS_DEG))
        speed = frac * p.cruise_speed
        vz = float(np.clip((goal[2] - p0[2]) / CANDIDATE_S, -p.descent_speed, p.climb_speed))
        vf = np.stack([speed * np.cos(ang), speed * np.sin(ang), np.full(ang.size, vz)], axis=1)
        vf = np.vstack([vf, np.zeros((1, 3))])  # the last candidate: brake to a stop
        m = vf.shape[0]
        dur = np.full(m, CANDIDATE_S)
        dur[-1] = max(p.min_leg_s, 2.0 * math.hypot(*v0) / p.horizontal_accel)
        prim = planner.generate(p0, v0, a0, p0, vf, 0.0, dur, fix_pos=False)
        feasible = planner.input_feasibility(prim, p.thrust_min, p.thrust_max, p.body_rate_max) == planner.FEASIBLE
        feasible &= planner.plane_feasibility(prim, (0.0, 0.0, 0.5), (0.0, 0.0, 1.0))
        tau = self.taus[None, :]
        inside = np.minimum(tau, prim.duration[:, None])
        paths = np.stack([prim.position(inside[:, s]) for s in range(self.taus.size)], axis=1)
        paths = paths + vf[:, None, :] * np.maximum(tau - prim.duration[:, None], 0.0)[:, :, None]
        mg = self._margins(t, paths, lidar, nb_pos, nb_vel, reach=self._reach(ap, np.hypot(vf[:, 0], vf[:, 1])))
        turn_goal = np.abs(np.append(offs.repeat(len(SPEED_FRACTIONS)), math.pi))
        turn_now = np.abs((np.append(ang, heading) - heading + math.pi) % (2 * math.pi) - math.pi)
        cost = turn_goal + 0.3 * turn_now + 0.5 * (1.0 - np.append(frac, 0.0)) - 0.05 * np.minimum(mg, 3.0)
        cost[-1] += 2.0  # stopping is the last resort
        if self.steering[i] and self.side[i] != 0:  # keep going round on the side it chose (no dithering)
            side = np.sign(np.append(offs.repeat(len(SPEED_FRACTIONS)), 0.0))
            cost += 0.6 * (side == -self.side[i])
        ok = feasible & (mg > 0.0)
        if ok.any():
            row = int(np.flatnonzero(ok)[np.argmin(cost[ok])])
        else:  # nothing keeps clear: the one that stays farthest from everything
            row = int(np.argmax(np.where(feasible, mg, -np.inf))) if feasible.any() else m - 1
        if row < m - 1:
            self.side[i] = int(np.sign(offs[row // len(SPEED_FRACTIONS)])) or self.side[i]
        ap._install(i, t, prim, row)
        ap.post_vel[i] = vf[row]
        ap.steered[i] = True
        ap.leg_active[i] = True
        if not self.steering[i]:
            what = "braking: no clear way" if row == m - 1 else \
                f"{math.degrees(float(offs[row // len(SPEED_FRACTIONS)])):+.0f} deg off the goal's bearing"
            ap.events.append(Event(t, i, "avoidance", f"{what} (clear by {mg[row]:.1f} m)"))
        self.steering[i] = True
        self.detours[i] += 1
        if row == m - 1:
            self.brakes[i] += 1
