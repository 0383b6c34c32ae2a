"""Hostile commands: schema-valid but absurd ones are refused with a reason; land and rtl always pass."""

import numpy as np
import pytest

from zuav.models.commands import Geofence, check_command

HOME = np.zeros(3)
FENCE = Geofence()


@pytest.mark.parametrize("kind, target, altitude, waypoints, reason", [
    ("goto", None, None, None, "missing"),
    ("goto", [1e9, 0.0, 10.0], None, None, "geofence"),
    ("goto", [10.0, 0.0, -20.0], None, None, "below the minimum"),
    ("goto", [10.0, 0.0, 500.0], None, None, "above the geofence"),
    ("goto", [float("nan"), 0.0, 10.0], None, None, "not finite"),
    ("takeoff", None, 1e6, None, "takeoff altitude"),
    ("mission", None, None, [], "no waypoints"),
    ("mission", None, None, [[0.0, 0.0, 10.0]] * 501, "at most"),
    ("mission", None, None, [[0.0, 0.0, 10.0], [5e3, 0.0, 10.0]], "waypoint 1"),
    ("flip", None, None, None, "unknown"),
])
def test_absurd_commands_are_rejected_with_a_reason(kind, target, altitude, waypoints, reason):
    assert reason in check_command(kind, target, altitude, waypoints, HOME, FENCE)


@pytest.mark.parametrize("kind", ["land", "rtl", "hold"])
def test_land_rtl_and_hold_always_pass(kind):
    assert check_command(kind, None, None, None, HOME, FENCE) is None


def test_reasonable_commands_pass():
    assert check_command("goto", [20.0, 10.0, 15.0], None, None, HOME, FENCE) is None
    assert check_command("takeoff", None, 10.0, None, HOME, FENCE) is None
    assert check_command("mission", None, None, [[5.0, 5.0, 10.0]], HOME, FENCE) is None


@pytest.mark.parametrize("velocity, reason", [
    (None, "missing"), ([1.0, 2.0], "must be"), ([float("inf"), 0.0, 0.0], "finite"),
    ([15.0, 0.0, 0.0], "at most"), ([0.0, 0.0, -8.0], "at most")])
def test_an_absurd_velocity_setpoint_is_refused(velocity, reason):
    assert reason in check_command("velocity", None, None, None, HOME, FENCE, velocity=velocity)
    assert check_command("velocity", None, None, None, HOME, FENCE, velocity=[3.0, -4.0, 1.0]) is None


def test_a_velocity_setpoint_is_flown_while_holding_and_ignored_on_the_ground_and_in_a_failsafe():
    """The velocity command through the autopilot's dispatch, the stack flying it: east at 2 m/s for 4 s
    moves the vehicle ~7 m east (1 s to reach the speed), nothing else; on the ground nothing happens."""
    from zuav.models.autopilot import HOLD, ON_GROUND
    from zuav.runtime.stack import VehicleStack
    from zuav.scenario import parse_scenario

    scn = parse_scenario('name = "v"\nduration_s = 60.0\n[sensors]\nideal = true\n'
                         '[[vehicles]]\nid = 1\nstart = [0.0, 0.0, 0.0]\ntakeoff_time_s = 2.0\ntakeoff_alt_m = 10.0\n'
                         'mission_end = "hold"\n')
    st = VehicleStack(scn)
    ap = st.autopilot
    ap.command(0, st.t, "velocity", velocity=[2.0, 0.0, 0.0])  # parked: ignored, no event
    st.run(250)
    assert ap.mode[0] == ON_GROUND and np.abs(st.state[0, 0:2]).max() < 0.05
    assert not [e for e in ap.events if e.kind == "command_rejected"]  # a setpoint stream is not an event stream
    while ap.mode[0] != HOLD:
        st.step()
    st.run(250)
    p0 = st.state[0, 0:3].copy()
    for _ in range(100):  # 4 s at 25 Hz, as a ground station streams setpoints
        ap.command(0, st.t, "velocity", velocity=[2.0, 0.0, 0.0])
        st.run(10)
    d = st.state[0, 0:3] - p0
    assert 6.0 < d[0] < 8.0 and abs(d[1]) < 0.3 and abs(d[2]) < 0.3, d
    assert abs(st.state[0, 6] - 2.0) < 0.2
    ap.failsafe[0] = True  # a failsafe takes the vehicle from whoever streams setpoints
    assert not st.steer([0], [[0.0, 2.0, 0.0]]).any()
