"""A 2-D scanning lidar, reported as PX4's obstacle_distance: the nearest return in each angular bin.

The scan plane is the body's x-y plane (FLU; the scanner is fixed to the airframe, so a tilted vehicle
scans a tilted plane and may see the ground ahead). Each bin of ``fov / bins`` degrees is swept by
RAYS_PER_BIN rays (1 degree apart at the default 5-degree bins, about a real scanner's resolution), cast
against the ground, the scene's obstacles (zuav.models.scene) and the other vehicles' bodies (spheres of
the airframe's radius at the positions the runtime last set: the lockstep step's boundary, which both
runtimes have); a bin holds the nearest return plus the range noise, or inf when nothing is within range
(PX4 reports max_distance + 1 there). Bin k is centred at -fov/2 + (k + 1/2) fov/bins from the nose,
counter-clockwise (FLU), so with 360 degrees bin 0 looks backwards.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from zuav.models.effects import Effects
from zuav.models.noise import NoiseBank
from zuav.models.scene import Obstacles, cast, terrain_ranges
from zuav.models.sensors.base import Truth

RAYS_PER_BIN = 5  # [D]
# [D] a spoofer's light enters a 2-D scanner's receiver from within 5 degrees of its scan plane (the
# optics look along the plane; Cao et al., CCS 2019, aimed their spoofer at the sensor head)
SPOOF_ELEVATION_RAD = math.radians(5.0)


@dataclass(frozen=True)
class LidarParams:
    range_m: float = 25.0  # see zuav.scenario.LidarSpec for the sources
    noise_m: float = 0.03
    fov_deg: float = 360.0
    bins: int = 72
    rate_hz: float = 10.0
    body_radius_m: float = 0.4  # other vehicles' bodies (the referee's airframe radius)

    def bin_angles(self) -> np.ndarray:
        """(bins,) each bin's centre from the nose [rad], counter-clockwise."""
        w = math.radians(self.fov_deg) / self.bins
        return -0.5 * math.radians(self.fov_deg) + (np.arange(self.bins) + 0.5) * w

    def ray_angles(self) -> np.ndarray:
        w = math.radians(self.fov_deg) / self.bins
        offsets = (np.arange(RAYS_PER_BIN) + 0.5) / RAYS_PER_BIN - 0.5
        return (self.bin_angles()[:, None] + offsets[None, :] * w).ravel()


@dataclass
class LidarReading:
    ranges_m: np.ndarray  # (N, bins) nearest return per bin, inf where none
    present: np.ndarray  # (N,) bool: fitted and delivered


class Lidar:
    name = "lidar"

    def __init__(self, params: LidarParams, noise: NoiseBank, obstacles: Obstacles, fitted: np.ndarray) -> None:
        self.params = params
        self.rate_hz = params.rate_hz
        self.noise = noise  # dim: bins
        self.obstacles = obstacles
        self.fitted = np.asarray(fitted, dtype=bool)
        self._rows = np.flatnonzero(self.fitted)
        a = params.ray_angles()
        self._body_dirs = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=1)  # (R, 3) FLU
        n = self.fitted.shape[0]
        self.peers = np.zeros((0, 4))  # (P, 4) x, y, z, radius: the other vehicles' bodies
        self.peer_of = np.full(n, -1, dtype=np.int64)  # each vehicle's own row in peers (-1: none)
        self.peer_group = np.zeros(0, dtype=np.int64)
        self.group = np.zeros(n, dtype=np.int64)

    def set_peers(self, positions: np.ndarray, own_rows: np.ndarray | None = None, groups: np.ndarray | None = None) -> None:
        """The vehicles' bodies the scan may hit: positions (P, 3); own_rows (N,) which row is each vehicle
        itself (-1: none); groups (P,) each body's world (the vehicles' own are ``self.group``)."""
        p = np.asarray(positions, float).reshape(-1, 3)
        self.peers = np.concatenate([p, np.full((p.shape[0], 1), self.params.body_radius_m)], axis=1)
        if own_rows is not None:
            self.peer_of = np.asarray(own_rows, dtype=np.int64)
        self.peer_group = np.zeros(p.shape[0], dtype=np.int64) if groups is None else np.asarray(groups, dtype=np.int64)

    def measure(self, truth: Truth, effects: Effects) -> LidarReading:
        p = self.params
        n = truth.pos_enu.shape[0]
        ranges = np.full((n, p.bins), np.inf)
        noise = self.noise.draw()  # every vehicle draws, fitted or not: its stream does not depend on the others
        rows = self._rows
        if rows.size:
            rot = truth.rotation[rows]
            terrain = self.obstacles.terrain
            dirs = np.ascontiguousarray(np.einsum("nij,rj->nri", rot, self._body_dirs))
            hits = np.empty((rows.size, dirs.shape[1]))
            obs = self.obstacles
            cast(np.ascontiguousarray(truth.pos_enu[rows]), dirs, obs.kinds, obs.at(truth.t), obs.poly, obs.nverts,
                 self.peers, self.peer_of[rows], self.peer_group, self.group[rows], p.range_m, True, hits,
                 terrain.grid, terrain.hdr)
            nearest = hits.reshape(rows.size, p.bins, RAYS_PER_BIN).min(axis=2)
            if effects.lidar_spoofed:
                self._spoofed(nearest, rows, truth, effects)
            seen = np.isfinite(nearest)
            ranges[rows] = np.where(seen, np.maximum(nearest + noise[rows] * p.noise_m, 0.0), np.inf)
        return LidarReading(ranges, self.fitted.copy())

    def _spoofed(self, nearest: np.ndarray, rows: np.ndarray, truth: Truth, effects: Effects) -> None:
        """A spoofer's pulses reach the scanner from its bearing: in the bins within its sector, a false
        return at its range where that is nearer than the true one (a first-return scanner takes the
        earliest echo), or none at all (removal). Only from within SPOOF_ELEVATION_RAD of the scan plane
        does its light enter the receiver."""
        src = effects.lidar_spoof_from_enu[rows]
        hit = np.flatnonzero(np.isfinite(src[:, 0]))
        if hit.size == 0:
            return
        centres = self.params.bin_angles()
        for k in hit:
            v = rows[k]
            rel = truth.rotation[v].T @ (src[k] - truth.pos_enu[v])  # the spoofer in body axes
            if abs(math.atan2(rel[2], math.hypot(rel[0], rel[1]))) > SPOOF_ELEVATION_RAD:
                continue
            az = math.atan2(rel[1], rel[0])
            off = np.abs(np.angle(np.exp(1j * (centres - az))))
            sector = off <= effects.lidar_spoof_half_width_rad[v]
            if effects.lidar_spoof_remove[v]:
                nearest[k, sector] = np.inf
            else:
                nearest[k, sector] = np.minimum(nearest[k, sector], effects.lidar_spoof_range_m[v])

    def points_enu(self, ranges: np.ndarray, pos: np.ndarray, rot: np.ndarray, ground_tol_m: float = 1.0) -> np.ndarray:
        """(K, 3) the returns of one vehicle's scan placed in ENU from a pose (what the vehicle believes: its
        estimate), at each bin's centre angle. Returns where the beam, from that pose, meets the ground
        (within ground_tol_m or 5 % of the range) are the ground and left out: a tilted scanner sees it ahead."""
        a = self.params.bin_angles()
        ok = np.isfinite(ranges)
        dirs = np.stack([np.cos(a[ok]), np.sin(a[ok]), np.zeros(int(ok.sum()))], axis=1) @ rot.T
        r = ranges[ok]
        terrain = self.obstacles.terrain
        if terrain.flat:
            down = -dirs[:, 2]
            to_ground = np.where(down > 1e-3, max(float(pos[2]) - terrain.grid[0, 0], 0.0) / np.maximum(down, 1e-3),
                                 np.inf)
        else:  # the terrain is on the vehicle's map: where each beam would meet it from this pose
            to_ground = np.empty(r.size)
            terrain_ranges(terrain.grid, terrain.hdr, np.asarray(pos, float), np.ascontiguousarray(dirs),
                           2.0 * self.params.range_m, to_ground)
        ground = np.abs(r - to_ground) < np.maximum(ground_tol_m, 0.05 * r)
        return pos[None, :] + dirs[~ground] * r[~ground, None]
