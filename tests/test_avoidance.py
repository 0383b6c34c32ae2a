"""Seeing and avoiding (issue #18): the scene's ray casts, the lidar, the rangefinder over a roof, GeoJSON
buildings, and avoidance on scenarios/obstacles.toml in both runtimes."""

from __future__ import annotations

import json
import math
from pathlib import Path

import msgspec
import numpy as np
import pytest

from zuav.models.scene import Obstacles, cast, scene_distance
from zuav.runtime.batch import run_batch
from zuav.runtime.stack import VehicleStack
from zuav.scenario import Obstacle, ScenarioError, load_scenario, parse_scenario, scenario_from_dict

ROOT = Path(__file__).resolve().parents[1]
OBSTACLES = ROOT / "scenarios" / "obstacles.toml"


def _ray(obs: Obstacles, origin, direction, t=0.0, tmax=100.0):
    out = np.empty((1, 1))
    d = np.asarray(direction, float)
    cast(np.array([origin], float), (d / np.linalg.norm(d)).reshape(1, 1, 3), obs.kinds, obs.at(t), obs.poly,
         obs.nverts, np.zeros((0, 4)), np.array([-1]), np.zeros(0, dtype=np.int64), np.zeros(1, dtype=np.int64),
         tmax, True, out, obs.terrain.grid, obs.terrain.hdr)
    return float(out[0, 0])


def test_rays_meet_each_shape_where_its_surface_is():
    obs = Obstacles([
        Obstacle(center=[10.0, 0.0], radius_m=1.0, height_m=20.0),  # a mast 9 m ahead of its surface
        Obstacle(center=[0.0, 10.0], shape="box", size_m=[4.0, 2.0], height_m=5.0),  # its near face at y = 9
        Obstacle(center=[-10.0, 0.0, 5.0], shape="sphere", radius_m=2.0),
        Obstacle(center=[0.0, -10.0], shape="prism", footprint=[[-3.0, -1.0], [3.0, -1.0], [0.0, 2.0]], height_m=8.0),
    ])
    assert _ray(obs, [0, 0, 5], [1, 0, 0]) == pytest.approx(9.0)
    assert _ray(obs, [0, 0, 5], [0, 1, 0]) == pytest.approx(9.0)
    assert _ray(obs, [0, 0, 6], [0, 1, 0]) == math.inf  # over the box's 5 m top, and nothing beyond
    assert _ray(obs, [0, 0, 5], [-1, 0, 0]) == pytest.approx(8.0)
    assert _ray(obs, [0, 0, 5], [0, -1, 0]) == pytest.approx(8.0)  # the prism's apex at y = -8
    assert _ray(obs, [0, 0, 5], [0, 0, -1]) == pytest.approx(5.0)  # the ground
    assert _ray(obs, [0, 10, 9], [0, 0, -1]) == pytest.approx(4.0)  # the box's roof
    assert _ray(obs, [0, 0, 5], [1, 1, 0]) == math.inf
    # and the distances the referee uses agree
    geo = obs.at(0.0)
    d, which = scene_distance(0.0, -5.0, 4.0, obs.kinds, geo, obs.poly, obs.nverts)
    assert which == 3 and d == pytest.approx(3.0)


def test_a_rangefinder_over_a_roof_reads_the_roof_and_beside_it_the_ground():
    d = {"name": "roof", "duration_s": 1.0, "seed": 1, "sensors": {"ideal": True},
         "vehicles": [{"id": 1, "start": [0.0, 0.0, 12.0]}, {"id": 2, "start": [20.0, 0.0, 12.0]}],
         "obstacles": [{"shape": "box", "center": [0.0, 0.0], "size_m": [6.0, 6.0], "height_m": 7.0}]}
    st = VehicleStack(scenario_from_dict(d, "roof"))
    r = st.sensors["range"].measure(st.truth(), st.effects)
    assert r.distance_m[0] == pytest.approx(5.0, abs=1e-6) and r.valid[0]
    assert r.distance_m[1] == pytest.approx(12.0, abs=1e-2)


def test_the_lidar_sees_a_mast_and_another_drone_in_the_right_bins():
    d = {"name": "scan", "duration_s": 1.0, "seed": 1, "sensors": {"ideal": True},
         "vehicles": [{"id": 1, "start": [0.0, 0.0, 10.0], "lidar": True}, {"id": 2, "start": [0.0, 8.0, 10.0]}],
         "obstacles": [{"center": [12.0, 0.0], "radius_m": 1.0, "height_m": 30.0}]}
    st = VehicleStack(scenario_from_dict(d, "scan"))
    st.exchange()  # the lidar learns where the other drone is
    scan = st.sensors["lidar"].measure(st.truth(), st.effects)
    angles = np.degrees(st.lidar.params.bin_angles())
    nose = int(np.argmin(np.abs(angles - 2.5)))  # bins 0..5 deg and -5..0 both hold the mast's centre line
    assert scan.ranges_m[0, nose] == pytest.approx(11.0, abs=0.05)
    left = int(np.argmin(np.abs(angles - 87.5)))
    assert scan.ranges_m[0, left] == pytest.approx(7.6, abs=0.1)  # the drone at 8 m, its 0.4 m body
    assert np.isinf(scan.ranges_m[0, int(np.argmin(np.abs(angles + 92.5)))])  # nothing to the right
    assert not scan.present[1] and np.isinf(scan.ranges_m[1]).all()  # drone 2 has no lidar
    pts = st.lidar_points(0)
    assert pts is None  # no scan has been through the stack yet
    st.run(30)
    pts = st.lidar_points(0)
    assert np.min(np.hypot(pts[:, 0] - 12.0, pts[:, 1])) < 1.6


GEOJSON = {"type": "FeatureCollection", "features": [
    {"type": "Feature", "properties": {"height": 25.0, "id": "tower"},
     "geometry": {"type": "Polygon", "coordinates": [[[8.5457, 47.3978], [8.5459, 47.3978], [8.5459, 47.3980],
                                                      [8.5457, 47.3980], [8.5457, 47.3978]]]}}]}


def _with_buildings(tmp_path, features) -> Path:
    (tmp_path / "city.geojson").write_text(json.dumps({"type": "FeatureCollection", "features": features}))
    scn = tmp_path / "city.toml"
    scn.write_text('name = "city"\nduration_s = 5.0\n[[vehicles]]\nid = 1\nstart = [0.0, 0.0, 0.0]\n'
                   '[[buildings]]\ngeojson = "city.geojson"\n')
    return scn


def test_buildings_from_geojson_become_prisms_where_their_coordinates_are(tmp_path):
    scn = load_scenario(_with_buildings(tmp_path, GEOJSON["features"]))
    (b,) = [o for o in scn.obstacles if o.shape == "prism"]
    assert b.id == "tower" and b.height_m == 25.0 and len(b.footprint) == 4
    fp = np.array(b.footprint)
    # 0.0002 deg of longitude at 47.4 deg N is 15.1 m, of latitude 22.2 m; the origin is 8.545594, 47.397742
    assert fp[:, 0].max() - fp[:, 0].min() == pytest.approx(15.07, abs=0.1)
    assert fp[:, 1].max() - fp[:, 1].min() == pytest.approx(22.24, abs=0.1)
    assert fp[:, 0].min() == pytest.approx((8.5457 - 8.545594) * 75_300, abs=0.3)
    st = VehicleStack(scn)
    centre = fp.mean(axis=0)
    assert st.scene.distance(0.0, [*centre, 10.0]) < 0  # inside it


@pytest.mark.parametrize("geometry,words", [
    ({"type": "Point", "coordinates": [8.5457, 47.3978]}, "a Point"),
    ({"type": "Polygon", "coordinates": [[[8.5457, 47.3978], [8.5459, 47.3980], [8.5459, 47.3978],
                                          [8.5457, 47.3980], [8.5457, 47.3978]]]}, "Self-intersection"),
])
def test_a_bad_building_is_refused_with_its_feature(tmp_path, geometry, words):
    with pytest.raises(ScenarioError) as err:
        load_scenario(_with_buildings(tmp_path, [{"type": "Feature", "properties": {}, "geometry": geometry}]))
    assert "buildings[0].geojson: city.geojson features[0]" in str(err.value) and words in str(err.value), str(err.value)


@pytest.mark.parametrize("fields,where,words", [
    ("check_shared = true\n", "vehicles[0].check_shared", "net = true"),
    ("rid_separation = true\n", "vehicles[0].rid_separation", "avoidance = true"),
    ("avoidance = true\nrid_checks = true\n", "vehicles[0].rid_checks", "rid_separation = true"),
    ("flock = true\n", "vehicles[0].flock", "give it a mission"),
])
def test_a_switch_without_what_it_needs_is_refused_by_its_field(fields, where, words):
    with pytest.raises(ScenarioError) as err:
        parse_scenario('name = "x"\nduration_s = 5.0\n[[vehicles]]\nid = 1\nstart = [0.0, 0.0, 0.0]\n' + fields, "x.toml")
    assert str(err.value).startswith(f"x.toml: {where}: ") and words in str(err.value), str(err.value)


def _fly(scn, avoid: bool):
    scn = msgspec.structs.replace(scn, vehicles=[msgspec.structs.replace(v, avoidance=avoid) for v in scn.vehicles])
    return run_batch(scn, None, quiet=True, record=False)["vehicles"]


@pytest.mark.parametrize("seed", [7, 3, 11, 16])
def test_four_drones_cross_the_field_with_no_collision_and_without_avoidance_they_crash(seed):
    """The issue's acceptance: obstacles.toml's four drones reach their goals without touching anything
    (masts, a building, a warehouse footprint, a balloon, a swinging boom and a patrolling sphere that only
    the lidar sees); the same field flown with avoidance off ends in collisions the referee records."""
    scn = load_scenario(OBSTACLES)
    scn.seed = seed
    on = _fly(scn, True)
    assert all(not v["crashed"] and not v["collisions"] for v in on), [v["crash"] for v in on]
    assert all(v["mission_complete"] for v in on)
    assert min(v["min_separation_m"] for v in on) > 2.0  # they kept apart as well (separation_m 4 m, estimates)
    off = _fly(scn, False)
    hit = [v["crash"]["with"] for v in off if v["crashed"]]
    assert len(hit) >= 3 and all(w.startswith("obstacle/") for w in hit), hit


def test_avoidance_plans_on_what_the_vehicle_believes():
    """With the GNSS position offset by a spoofer, the map's mast is where the vehicle does not think it
    is: avoidance keeps the *estimate* clear, so the true path hits the mast (DESIGN.md §5)."""
    d = {"name": "blind", "duration_s": 40.0, "seed": 2,
         "vehicles": [{"id": 1, "start": [0.0, 0.0, 0.0], "takeoff_time_s": 1.0, "mission": [[0.0, 0.0, 10.0],
                      [60.0, 0.0, 10.0]], "mission_end": "hold", "avoidance": True}],
         "obstacles": [{"id": "mast", "center": [30.0, 0.0], "radius_m": 1.0, "height_m": 30.0}]}
    clean = run_batch(scenario_from_dict(d, "blind"), None, quiet=True, record=False)["vehicles"][0]
    assert not clean["crashed"] and clean["mission_complete"]
    d["attackers"] = [{"id": "shift", "kind": "gnss-spoof", "pos": [0.0, 0.0, 0.0], "eirp_dbm": -64.0,
                       "strategy": "ramp", "offset_enu": [0.0, 4.0, 0.0], "accel_m_s2": 0.5, "speed_m_s": 2.0,
                       "multi": "per-victim", "tracker": "perfect", "activation": {"windows": [[8.0, 1e6]]}}]
    spoofed = run_batch(scenario_from_dict(d, "blind"), None, quiet=True, record=False)["vehicles"][0]
    assert spoofed["crashed"] and spoofed["crash"]["with"] == "obstacle/mast", spoofed["crash"]


def test_distributed_avoidance_flies_as_the_batch_one(tmp_path):
    """Every UAV process plans on its own lidar (the others' bodies from the truth it hears) and the
    broadcasts it hears: the same flights as the batch runtime, every summary field to the last digit."""
    from conftest import zuav_run

    scn = load_scenario(OBSTACLES)
    batch = {v["id"]: v for v in run_batch(scn, None, quiet=True, record=False)["vehicles"]}
    proc = zuav_run(str(OBSTACLES), "--out", str(tmp_path / "d"), "--no-progress", timeout=400)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    dist = {v["id"]: v for v in json.loads((tmp_path / "d" / "summary.json").read_text())["vehicles"]}
    for vid, b in batch.items():
        for key, value in b.items():
            assert dist[vid][key] == value, (vid, key, dist[vid][key], value)


def test_a_campaign_over_buildings_reads_them_once(tmp_path):
    from zuav.campaign import load_campaign

    scn = _with_buildings(tmp_path, GEOJSON["features"])
    assert scn.exists()
    (tmp_path / "c.toml").write_text('name = "c"\nscenario = "city.toml"\nseeds = [1, 2]\n')
    camp = load_campaign(tmp_path / "c.toml")
    assert len(camp.variants) == 2
    for v in camp.variants:  # the footprint once, not read again from a path relative to the campaign
        assert [o.id for o in v.scenario.obstacles] == ["tower"]


def test_the_planner_beats_the_seeds_deflector_on_the_same_field():
    """The seed's deflector (a push of at most 1/r metre off the first colliding pose, seed-repo-review.md
    §5) as the baseline: on obstacles.toml it hits nothing but stalls in front of the masts and the
    warehouse (pushed back and forth, no goal past them), where the planner's candidates get every drone
    through."""
    reached = {}
    for method in ("planner", "seed-deflector"):
        n = 0
        for seed in (7, 3):
            scn = load_scenario(OBSTACLES)
            scn.seed = seed
            scn = msgspec.structs.replace(scn, avoidance=msgspec.structs.replace(scn.avoidance, method=method))
            n += sum(v["mission_complete"] for v in run_batch(scn, None, quiet=True, record=False)["vehicles"])
        reached[method] = n
    assert reached["planner"] == 8 and reached["seed-deflector"] <= 3, reached
