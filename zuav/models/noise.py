"""Per-vehicle random streams.

DESIGN.md §3: each vehicle's randomness comes from its own generator, seeded from the scenario's seed
and the vehicle's id, so a vehicle draws the same numbers whether it is stepped alone in its own
process or among thousands in the batch runtime. Every noise source of a vehicle has its own stream
(``stream`` below), and draws are buffered in fixed-size chunks so that a vectorised step costs one
generator call per vehicle per chunk, not per step.
"""

from __future__ import annotations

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
