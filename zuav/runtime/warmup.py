"""Compile (or load from numba's on-disk cache) every kernel a vehicle uses, before it has deadlines.

Numba compiles a kernel on its first call. In a lockstep run that first call would happen inside a
step, at take-off or on the first rangefinder fusion, and on a fresh install several processes would
compile at once and miss the clock's step timeout. Flying a throwaway vehicle through take-off, a
mission leg, stop and landing touches every kernel; with a warm cache this costs a few tens of ms.
"""

from __future__ import annotations

import time
from pathlib import Path

from zuav.scenario import Scenario, Vehicle

# [measured] the first run after an install compiles every kernel: ~70 s on the 2-core machine CI uses
# (benchmarks first_run_compile_s: 69 s on 2026-12-25 with the fused sensor step, 48 s for the commit before
# in the same hour; .ci/installed-check prints it); later runs load them from numba's cache in about a second
FIRST_COMPILE_S = 70


def cache_is_cold() -> bool:
    """No kernel has been compiled for this install yet (numba caches them beside the sources, or in
    NUMBA_CACHE_DIR when that folder is read-only)."""
    import os

    models = Path(__file__).resolve().parent.parent / "models"
    where = [models / "__pycache__"]
    if os.environ.get("NUMBA_CACHE_DIR"):
        where.append(Path(os.environ["NUMBA_CACHE_DIR"]))
    return not any(any(d.rglob("*.nbi")) for d in where if d.is_dir())


_warm = False  # this interpreter has flown the warm-up (an agent forked from a warm zygote inherits it)


def warm_up(announce=None) -> None:
    """Compile or load every kernel, once per interpreter. With announce (a print-like callable), a cold
    cache is said out loud first, with what it costs, and how long it took after."""
    global _warm
    if _warm:
        return
    cold = announce is not None and cache_is_cold()
    if cold:
        announce(f"zuav: compiling the numerical kernels (once per install, about {FIRST_COMPILE_S} s on two cores)")
    t0 = time.perf_counter()
    _fly()
    _warm = True
    if cold:
        announce(f"zuav: kernels compiled in {time.perf_counter() - t0:.0f} s; later runs load them from the cache")


def _fly() -> None:
    from zuav.runtime.stack import VehicleStack

    from zuav.scenario import CameraSpec, CamerasSpec, Obstacle

    # two vehicles and an obstacle of each shape (far away): the referee's kernels too; the parked one has
    # both cameras (8 x 8 pixels: the kernels are the same at any size)
    tiny = CameraSpec(width=8, height=8, fov_deg=42.0, rate_hz=25.0, color=True)
    scn = Scenario(name="warmup", duration_s=30.0, vehicles=[
        Vehicle(id=1, start=[0.0, 0.0, 0.0], takeoff_time_s=0.0, takeoff_alt_m=3.0, mission=[[4.0, 0.0, 3.0]]),
        Vehicle(id=2, start=[30.0, 0.0, 0.0], takeoff_time_s=1e9, cameras=["down", "front"])],
        cameras=CamerasSpec(down=tiny, front=tiny),
        obstacles=[Obstacle(center=[500.0, 0.0], radius_m=1.0, height_m=5.0),
                   Obstacle(center=[500.0, 50.0], shape="box", size_m=[2.0, 3.0], height_m=5.0),
                   Obstacle(center=[500.0, 90.0, 5.0], shape="sphere", radius_m=1.0)])
    st = VehicleStack(scn)
    st.judge_vehicles()
    st.run(st.div_autopilot)
    st.judge_vehicles()
    st.referee.pair(0, 2, 0.0, 0.04, st.state[0, 0:3], st.state[0, 0:3], st.state[1, 0:3], st.state[1, 0:3])
    st.run(int(4.0 / st.dt))  # take-off and the first leg: planner, range and flow fusion
    st.autopilot.command(0, st.t, "hold")
    st.autopilot.command(0, st.t, "land")
    st.run(25)
    # one vehicle alone and two, over open ground: some arrays' layouts differ at N = 1 (a row of a buffer is
    # contiguous), the kernels compile for each layout, and without obstacles the downward sensors take
    # the plane's kernel
    open_ground = Scenario(name="warmup-open", duration_s=30.0, vehicles=scn.vehicles)
    for n in (1, 2):
        few = VehicleStack(open_ground, open_ground.vehicles[:n])
        few.judge_vehicles()
        few.run(int(1.0 / few.dt))
    import numpy as np

    from zuav.models.sensors.camera import frame_shift

    frame_shift(np.zeros((8, 8)), np.zeros((8, 8)))  # the image flow's registration
    from zuav.models.noise import counter_normals

    counter_normals((0, 0), [1], 0, 3)  # the attackers' tracker noise
