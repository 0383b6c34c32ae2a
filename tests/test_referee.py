"""The referee (issue #18): collisions with other vehicles and obstacles, ground impact, near misses,
separation and geofence breaches, judged on the truth, the same in both runtimes; a crashed vehicle
stays down."""

import json
import math
from pathlib import Path

import msgspec
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from zuav.models.referee import AIRFRAME_RADIUS_M, CYLINDER, BOX, SPHERE, _distance, approach
from zuav.runtime.batch import run_batch
from zuav.scenario import ScenarioError, parse_scenario, scenario_from_dict

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = str(ROOT / "scenarios" / "collisions.toml")  # drones 1 and 2 meet head-on, 3 flies into a mast, 4 passes at 5 m


def _crossing_dict() -> dict:
    import tomllib

    with open(SCENARIO, "rb") as f:
        return tomllib.load(f)


CROSSING = _crossing_dict()


def crossing(**changes):
    d = msgspec.json.decode(msgspec.json.encode(CROSSING))
    d.update(changes)
    return scenario_from_dict(d, "crossing")


def by_id(summary):
    return {v["id"]: v for v in summary["vehicles"]}


NOPOLY = (np.zeros((1, 2)), 0)  # no prism footprint


def test_distance_to_each_shape():
    # cylinder r = 1 from 0 to 10 m at the origin
    cyl = (CYLINDER, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 10.0)
    assert _distance(3.0, 0.0, 5.0, *cyl, *NOPOLY) == pytest.approx(2.0)
    assert _distance(0.5, 0.0, 5.0, *cyl, *NOPOLY) == pytest.approx(-0.5)
    assert _distance(0.0, 0.0, 13.0, *cyl, *NOPOLY) == pytest.approx(3.0)  # above its top
    assert _distance(4.0, 0.0, 14.0, *cyl, *NOPOLY) == pytest.approx(5.0)  # off its top edge: 3-4-5
    # a 4 x 2 box rotated 90 degrees: its long side along y
    c, s = math.cos(math.pi / 2), math.sin(math.pi / 2)
    box = (BOX, 0.0, 0.0, 0.0, 4.0, 2.0, c, s, 0.0, 10.0)
    assert _distance(0.0, 3.0, 5.0, *box, *NOPOLY) == pytest.approx(1.0)
    assert _distance(3.0, 0.0, 5.0, *box, *NOPOLY) == pytest.approx(2.0)
    assert _distance(0.0, 0.0, 5.0, *box, *NOPOLY) == pytest.approx(-1.0)
    sph = (SPHERE, 0.0, 0.0, 5.0, 2.0, 0.0, 1.0, 0.0, 0.0, 0.0)
    assert _distance(0.0, 3.0, 5.0, *sph, *NOPOLY) == pytest.approx(1.0)


vec = st.tuples(*[st.floats(-50, 50, allow_nan=False)] * 3)


@settings(max_examples=300, deadline=None)
@given(vec, vec, vec, vec)
def test_the_closest_approach_is_the_minimum_along_the_step_and_the_same_from_either_vehicle(a0, a1, b0, b1):
    a0, a1, b0, b1 = map(np.array, (a0, a1, b0, b1))
    dmin, s, first = approach(a0, a1, b0, b1, 2.0)
    u = np.linspace(0.0, 1.0, 2001)[:, None]
    sampled = np.linalg.norm((b0 + u * (b1 - b0)) - (a0 + u * (a1 - a0)), axis=1)
    assert dmin <= sampled.min() + 1e-9 and dmin >= sampled.min() - 0.1
    assert (first >= 0.0) == (dmin < 2.0)
    if first >= 0.0:
        assert sampled[int(first * 2000)] <= 2.0 + 0.1
    assert approach(b0, b1, a0, a1, 2.0) == (dmin, s, first)  # exactly: both processes judge alike


def test_vehicles_that_meet_both_crash_one_hits_the_mast_and_a_near_miss_is_recorded():
    s = by_id(run_batch(crossing(), None, quiet=True, record=False))
    one, two, three, four = s[1], s[2], s[3], s[4]
    assert one["crash"]["cause"] == "collision" and one["crash"]["with"] == "uav/2"
    assert two["crash"]["with"] == "uav/1" and two["crash"]["t_s"] == one["crash"]["t_s"]
    # they meet near x = 30 flying at ~5 m/s each: ~10 m/s of closing speed
    assert 5.0 < one["collisions"][0]["speed_m_s"] < 15.0
    assert one["min_separation_m"] < 2 * AIRFRAME_RADIUS_M
    assert three["crash"] == {"cause": "collision", "with": "obstacle/mast", "t_s": three["collisions"][0]["t_s"],
                              "speed_m_s": three["collisions"][0]["speed_m_s"]}
    assert not four["crashed"] and four["collisions"] == []
    passes = {m["with"]: m["distance_m"] for m in four["near_misses"]}
    assert set(passes) == {"uav/1", "uav/2"}, four["near_misses"]
    assert all(4.0 < d < 6.0 for d in passes.values())  # 5 m apart in y (4.7 to uav/2)
    assert four["min_separation_m"] == pytest.approx(min(passes.values()))
    for v in (one, two, three):
        assert v["crashed"] and not v["landed"] and not v["mission_complete"]


def test_a_crashed_vehicle_stays_down(tmp_path):
    run_batch(crossing(), tmp_path, quiet=True)
    ts = np.load(tmp_path / "timeseries.npz")
    ids = list(ts["vehicle_ids"])
    events = [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    crash_t = min(e["t"] for e in events if e["kind"] == "crashed" and e["vehicle"] == 3)
    j = ids.index(3)
    after = ts["t"] > crash_t + 3.0
    assert np.all(ts["truth_pos"][after, j, 2] < 0.05)  # on the ground from ~3 s after the hit
    assert np.all(ts["rotor_thrust"][ts["t"] > crash_t + 0.5, j] < 1e-3)  # motors off (they spin down)


def test_with_the_mast_and_the_others_gone_no_one_crashes():
    s = by_id(run_batch(crossing(obstacles=[], vehicles=CROSSING["vehicles"][2:3]), None, quiet=True, record=False))
    assert not s[3]["crashed"] and s[3]["collisions"] == [] and s[3]["min_separation_m"] is None
    assert s[3]["mission_complete"]


def test_a_moving_sphere_hits_a_hovering_drone_when_it_gets_there():
    d = {"name": "ball", "duration_s": 45.0, "seed": 2,
         "vehicles": [{"id": 1, "start": [0.0, 0.0, 0.0], "takeoff_time_s": 1.0, "takeoff_alt_m": 10.0,
                       "mission_end": "hold"}],
         # a 1 m ball rolling through the air at 2 m/s along x at 10 m: its surface reaches the drone's
         # body (0.4 m) when its centre is 1.4 m away, at t = 20 + (40 - 1.4) / 2 = 39.3 s
         "obstacles": [{"shape": "sphere", "id": "ball", "center": [-20.0, 0.0, 10.0], "radius_m": 1.0,
                        "path": [[0.0, -40.0, 0.0, 10.0], [20.0, -40.0, 0.0, 10.0], [40.0, 0.0, 0.0, 10.0]]}]}
    v = run_batch(scenario_from_dict(d, "ball"), None, quiet=True, record=False)["vehicles"][0]
    assert v["crash"]["with"] == "obstacle/ball"
    assert v["crash"]["t_s"] == pytest.approx(39.3, abs=0.4)


@pytest.mark.parametrize("seed", [7, 1, 2])
def test_a_vertical_drag_off_that_flies_the_drone_into_the_ground_is_a_ground_impact(seed):
    """Issue #18: the covert drag-off with its offset up and consistent velocity: the drone, holding 15 m
    on its estimate, sinks to the ground. It used to end as neither crashed nor landed."""
    from zuav.scenario import load_scenario

    scn = load_scenario(ROOT / "scenarios" / "gnss-spoof-covert.toml")
    scn.seed = seed
    a = scn.attackers[0]
    a.offset_enu, a.consistent_velocity, a.speed_m_s, a.accel_m_s2 = [0.0, 0.0, 30.0], True, 1.0, 0.1
    a.pos = [0.0, 0.0, 0.0]
    a.eirp_dbm = -64.0
    v = run_batch(scn, None, quiet=True, record=False)["vehicles"][0]
    assert v["crashed"] and v["crash"]["cause"] == "ground_impact" and v["crash"]["with"] == "ground", v["crash"]
    assert 30.0 < v["crash"]["t_s"] < 90.0 and not v["landed"]


def test_a_climb_past_the_fence_is_a_geofence_breach():
    d = {"name": "fence", "duration_s": 60.0, "seed": 3, "geofence": {"max_altitude_m": 20.0},
         "vehicles": [{"id": 1, "start": [0.0, 0.0, 0.0], "takeoff_time_s": 1.0, "takeoff_alt_m": 15.0,
                       "mission_end": "hold"}],
         # the counterfeit says the drone is 12 m lower than it is: it climbs to ~27 m
         "attackers": [{"id": "sink", "kind": "gnss-spoof", "pos": [0.0, 0.0, 0.0], "eirp_dbm": -64.0,
                        "strategy": "ramp", "offset_enu": [0.0, 0.0, -12.0], "accel_m_s2": 0.1, "speed_m_s": 1.0,
                        "multi": "per-victim", "tracker": "perfect", "activation": {"windows": [[20.0, 1e6]]}}]}
    v = run_batch(scenario_from_dict(d, "fence"), None, quiet=True, record=False)["vehicles"][0]
    assert len(v["geofence_breaches"]) == 1, v["geofence_breaches"]
    assert v["geofence_breaches"][0]["t_s"] > 20.0 and "above its start" in v["geofence_breaches"][0]["detail"]
    assert not v["crashed"]


GOOD = 'name = "t"\nduration_s = 10.0\n[[vehicles]]\nid = 1\nstart = [0.0, 0.0, 0.0]\n'


@pytest.mark.parametrize("obstacle,field,words", [
    ('shape = "box"\ncenter = [0.0, 0.0]\nheight_m = 5.0\n', "obstacles[0].size_m", "a box needs"),
    ('shape = "sphere"\ncenter = [0.0, 0.0]\nradius_m = 1.0\n', "obstacles[0].center", "[x, y, z]"),
    ('center = [0.0, 0.0]\nradius_m = 1.0\n', "obstacles[0].height_m", "its top"),
    ('center = [0.0, 0.0]\nradius_m = 1.0\nheight_m = 5.0\nbase_m = 6.0\n', "obstacles[0].base_m", "below"),
    ('center = [0.0, 0.0]\nradius_m = 1.0\nheight_m = 5.0\npath = [[1.0, 0.0, 0.0], [0.5, 1.0, 1.0]]\n',
     "obstacles[0].path[1]", "times must increase"),
    ('center = [0.0, 0.0]\nradius_m = 1.0\nheight_m = 5.0\nid = "a b"\n', "obstacles[0].id", "letters"),
])
def test_a_bad_obstacle_is_refused_by_its_field(obstacle, field, words):
    with pytest.raises(ScenarioError) as err:
        parse_scenario(GOOD + "[[obstacles]]\n" + obstacle, "bad.toml")
    assert str(err.value).startswith(f"bad.toml: {field}: ") and words in str(err.value), str(err.value)


def test_the_distributed_referee_judges_as_the_batch_one(tmp_path):
    """Each UAV process judges itself against where the others are, handed on by the clock with each
    step request (StepRequest.positions): the same crashes, collisions, near misses and separations as
    the batch runtime, to the last digit."""
    from conftest import zuav_run

    from zuav.scenario import load_scenario

    batch = by_id(run_batch(load_scenario(SCENARIO), None, quiet=True, record=False))
    proc = zuav_run(SCENARIO, "--out", str(tmp_path / "d"), "--no-progress", timeout=400)
    assert proc.returncode in (0, 1), proc.stdout + proc.stderr  # 1: missions cut short by the crashes
    dist = by_id(json.loads((tmp_path / "d" / "summary.json").read_text()))
    for vid, b in batch.items():
        for key in ("crashed", "crash", "collisions", "near_misses", "min_separation_m", "geofence_breaches",
                    "landed", "path_length_m"):
            assert dist[vid][key] == b[key], (vid, key, dist[vid][key], b[key])
    assert sum(v["crashed"] for v in dist.values()) == 3
