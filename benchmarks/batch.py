"""Batch runtime and planner throughput, each against a baseline measured in the same run."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from zuav.models import planner
from zuav.runtime.stack import VehicleStack
from zuav.scenario import Scenario, Vehicle

PHYSICS_HZ = 250


def grid_scenario(n: int) -> Scenario:
    side = int(math.ceil(math.sqrt(n)))
    vehicles = []
    for i in range(n):
        x, y = 12.0 * (i % side), 12.0 * (i // side)
        vehicles.append(Vehicle(id=i % 255 + 1, start=[x, y, 0.0], takeoff_time_s=0.5,
                                mission=[[x + 30, y, 10.0], [x + 30, y + 30, 12.0], [x, y, 10.0]]))
    return Scenario(name="bench", duration_s=60.0, vehicles=vehicles, seed=1)


def stack_throughput(n: int, full_loop: bool, warmup_s: float = 2.0, window_s: float = 0.7) -> float:
    """Drone-seconds of simulated time per wall second in flight after take-off (median of 3 windows)."""
    st = VehicleStack(grid_scenario(n), full_loop=full_loop)
    while st.t < warmup_s:
        st.step()
    rates = []
    for _ in range(3):
        steps = 0
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < window_s:
            for _ in range(25):
                st.step()
            steps += 25
        rates.append(n * steps * st.dt / (time.perf_counter() - t0))
    return float(np.median(rates))


def under_attack(scn: Scenario) -> Scenario:
    """The same scenario with a GNSS jammer and a drag-off spoofer that reach every vehicle (a 1 uW jammer that degrades C/N0 without denying the fix beyond ~15 m,
    and a -5 dBm spoofer in the middle of the grid, on from the start)."""
    from zuav.scenario import Attacker

    xs = [v.start[0] for v in scn.vehicles]
    ys = [v.start[1] for v in scn.vehicles]
    centre = [0.5 * (min(xs) + max(xs)), 0.5 * (min(ys) + max(ys)), 2.0]
    scn.attackers = [Attacker(id="jam", kind="jammer", pos=centre, eirp_dbm=-30.0),
                     Attacker(id="drag", kind="gnss-spoof", pos=centre, eirp_dbm=-5.0, strategy="ramp",
                              offset_enu=[50.0, 0.0, 0.0], multi="per-victim")]
    return scn


def attacked_throughput(n: int, attacked: bool, warmup_s: float = 2.0, window_s: float = 0.7) -> float:
    """Drone-seconds per wall second of the batch runtime's loop (world update at each lockstep step,
    then the stack's physics steps), with or without the attackers of :func:`under_attack`. The nominal
    twin the batch runtime flies for summary.json is left out: it is a second, clean stack."""
    from zuav.runtime.world import BatchWorld

    scn = grid_scenario(n)
    if attacked:
        scn = under_attack(scn)
    st = VehicleStack(scn)
    world = BatchWorld(scn, st)
    div = st.div_autopilot

    def lockstep() -> None:
        world.update(st)
        st.run(div)

    while st.t < warmup_s:
        lockstep()
    rates = []
    for _ in range(3):
        steps = 0
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < window_s:
            lockstep()
            steps += div
        rates.append(n * steps * st.dt / (time.perf_counter() - t0))
    return float(np.median(rates))


def seed_style_dynamics(min_wall_s: float = 0.5) -> float:
    """Baseline: the seed's 12-state model (Sabatino eq. 2.22) in scalar Python with a hand RK4 at
    250 Hz and a constant hover input, the way one vehicle is simulated in a plain Python loop."""
    m, ix, iy, iz, g = 1.0, 8.1e-3, 8.1e-3, 14.2e-3, 9.81

    def f(x, u):
        ft, tx, ty, tz = u
        _, vx, _, vy, _, vz, ph, dph, th, dth, ps, dps = x
        return [vx, ft / m * (math.sin(ph) * math.sin(ps) + math.cos(ph) * math.cos(ps) * math.sin(th)),
                vy, ft / m * (math.cos(ph) * math.sin(ps) * math.sin(th) - math.cos(ps) * math.sin(ph)),
                vz, -g + ft / m * math.cos(ph) * math.cos(th),
                dph, (iy - iz) / ix * dth * dps + tx / ix, dth, (iz - ix) / iy * dph * dps + ty / iy,
                dps, (ix - iy) / iz * dph * dth + tz / iz]

    x = [0.0] * 12
    x[4] = 10.0
    u = (m * g, 0.0, 0.0, 0.0)
    dt = 1.0 / PHYSICS_HZ
    steps = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < min_wall_s:
        for _ in range(200):
            k1 = f(x, u)
            k2 = f([a + 0.5 * dt * b for a, b in zip(x, k1)], u)
            k3 = f([a + 0.5 * dt * b for a, b in zip(x, k2)], u)
            k4 = f([a + dt * b for a, b in zip(x, k3)], u)
            x = [a + dt / 6 * (b + 2 * c + 2 * d + e) for a, b, c, d, e in zip(x, k1, k2, k3, k4)]
        steps += 200
    return steps * dt / (time.perf_counter() - t0)


def _problems(m: int, rng):
    p0, v0, a0, pf = (rng.normal(size=(m, 3)) * s for s in (3.0, 1.0, 1.0, 10.0))
    return p0, v0, a0, pf, np.zeros((m, 3)), np.zeros((m, 3)), rng.uniform(1.0, 4.0, m)


def planner_rates(m: int = 200_000) -> dict[str, float]:
    rng = np.random.default_rng(0)
    args = _problems(m, rng)
    planner.generate(*(a[:10] for a in args))
    t0 = time.perf_counter()
    prims = planner.generate(*args)
    gen = m / (time.perf_counter() - t0)
    planner.input_feasibility(planner.generate(*(a[:10] for a in args)))
    mf = m // 4
    sub = planner.generate(*(a[:mf] for a in args))
    t0 = time.perf_counter()
    sub = planner.generate(*(a[:mf] for a in args))
    planner.input_feasibility(sub)
    feas = mf / (time.perf_counter() - t0)
    # baseline: the same closed form, one primitive at a time in Python (how reference code is used)
    mb = 20_000
    p0, v0, a0, pf, vf, af, t = (a[:mb] for a in args)
    t0 = time.perf_counter()
    for i in range(mb):
        for ax in range(3):
            T = float(t[i])
            dp = pf[i, ax] - p0[i, ax] - v0[i, ax] * T - a0[i, ax] * T * T / 2
            dv = vf[i, ax] - v0[i, ax] - a0[i, ax] * T
            da = af[i, ax] - a0[i, ax]
            _ = ((720 * dp - 360 * T * dv + 60 * T * T * da) / T ** 5,
                 (-360 * T * dp + 168 * T * T * dv - 24 * T ** 3 * da) / T ** 5,
                 (60 * T * T * dp - 24 * T ** 3 * dv + 3 * T ** 4 * da) / T ** 5)
    base = mb / (time.perf_counter() - t0)
    return {"generate": gen, "generate_and_feasibility": feas, "baseline_python_loop": base,
            "count": float(len(prims))}


def crazyflow_rates(ns) -> dict | None:
    """Crazyflow's rates (benchmarks.crazyflow_peer) under the interpreter in ZUAV_CRAZYFLOW_PYTHON, in this
    run and with this process's CPU affinity; None when the variable is not set."""
    import json
    import os
    import subprocess

    python = os.environ.get("ZUAV_CRAZYFLOW_PYTHON")
    if not python:
        return None
    import tempfile

    peer = Path(__file__).resolve().parent / "crazyflow_peer.py"
    with tempfile.TemporaryDirectory() as d:  # MuJoCo writes its log into the working directory
        out = subprocess.run([python, str(peer), *map(str, ns)], capture_output=True, text=True, timeout=1800,
                             check=True, cwd=d)
    return json.loads(out.stdout.strip().splitlines()[-1])
