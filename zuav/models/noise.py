"""Per-vehicle random streams.

DESIGN.md §3: each vehicle's randomness comes from its own generator, seeded from the scenario's seed
and the vehicle's id, so a vehicle draws the same numbers whether it is stepped alone in its own
process or among thousands in the batch runtime. Every noise source of a vehicle has its own stream
(``stream`` below), and draws are buffered in fixed-size chunks so that a vectorised step costs one
generator call per vehicle per chunk, not per step.
"""

from __future__ import annotations

import math

import numba
import numpy as np

# One stream id per noise source; never reorder (it would change every recorded run).
STREAM_IMU = 1
STREAM_GNSS = 2
STREAM_BARO = 3
STREAM_MAG = 4
STREAM_RANGE = 5
STREAM_FLOW = 6
STREAM_IMU_TURN_ON = 7
STREAM_BARO_TURN_ON = 8
STREAM_WIND = 9
STREAM_IMU2 = 10  # the second IMU of a vehicle with redundant IMUs
STREAM_IMU2_TURN_ON = 11
STREAM_NET = 12  # the inter-UAV channel's loss draws (zuav.models.swarm, counter-based)
STREAM_LIDAR = 13
STREAM_CAMERA_DOWN = 14  # per-pixel noise of the cameras (zuav.models.sensors.camera)
STREAM_CAMERA_FRONT = 15
STREAM_IMU_CLOCK = 16  # each IMU part's clock error at turn-on (zuav.models.sensors.imu.ImuParams.clock_sigma)
STREAM_IMU2_CLOCK = 17
STREAM_FAULTS = 100  # + 16 x the sensor's place in the sensor table


def vehicle_generator(seed: int, vehicle_id: int, stream: int) -> np.random.Generator:
    """The generator of one noise stream of one vehicle."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence([int(seed), int(vehicle_id), int(stream)])))


def seeds_of(seed, vehicle_ids) -> list[int]:
    """One seed per vehicle: the scenario's for all (an int), or each vehicle's own (a sequence: the
    variants of a campaign stacked in one batch, each with its scenario's seed)."""
    ids = list(vehicle_ids)
    if isinstance(seed, (int, np.integer)):
        return [int(seed)] * len(ids)
    seeds = [int(s) for s in seed]
    if len(seeds) != len(ids):
        raise ValueError(f"{len(seeds)} seeds for {len(ids)} vehicles")
    return seeds


class NoiseBank:
    """Standard-normal draws of shape (N, dim) per call, each row from its own vehicle's stream."""

    def __init__(self, seed, vehicle_ids, stream: int, dim: int, chunk: int = 256) -> None:
        self._gens = [vehicle_generator(s, vid, stream) for s, vid in zip(seeds_of(seed, vehicle_ids), vehicle_ids)]
        self.dim = dim
        self.chunk = chunk
        self._buf = np.empty((len(self._gens), chunk, dim))
        self._next = chunk

    def draw(self) -> np.ndarray:
        """Next (N, dim) block of independent standard normals."""
        buf, k = self.draw_at()
        return buf[:, k, :]

    def draw_at(self) -> tuple[np.ndarray, int]:
        """The next block as (buffer (N, chunk, dim), k): it is buffer[:, k, :] (for kernels, which then see
        one array type whatever N is; a view's layout depends on N)."""
        if self._next == self.chunk:
            for i, g in enumerate(self._gens):
                self._buf[i] = g.standard_normal((self.chunk, self.dim))
            self._next = 0
        k = self._next
        self._next += 1
        return self._buf, k


def turn_on_draw(seed, vehicle_ids, stream: int, dim: int) -> np.ndarray:
    """One (N, dim) standard-normal draw per vehicle from a stream used only once (turn-on biases)."""
    return np.stack([vehicle_generator(s, vid, stream).standard_normal(dim)
                     for s, vid in zip(seeds_of(seed, vehicle_ids), vehicle_ids)])


# -- counter-based normal draws ------------------------------------------------------------------------
# For a draw that must be the same whatever else is drawn around it (an attacker's tracker noise per target
# and step, seen in any order and among any number of targets): no generator state, a hash of the draw's
# coordinates. SplitMix64's increment and finaliser (Steele, Lea & Flood, "Fast splittable pseudorandom
# number generators", OOPSLA 2014; the finaliser is Stafford's Mix13) hash the key and counter, then each
# (row, component); 53-bit uniforms in (0, 1) go through the Box-Muller transform (Box & Muller, Ann. Math.
# Statist. 1958). One compiled loop, element by element: a thousand targets cost ~30 us, where building a
# numpy Generator per target cost ~25 us each.
_GOLDEN, _M1, _M2 = 0x9E3779B97F4A7C15, 0xBF58476D1CE4E5B9, 0x94D049BB133111EB
_MASK = (1 << 64) - 1


def _mix_int(h: int, word: int) -> int:
    """SplitMix64 on Python ints: the hash h after one more word."""
    z = (h + _GOLDEN * ((word & _MASK) + 1)) & _MASK
    z = ((z ^ (z >> 30)) * _M1) & _MASK
    z = ((z ^ (z >> 27)) * _M2) & _MASK
    return z ^ (z >> 31)


@numba.njit(cache=True)
def _mix(h, word):
    """_mix_int on uint64 (wrapping arithmetic)."""
    z = h + numba.uint64(_GOLDEN) * (word + numba.uint64(1))
    z = (z ^ (z >> numba.uint64(30))) * numba.uint64(_M1)
    z = (z ^ (z >> numba.uint64(27))) * numba.uint64(_M2)
    return z ^ (z >> numba.uint64(31))


@numba.njit(cache=True)
def _counter_normals(h, rows, out):
    pairs = (out.shape[1] + 1) // 2
    for i in range(rows.shape[0]):
        per_row = _mix(h, numba.uint64(rows[i]))
        for j in range(pairs):
            a = _mix(per_row, numba.uint64(2 * j))
            b = _mix(per_row, numba.uint64(2 * j + 1))
            u1 = (float(a >> numba.uint64(11)) + 0.5) * (1.0 / 9007199254740992.0)  # 53 bits, in (0, 1)
            u2 = (float(b >> numba.uint64(11)) + 0.5) * (1.0 / 9007199254740992.0)
            r = math.sqrt(-2.0 * math.log(u1))
            out[i, 2 * j] = r * math.cos(2.0 * math.pi * u2)
            if 2 * j + 1 < out.shape[1]:
                out[i, 2 * j + 1] = r * math.sin(2.0 * math.pi * u2)


def counter_normals(key, rows, counter: int, dim: int) -> np.ndarray:
    """(len(rows), dim) standard normals, each a function of (key, counter, row, component) alone: key a
    sequence of ints (seed, stream ids), counter an int (e.g. the step), rows non-negative ints (e.g.
    vehicle ids)."""
    h = 0
    for word in (*key, counter):
        h = _mix_int(h, int(word))
    rows = np.asarray(rows, dtype=np.int64).reshape(-1)
    out = np.empty((rows.size, dim))
    _counter_normals(np.uint64(h), rows, out)
    return out
