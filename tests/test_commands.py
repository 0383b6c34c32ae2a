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
