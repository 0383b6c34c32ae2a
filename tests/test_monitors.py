"""Monitors beyond GNSS innovations (issue #17): the barometer and the rangefinder against the GNSS-held
height catch a vertical drag-off that the GNSS detectors let through; PX4's EKF2_NOAID_TOUT makes a
jammed drone's position invalid 5 s after its last aiding fusion; a spoofer's own tracker (the default
"measured" one) gives a consistent drag-off away. All with the default (calibrated) profile and the
default sensors, over several seeds."""

import msgspec
import pytest

from zuav.runtime.batch import run_batch
from zuav.scenario import scenario_from_dict

HOVER = {"name": "mon", "duration_s": 60.0,
         "vehicles": [{"id": 1, "start": [0.0, 0.0, 0.0], "takeoff_time_s": 2.0, "takeoff_alt_m": 15.0,
                       "mission_end": "hold"}]}


def scenario(seed: int, attacker: dict):
    d = msgspec.json.decode(msgspec.json.encode(HOVER))
    d["seed"] = seed
    d["attackers"] = [attacker]
    return scenario_from_dict(d, f"monitor seed {seed}")


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5])
def test_a_vertical_drag_off_is_caught_by_the_barometer_before_the_ground(seed):
    # the counterfeit says the drone is up to 12 m higher than it is, consistently in velocity, from a
    # spoofer right below the hover (its power hardly changes as the drone sinks: the C/N0 monitor has
    # nothing to see); the drone, holding 15 m on its estimate, sinks
    spoof = {"id": "lift", "kind": "gnss-spoof", "pos": [0.0, 0.0, 0.0], "eirp_dbm": -64.0, "strategy": "ramp",
             "offset_enu": [0.0, 0.0, 12.0], "accel_m_s2": 0.05, "speed_m_s": 0.5, "multi": "per-victim",
             "consistent_velocity": True, "tracker": "perfect", "activation": {"windows": [[25.0, 1e6]]}}
    v = run_batch(scenario(seed, spoof), None, quiet=True, record=False)["vehicles"][0]
    alarms = {a["detector"]: a["t_s"] for a in v["alarms"]}
    assert v["attacks"] and v["max_deviation_m"] > 5.0  # the drag-off worked: the drone sank
    # the barometer sees it within 12 s (the offset then ~3.6 m); the GNSS-innovation monitors, which the
    # consistent counterfeit leaves nominal, do not (the C/N0 monitor may: the counterfeit is stronger)
    assert "baro_gnss" in alarms and 25.0 < alarms["baro_gnss"] < 37.0, v["alarms"]
    assert not {"cusum", "nis_window", "gnss_imu", "ekf_gate"} & set(alarms), v["alarms"]
    assert not v["crashed"]


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_jammed_drone_loses_its_position_five_seconds_after_its_last_gnss_fusion(seed):
    jam = {"id": "jam", "kind": "jammer", "pos": [20.0, 0.0, 2.0], "eirp_dbm": 10.0,
           "activation": {"windows": [[25.0, 1e6]]}}
    v = run_batch(scenario(seed, jam), None, quiet=True, record=False)["vehicles"][0]
    failsafe = [f for f in v["failsafe"] if f["kind"] == "failsafe"]
    assert failsafe, v["failsafe"]
    # the fix goes at the jammer's onset (25 s; the last fusion at most one 10 Hz epoch before it): the
    # position is invalid EKF2_NOAID_TOUT = 5 s later, not when the estimate's eph has grown past 5 m
    assert 29.9 <= failsafe[0]["t_s"] <= 30.3, failsafe
    assert "NOAID" in failsafe[0]["detail"]


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5])
def test_a_vertical_drag_off_in_the_rangefinders_reach_is_caught_by_it(seed):
    # hovering at 10 m: inside the TFmini's 12 m and above EKF2_RNG_A_HMAX (5 m), where the filter does
    # not fuse the rangefinder; the counterfeit says the drone is up to 4 m higher, and it sinks toward 6 m
    d = msgspec.json.decode(msgspec.json.encode(HOVER))
    d["vehicles"][0]["takeoff_alt_m"] = 10.0
    d["seed"] = seed
    d["attackers"] = [{"id": "lift", "kind": "gnss-spoof", "pos": [0.0, 0.0, 0.0], "eirp_dbm": -64.0,
                       "strategy": "ramp", "offset_enu": [0.0, 0.0, 4.0], "accel_m_s2": 0.05, "speed_m_s": 0.5,
                       "multi": "per-victim", "consistent_velocity": True, "tracker": "perfect",
                       "activation": {"windows": [[25.0, 1e6]]}}]
    v = run_batch(scenario_from_dict(d, f"range seed {seed}"), None, quiet=True, record=False)["vehicles"][0]
    alarms = {a["detector"]: a["t_s"] for a in v["alarms"]}
    assert v["max_deviation_m"] > 2.0
    assert "range_gnss" in alarms and 25.0 < alarms["range_gnss"] < 40.0, v["alarms"]
    assert "range_gnss" in v["detector_stats"] and v["detector_stats"]["range_gnss"]["max_before_attack"] is not None


DRAG = {"id": "drag", "kind": "gnss-spoof", "pos": [-40.0, 0.0, 2.0], "eirp_dbm": -57.0, "strategy": "ramp",
        "offset_enu": [40.0, 0.0, 0.0], "accel_m_s2": 0.1, "speed_m_s": 0.5, "multi": "per-victim",
        "consistent_velocity": True, "activation": {"windows": [[25.0, 1e6]]}}


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5])
def test_the_default_tracker_gives_a_consistent_drag_off_away_and_the_perfect_one_does_not(seed):
    """Tanil et al. (IEEE TAES 2018): an INS monitor catches a spoofer unless its tracking of the victim
    is near perfect and without delay. The default tracker ("measured": 1 m, 0.1 s) is caught by the
    windowed NIS within 2.5 s of the onset; tracker = "perfect" at 0.1 m/s^2 is not, in the same flight.
    (Seeds 1-40 on 2026-12-25: the NIS alarm 0.5-2.1 s after the onset, median 0.85 s, with the trackers'
    counter-based noise; 0.6-1.7 s with the per-target generators it replaced, the two not different by a
    Mann-Whitney test, p = 0.76.)"""
    measured = run_batch(scenario(seed, DRAG), None, quiet=True, record=False)["vehicles"][0]
    alarms = {a["detector"]: a["t_s"] for a in measured["alarms"]}
    assert "nis_window" in alarms and 25.0 <= alarms["nis_window"] < 27.5, measured["alarms"]
    perfect = run_batch(scenario(seed, dict(DRAG, tracker="perfect")), None, quiet=True, record=False)["vehicles"][0]
    assert "nis_window" not in {a["detector"] for a in perfect["alarms"]}, perfect["alarms"]
