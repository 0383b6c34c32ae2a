"""The scene: the ground and the scenario's obstacles, as the referee, the sensors and avoidance see them.

One geometry for everything that looks at the world: the referee's distances (zuav.models.referee), the
downward rangefinder's and optical flow's ray to whatever is below (the ground, a roof, a sphere), the
lidar's rays (zuav.models.sensors.lidar) and the avoidance planner's clearance tests
(zuav.models.avoidance). Obstacles are vertical cylinders, boxes (a footprint rotated by its yaw, from
its base to its top), spheres and prisms (a building's footprint polygon extruded from its base to its
top, from GeoJSON); each may move along a scripted path. The ground is the plane z = 0 (DESIGN.md §4,
ENU with the origin on the ground), or a terrain: a grid of heights, bilinear between its posts and held
at its edges beyond it (``Terrain``; the dynamics' feet, the referee, the rays and the autopilot all stand
on the same surface).

Kernels take the obstacles as arrays: ``kinds`` (M,) and ``geo`` (M, 10) = cx, cy, cz, a, b, cos yaw,
sin yaw, base, top, polygon index; a prism's vertices are rows of ``poly`` (Q, V, 2) with ``nverts``.
"""

from __future__ import annotations

import math

import numba
import numpy as np

SHAPES = ("cylinder", "box", "sphere", "prism")
CYLINDER, BOX, SPHERE, PRISM = range(4)
NO_HIT = np.inf
# the flat ground of a world without a terrain: one post at z = 0 (terrain_at returns it everywhere)
FLAT_GRID = np.zeros((1, 1))
FLAT_HDR = np.array([0.0, 0.0, 1.0, 0.0, 0.0])  # x0, y0, spacing, highest post, steepest slope bound
RAY_MIN_STEP = 1e-3  # [D] a ray's smallest step, in post spacings: a dip below the surface thinner than
                     # this along the ray can be missed (1 cm at 10-m posts)
TERRAIN_BISECTIONS = 40  # [D] a ray's hit on the terrain to 2^-40 of its marching step


@numba.njit(cache=True)
def terrain_at(grid, hdr, x, y):
    """The terrain's height at (x, y) and its slope (dh/dx, dh/dy): bilinear in the cell of posts around
    the point (grid[j, i] at x0 + i s, y0 + j s; hdr = x0, y0, s, max); beyond the grid the edge post's
    height is held, flat across the edge."""
    ny, nx = grid.shape
    if nx == 1 and ny == 1:
        return grid[0, 0], 0.0, 0.0
    s = hdr[2]
    u = (x - hdr[0]) / s
    w = (y - hdr[1]) / s
    gx = 1.0
    gy = 1.0
    if u <= 0.0:
        u, gx = 0.0, 0.0
    elif u >= nx - 1:
        u, gx = nx - 1.0, 0.0
    if w <= 0.0:
        w, gy = 0.0, 0.0
    elif w >= ny - 1:
        w, gy = ny - 1.0, 0.0
    i = min(int(u), nx - 2)
    j = min(int(w), ny - 2)
    fu, fw = u - i, w - j
    h00, h10, h01, h11 = grid[j, i], grid[j, i + 1], grid[j + 1, i], grid[j + 1, i + 1]
    h = (1.0 - fu) * (1.0 - fw) * h00 + fu * (1.0 - fw) * h10 + (1.0 - fu) * fw * h01 + fu * fw * h11
    hx = gx * ((1.0 - fw) * (h10 - h00) + fw * (h11 - h01)) / s
    hy = gy * ((1.0 - fu) * (h01 - h00) + fu * (h11 - h10)) / s
    return h, hx, hy


@numba.njit(cache=True)
def terrain_heights(grid, hdr, xy, out):
    """out (N,) the terrain's height under each of xy (N, >=2)."""
    for v in range(xy.shape[0]):
        out[v] = terrain_at(grid, hdr, xy[v, 0], xy[v, 1])[0]


@numba.njit(cache=True)
def ray_terrain(grid, hdr, ox, oy, oz, ux, uy, uz, tmax):
    """Distance along a unit ray to the terrain's surface within tmax, or inf (also from below it). A flat
    ground is a plane; over a grid the ray steps by its height above the surface over the surface's slope
    bound (hdr[4]), so no crossing wider than RAY_MIN_STEP post spacings is stepped over, and the crossing
    is found by bisection."""
    ny, nx = grid.shape
    if nx == 1 and ny == 1:
        if uz < -1e-9:
            t = (grid[0, 0] - oz) / uz
            if 0.0 <= t <= tmax:
                return t
        return NO_HIT
    hmax = hdr[3]
    t = 0.0
    if oz > hmax:  # above every post: nothing until the ray comes down to the highest
        if uz >= 0.0:
            return NO_HIT
        t = (oz - hmax) / -uz
        if t > tmax:
            return NO_HIT
    f0 = oz + t * uz - terrain_at(grid, hdr, ox + t * ux, oy + t * uy)[0]
    if f0 <= 0.0:
        return t if t > 0.0 else NO_HIT  # from below the surface it meets nothing (as the plane's formula)
    horizontal = math.sqrt(ux * ux + uy * uy)
    # the height above the surface along the ray changes by at most lip per metre of ray: a step of f / lip
    # cannot pass under the surface and out again (a fixed step of half a post spacing did, where a rising
    # slope meets the held edge beyond the grid)
    lip = abs(uz) + horizontal * hdr[4] + 1e-12
    floor = RAY_MIN_STEP * hdr[2]
    while t < tmax:
        t1 = min(t + max(f0 / lip, floor), tmax)
        f1 = oz + t1 * uz - terrain_at(grid, hdr, ox + t1 * ux, oy + t1 * uy)[0]
        if f1 <= 0.0:
            a, b, fa, fb = t, t1, f0, f1
            for _ in range(TERRAIN_BISECTIONS):
                mid = 0.5 * (a + b)
                fm = oz + mid * uz - terrain_at(grid, hdr, ox + mid * ux, oy + mid * uy)[0]
                if fm > 0.0:
                    a, fa = mid, fm
                else:
                    b, fb = mid, fm
            # the last bracket: linear (exact on a plane, the rounding's width elsewhere)
            return a + (b - a) * fa / (fa - fb) if fa > fb else b
        if uz >= 0.0 and oz + t1 * uz > hmax:
            return NO_HIT  # climbing above every post
        t, f0 = t1, f1
    return NO_HIT


@numba.njit(cache=True)
def terrain_ranges(grid, hdr, origin, dirs, tmax, out):
    """out (R,) the distance from one origin along each of dirs (R, 3) to the terrain (inf within tmax)."""
    for r in range(dirs.shape[0]):
        out[r] = ray_terrain(grid, hdr, origin[0], origin[1], origin[2], dirs[r, 0], dirs[r, 1], dirs[r, 2], tmax)


class Terrain:
    """A scenario's ground: ``[terrain]`` heights (ENU m, grid[j][i] at x0 + i s, y0 + j s), or the flat
    plane z = 0 (None). ``grid``/``hdr`` are what the kernels take."""

    def __init__(self, spec=None) -> None:
        if spec is None or not spec.heights_m:
            self.grid, self.hdr = FLAT_GRID, FLAT_HDR
        else:
            self.grid = np.ascontiguousarray(np.asarray(spec.heights_m, float))
            x0, y0 = spec.origin_enu
            g = self.grid
            dx = np.abs(np.diff(g, axis=1)).max() if g.shape[1] > 1 else 0.0
            dy = np.abs(np.diff(g, axis=0)).max() if g.shape[0] > 1 else 0.0
            # a bound on the slope anywhere (bilinear: each component is at most its steepest post difference)
            slope = math.hypot(dx, dy) / spec.spacing_m
            self.hdr = np.array([x0, y0, spec.spacing_m, float(g.max()), slope])
        self.flat = self.grid.shape == (1, 1)

    def height(self, x, y) -> float:
        return float(terrain_at(self.grid, self.hdr, float(x), float(y))[0])

    def attitude_on(self, xy: np.ndarray, yaw: np.ndarray) -> np.ndarray:
        """(N, 2) roll and pitch (Z-Y-X Euler, rad) of a body at yaw (N,) whose z axis is the terrain's
        normal under each of xy (N, >=2): how a vehicle stands parked on a slope."""
        out = np.zeros((len(xy), 2))
        for v in range(len(xy)):
            _, gx, gy = terrain_at(self.grid, self.hdr, float(xy[v][0]), float(xy[v][1]))
            norm = math.sqrt(1.0 + gx * gx + gy * gy)
            nx, ny, nz = -gx / norm, -gy / norm, 1.0 / norm
            c, s = math.cos(yaw[v]), math.sin(yaw[v])
            fx, fy = c * nx + s * ny, -s * nx + c * ny  # the normal in the yawed frame
            out[v] = (math.asin(-fy), math.atan2(fx, nz))
        return out

    def ground_seen(self, pos: np.ndarray, rot: np.ndarray) -> np.ndarray:
        """(N,) the height of the terrain where a ray along each body's -z axis (rot (N, 3, 3)) from pos (N, 3)
        meets it: what a downward rangefinder reads on this map, as a ground height (the height under pos
        where the ray meets nothing)."""
        n = len(pos)
        out = np.empty(n)
        dirs = np.ascontiguousarray(-rot[:, :, 2])
        for v in range(n):
            t = ray_terrain(self.grid, self.hdr, pos[v, 0], pos[v, 1], pos[v, 2], dirs[v, 0], dirs[v, 1], dirs[v, 2], 1e4)
            out[v] = pos[v, 2] + t * dirs[v, 2] if math.isfinite(t) else terrain_at(self.grid, self.hdr, pos[v, 0],
                                                                                        pos[v, 1])[0]
        return out

    def heights(self, xy: np.ndarray) -> np.ndarray:
        """(N,) the height under each row of xy (N, >=2)."""
        xy = np.ascontiguousarray(np.asarray(xy, float).reshape(-1, np.shape(xy)[-1]))
        out = np.empty(xy.shape[0])
        if self.flat:
            out[:] = self.grid[0, 0]
        else:
            terrain_heights(self.grid, self.hdr, xy, out)
        return out


@numba.njit(cache=True)
def _polygon_distance(px, py, poly, nv):
    """Signed horizontal distance from a point to a polygon's boundary (negative inside; even-odd rule)."""
    best = np.inf
    inside = False
    j = nv - 1
    for i in range(nv):
        ax, ay, bx, by = poly[j, 0], poly[j, 1], poly[i, 0], poly[i, 1]
        ex, ey = bx - ax, by - ay
        ll = ex * ex + ey * ey
        s = 0.0 if ll <= 0.0 else min(1.0, max(0.0, ((px - ax) * ex + (py - ay) * ey) / ll))
        dx, dy = px - (ax + s * ex), py - (ay + s * ey)
        d = dx * dx + dy * dy
        if d < best:
            best = d
        if (ay > py) != (by > py) and px < ax + (py - ay) * ex / ey:
            inside = not inside
        j = i
    d = math.sqrt(best)
    return -d if inside else d


@numba.njit(cache=True)
def _distance(px, py, pz, kind, cx, cy, cz, a, b, cos_y, sin_y, base, top, poly, nv):
    """Distance from a point to an obstacle's surface (negative inside); poly (V, 2), nv: a prism's footprint."""
    if kind == SPHERE:
        return math.sqrt((px - cx) ** 2 + (py - cy) ** 2 + (pz - cz) ** 2) - a
    dz = max(base - pz, pz - top)  # > 0 below or above it
    if kind == CYLINDER:
        dh = math.sqrt((px - cx) ** 2 + (py - cy) ** 2) - a
    elif kind == PRISM:
        dh = _polygon_distance(px - cx, py - cy, poly, nv)
    else:  # a box: a x b along its own axes
        lx = cos_y * (px - cx) + sin_y * (py - cy)
        ly = -sin_y * (px - cx) + cos_y * (py - cy)
        qx, qy = abs(lx) - 0.5 * a, abs(ly) - 0.5 * b
        if qx > 0.0 or qy > 0.0:
            dh = math.sqrt(max(qx, 0.0) ** 2 + max(qy, 0.0) ** 2)
        else:
            dh = max(qx, qy)
    if dz <= 0.0:
        return dh
    if dh <= 0.0:
        return dz
    return math.sqrt(dh * dh + dz * dz)


@numba.njit(cache=True)
def scene_distance(px, py, pz, kinds, geo, poly, nverts):
    """Distance from a point to the nearest obstacle (inf without obstacles) and that obstacle's index."""
    best, which = np.inf, -1
    for o in range(kinds.shape[0]):
        q = int(geo[o, 9])
        d = _distance(px, py, pz, kinds[o], geo[o, 0], geo[o, 1], geo[o, 2], geo[o, 3], geo[o, 4], geo[o, 5],
                      geo[o, 6], geo[o, 7], geo[o, 8], poly[q], nverts[q])
        if d < best:
            best, which = d, o
    return best, which


@numba.njit(cache=True)
def _slab(o, u, lo, hi, t0, t1):
    """Clip the ray interval [t0, t1] to lo <= o + t u <= hi (t0 > t1: empty)."""
    if abs(u) < 1e-12:
        if o < lo or o > hi:
            return 1.0, 0.0
        return t0, t1
    a, b = (lo - o) / u, (hi - o) / u
    if a > b:
        a, b = b, a
    return max(t0, a), min(t1, b)


@numba.njit(cache=True)
def _ray_obstacle(ox, oy, oz, ux, uy, uz, kind, g, poly, nv, tmax):
    """Distance along a unit ray to an obstacle's surface (0 from inside), or inf."""
    cx, cy, cz, a, b, cs, sn, base, top = g[0], g[1], g[2], g[3], g[4], g[5], g[6], g[7], g[8]
    if kind == SPHERE:
        dx, dy, dz = ox - cx, oy - cy, oz - cz
        bq = dx * ux + dy * uy + dz * uz
        cq = dx * dx + dy * dy + dz * dz - a * a
        if cq <= 0.0:
            return 0.0
        disc = bq * bq - cq
        if disc < 0.0:
            return NO_HIT
        t = -bq - math.sqrt(disc)
        return t if 0.0 <= t <= tmax else NO_HIT
    # the vertical extent first
    t0, t1 = _slab(oz, uz, base, top, 0.0, tmax)
    if t0 > t1:
        return NO_HIT
    dx, dy = ox - cx, oy - cy
    if kind == BOX:
        lx, ly = cs * dx + sn * dy, -sn * dx + cs * dy
        lux, luy = cs * ux + sn * uy, -sn * ux + cs * uy
        t0, t1 = _slab(lx, lux, -0.5 * a, 0.5 * a, t0, t1)
        t0, t1 = _slab(ly, luy, -0.5 * b, 0.5 * b, t0, t1)
        return t0 if t0 <= t1 else NO_HIT
    if kind == CYLINDER:
        aa = ux * ux + uy * uy
        bq = dx * ux + dy * uy
        cq = dx * dx + dy * dy - a * a
        if aa < 1e-12:
            return t0 if cq <= 0.0 else NO_HIT
        disc = bq * bq - aa * cq
        if disc < 0.0:
            return NO_HIT
        r = math.sqrt(disc)
        s0, s1 = (-bq - r) / aa, (-bq + r) / aa
        t0, t1 = max(t0, s0), min(t1, s1)
        return t0 if t0 <= t1 else NO_HIT
    # a prism: inside its footprint at t0, or the first crossing of an edge inside [t0, t1]
    if _polygon_distance(dx + t0 * ux, dy + t0 * uy, poly, nv) <= 0.0:
        return t0
    best = NO_HIT
    j = nv - 1
    for i in range(nv):
        ax, ay = poly[j, 0], poly[j, 1]
        ex, ey = poly[i, 0] - ax, poly[i, 1] - ay
        den = ux * ey - uy * ex
        if abs(den) > 1e-12:
            wx, wy = ax - dx, ay - dy
            t = (wx * ey - wy * ex) / den
            s = (wx * uy - wy * ux) / den
            if 0.0 <= s <= 1.0 and t0 <= t <= t1 and t < best:
                best = t
        j = i
    return best


@numba.njit(cache=True)
def cast(origin, dirs, kinds, geo, poly, nverts, spheres, skip, sgroup, vgroup, tmax, ground, out, tgrid, thdr):
    """Rays from N origins: dirs (N, R, 3) unit vectors; out (N, R) the distance to the first thing hit
    within tmax (inf: nothing). spheres (P, 4) extra bodies (other vehicles: x, y, z, radius); vehicle v
    skips spheres[skip[v]] (itself) and those of another group (sgroup (P,) against vgroup (N,): the
    variants of a campaign stack fly in worlds of their own). ground: the terrain (tgrid, thdr; see
    terrain_at) counts."""
    for v in range(origin.shape[0]):
        ox, oy, oz = origin[v, 0], origin[v, 1], origin[v, 2]
        for r in range(dirs.shape[1]):
            ux, uy, uz = dirs[v, r, 0], dirs[v, r, 1], dirs[v, r, 2]
            best = NO_HIT
            if ground:
                best = ray_terrain(tgrid, thdr, ox, oy, oz, ux, uy, uz, tmax)
            for o in range(kinds.shape[0]):
                q = int(geo[o, 9])
                t = _ray_obstacle(ox, oy, oz, ux, uy, uz, kinds[o], geo[o], poly[q], nverts[q], min(best, tmax))
                if t < best:
                    best = t
            for s in range(spheres.shape[0]):
                if s == skip[v] or sgroup[s] != vgroup[v]:
                    continue
                dx, dy, dz = ox - spheres[s, 0], oy - spheres[s, 1], oz - spheres[s, 2]
                bq = dx * ux + dy * uy + dz * uz
                cq = dx * dx + dy * dy + dz * dz - spheres[s, 3] ** 2
                disc = bq * bq - cq
                if disc >= 0.0:
                    t = -bq - math.sqrt(disc)
                    if 0.0 <= t < best and t <= tmax:
                        best = t
            out[v, r] = best


class Obstacles:
    """The scenario's obstacles as arrays for the kernels, at any time (moving ones on their paths).

    ``specs`` are scenario Obstacle entries; a prism's ``footprint`` is its polygon ([[x, y], ...] ENU m,
    relative to its centre, which is [0, 0] for buildings read from GeoJSON)."""

    def __init__(self, obstacles, terrain: Terrain | None = None) -> None:
        self.terrain = terrain if terrain is not None else Terrain()
        self.specs = list(obstacles)
        self.kinds = np.array([SHAPES.index(o.shape) for o in self.specs], dtype=np.int64)
        self.names = [f"obstacle/{o.id or i}" for i, o in enumerate(self.specs)]
        self.geo = np.zeros((len(self.specs), 10))
        self.moving = [i for i, o in enumerate(self.specs) if o.path]
        self._paths = {i: np.asarray(self.specs[i].path, float) for i in self.moving}
        prisms = [o for o in self.specs if o.shape == "prism"]
        nv_max = max([len(o.footprint) for o in prisms], default=1)
        self.poly = np.zeros((max(len(prisms), 1), nv_max, 2))
        self.nverts = np.zeros(max(len(prisms), 1), dtype=np.int64)
        q = 0
        for i, o in enumerate(self.specs):
            c = list(o.center) + [0.0] * (3 - len(o.center))
            yaw = math.radians(o.yaw_deg)
            a = o.size_m[0] if o.shape == "box" else o.radius_m
            b = o.size_m[1] if o.shape == "box" else 0.0
            index = 0.0
            if o.shape == "prism":
                fp = np.asarray(o.footprint, float)
                self.poly[q, :len(fp)] = fp
                self.nverts[q] = len(fp)
                index, q = float(q), q + 1
            ground = 0.0
            if not self.terrain.flat and o.shape != "sphere":
                # it stands on the terrain: its base and top are above the ground at its centre (a prism's:
                # the lowest under its footprint, so no corner floats); a moving one keeps that height
                under = np.asarray(o.footprint, float) + np.asarray(c[:2]) if o.shape == "prism" else np.array([c[:2]])
                ground = float(self.terrain.heights(under).min())
            self.geo[i] = (c[0], c[1], c[2], a, b, math.cos(yaw), math.sin(yaw), ground + o.base_m, ground + o.height_m,
                           index)
        self._t: float | None = None

    def __len__(self) -> int:
        return len(self.specs)

    def at(self, t: float) -> np.ndarray:
        """geo with the moving obstacles' centres at time t (linear between their path's points, held at the ends)."""
        if self.moving and t != self._t:
            for i in self.moving:
                p = self._paths[i]
                for k in range(1, p.shape[1]):
                    self.geo[i, k - 1] = np.interp(t, p[:, 0], p[:, k])
            self._t = t
        return self.geo

    def velocity(self, t: float) -> np.ndarray:
        """(M, 3) each obstacle's velocity at time t (zero for standing ones and past a path's ends)."""
        v = np.zeros((len(self.specs), 3))
        for i in self.moving:
            p = self._paths[i]
            k = int(np.searchsorted(p[:, 0], t, side="right"))
            if 0 < k < p.shape[0]:
                dt = p[k, 0] - p[k - 1, 0]
                if dt > 0:
                    v[i, :p.shape[1] - 1] = (p[k, 1:] - p[k - 1, 1:]) / dt
        return v

    def distance(self, t: float, point) -> float:
        """Distance from a point to the nearest obstacle at time t (inf without obstacles)."""
        if not self.specs:
            return math.inf
        d, _ = scene_distance(float(point[0]), float(point[1]), float(point[2]), self.kinds, self.at(t), self.poly,
                              self.nverts)
        return float(d)


_NO_SPHERES = np.zeros((0, 4))
_NO_GROUPS = np.zeros(0, dtype=np.int64)


def ray_down(obstacles: Obstacles, t: float, pos: np.ndarray, rot: np.ndarray, tmax: float) -> np.ndarray:
    """(N,) distance along each body's -z axis to the ground or an obstacle below it (inf beyond tmax)."""
    n = pos.shape[0]
    dirs = -rot[:, :, 2].reshape(n, 1, 3)
    out = np.empty((n, 1))
    cast(pos, np.ascontiguousarray(dirs), obstacles.kinds, obstacles.at(t), obstacles.poly, obstacles.nverts,
         _NO_SPHERES, np.full(n, -1, dtype=np.int64), _NO_GROUPS, np.zeros(n, dtype=np.int64), tmax, True, out,
         obstacles.terrain.grid, obstacles.terrain.hdr)
    return out[:, 0]
