"""Compile (or load from numba's on-disk cache) every kernel a vehicle uses, before it has deadlines.

Numba compiles a kernel on its first call. In a lockstep run that first call would happen inside a
step, at take-off or on the first rangefinder fusion, and on a fresh install several processes would
compile at once and miss the clock's step timeout. Flying a throwaway vehicle through take-off, a
mission leg, stop and landing touches every kernel; with a warm cache this costs a few tens of ms.
"""

from __future__ import annotations

from zuav.scenario import Scenario, Vehicle


def warm_up() -> None:
    from zuav.runtime.stack import VehicleStack

    scn = Scenario(name="warmup", duration_s=30.0, vehicles=[
        Vehicle(id=1, start=[0.0, 0.0, 0.0], takeoff_time_s=0.0, takeoff_alt_m=3.0, mission=[[4.0, 0.0, 3.0]])])
    st = VehicleStack(scn)
    st.run(int(4.0 / st.dt))  # take-off and the first leg: planner, range and flow fusion
    st.autopilot.command(0, st.t, "hold")
    st.autopilot.command(0, st.t, "land")
    st.run(25)
