"""Terrain (zuav.models.scene.Terrain): one ground under the feet, the rays, the referee, the autopilot and
avoidance, in both runtimes."""

import json
import math
from pathlib import Path

import msgspec
import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from zuav.models.dynamics import QuadrotorParams, step_dynamics
from zuav.models.scene import Terrain, ray_terrain, terrain_at
from zuav.runtime.batch import run_batch
from zuav.scenario import ScenarioError, TerrainSpec, load_scenario, parse_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "terrain.toml"


def plane(a: float, b: float, c: float, n: int = 9, s: float = 10.0, x0: float = -40.0, y0: float = -40.0) -> Terrain:
    """A tilted plane h = a x + b y + c as a grid: bilinear interpolation holds it exactly."""
    xs = x0 + s * np.arange(n)
    ys = y0 + s * np.arange(n)
    grid = a * xs[None, :] + b * ys[:, None] + c
    return Terrain(TerrainSpec(heights_m=grid.tolist(), spacing_m=s, origin_enu=[x0, y0]))


def by_id(summary):
    return {v["id"]: v for v in summary["vehicles"]}


# -- the surface -------------------------------------------------------------------------------------


def test_heights_are_the_posts_bilinear_between_them_and_held_beyond_the_edge():
    grid = [[0.0, 10.0, 0.0], [4.0, 2.0, 8.0]]
    t = Terrain(TerrainSpec(heights_m=grid, spacing_m=5.0, origin_enu=[100.0, 200.0]))
    for j, row in enumerate(grid):
        for i, h in enumerate(row):
            assert t.height(100.0 + 5.0 * i, 200.0 + 5.0 * j) == pytest.approx(h, abs=1e-12)
    # the cell's centre is the mean of its four posts; half-way along an edge, the mean of two
    assert t.height(102.5, 202.5) == pytest.approx((0.0 + 10.0 + 4.0 + 2.0) / 4)
    assert t.height(107.5, 200.0) == pytest.approx(5.0)
    # beyond the grid: the edge's height, flat across it
    assert t.height(50.0, 200.0) == pytest.approx(0.0)
    assert t.height(100.0, 1000.0) == pytest.approx(4.0)
    h, gx, gy = terrain_at(t.grid, t.hdr, 90.0, 202.5)
    assert (h, gx, gy) == (pytest.approx(2.0), 0.0, pytest.approx(4.0 / 5.0))


@settings(max_examples=200, deadline=None)
@given(x=st.floats(-60, 60), y=st.floats(-60, 60))
def test_the_slope_is_the_heights_derivative_and_no_height_leaves_the_posts_range(x, y):
    rng = np.random.default_rng(5)
    grid = rng.uniform(-20.0, 30.0, (7, 6))
    t = Terrain(TerrainSpec(heights_m=grid.tolist(), spacing_m=8.0, origin_enu=[-20.0, -24.0]))
    h, gx, gy = terrain_at(t.grid, t.hdr, x, y)
    assert grid.min() - 1e-9 <= h <= grid.max() + 1e-9
    e = 1e-6  # away from cell borders the finite difference matches the analytic slope
    u, w = (x + 20.0) / 8.0, (y + 24.0) / 8.0
    if all(abs(q - round(q)) > 1e-3 for q in (u, w)) and 0 < u < 5 and 0 < w < 6:
        assert gx == pytest.approx((t.height(x + e, y) - t.height(x - e, y)) / (2 * e), abs=1e-4)
        assert gy == pytest.approx((t.height(x, y + e) - t.height(x, y - e)) / (2 * e), abs=1e-4)


@settings(max_examples=300, deadline=None)
@given(ox=st.floats(-30, 30), oy=st.floats(-30, 30), up=st.floats(0.5, 40.0),
       az=st.floats(0, 2 * math.pi), el=st.floats(-1.5, 0.3))
@example(ox=0.0, oy=0.0, up=4.5, az=4.4375, el=0.0)  # a 2.7-m dip under the slope by the held edge, once stepped over
def test_a_ray_meets_a_tilted_plane_where_the_plane_is(ox, oy, up, az, el):
    a, b, c = 0.3, -0.2, 5.0
    t = plane(a, b, c)
    oz = a * ox + b * oy + c + up
    u = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    hit = ray_terrain(t.grid, t.hdr, ox, oy, oz, u[0], u[1], u[2], 60.0)
    # the plane, analytically: oz + s uz = a (ox + s ux) + b (oy + s uy) + c
    den = u[2] - a * u[0] - b * u[1]
    s = (a * ox + b * oy + c - oz) / den if den < 0 else math.inf
    end = np.array([ox, oy, oz]) + min(s, 60.0) * u
    inside = abs(end[0]) <= 40.0 and abs(end[1]) <= 40.0  # beyond the grid the edge is held, not the plane
    if s <= 60.0 and inside:
        assert hit == pytest.approx(s, abs=1e-6)
    elif s > 60.0 and inside:
        assert hit == math.inf


def test_a_zero_terrain_flies_as_the_flat_ground(tmp_path):
    """The terrain's general path (normals, rays marched and bisected) against the plane z = 0: where the
    two flights first differ they differ by rounding (a ray's hit against the plane's formula, in its last
    digits), and the closed loop carries that on to centimetres, not to another outcome."""
    text = (SCENARIO.parent / "demo.toml").read_text()
    zero = "[terrain]\nheights_m = [[0.0, 0.0], [0.0, 0.0]]\nspacing_m = 50.0\norigin_enu = [-1000.0, -1000.0]\n"
    res, ts = {}, {}
    for name, t in (("flat", text), ("zero", text.replace("[[vehicles]]", zero + "[[vehicles]]", 1))):
        res[name] = by_id(run_batch(parse_scenario(t, "demo"), str(tmp_path / name), quiet=True, record=True,
                                    progress=False))
        ts[name] = np.load(tmp_path / name / "timeseries.npz")["truth_pos"]
    diff = np.abs(ts["flat"] - ts["zero"]).max(axis=(1, 2))
    first = np.flatnonzero(diff > 0.0)
    assert first.size == 0 or diff[first[0]] < 1e-9
    for vid, v in res["flat"].items():
        w = res["zero"][vid]
        for key in ("landed", "mission_complete", "waypoints_reached", "crashed"):
            assert w[key] == v[key], (vid, key)
        for key in ("max_tracking_error_m", "max_estimation_error_m", "path_length_m"):
            assert w[key] == pytest.approx(v[key], abs=0.05), (vid, key)


# -- the feet on a slope ----------------------------------------------------------------------------------


def _parked(slope_deg: float, seconds: float) -> tuple[np.ndarray, np.ndarray]:
    """A vehicle set down at rest, rotors off, on a plane rising eastwards at slope_deg: its start and end."""
    t = plane(math.tan(math.radians(slope_deg)), 0.0, 0.0, n=21, s=5.0, x0=-50.0, y0=-50.0)
    p = QuadrotorParams()
    s = np.zeros((1, 12))
    s[0, 3:5] = t.attitude_on(np.zeros((1, 2)), np.zeros(1))
    s[0, 2] = -p.static_sag_m
    m = np.zeros((1, 4))
    landed = np.zeros(1, dtype=bool)
    sf, rot, rates = np.zeros((1, 3)), np.zeros((1, 3, 3)), np.zeros((1, 3))
    start = s[0].copy()
    for _ in range(int(seconds / 0.004)):
        step_dynamics(s, m, np.zeros((1, 4)), np.zeros((1, 3)), p.as_array(), 0.004, landed, sf, rot, rates,
                      t.grid, t.hdr)
    return start, s[0].copy()


@pytest.mark.parametrize("slope_deg", [5.0, 15.0])
def test_a_vehicle_parked_on_a_slope_below_the_friction_angle_stays(slope_deg):
    """Coulomb friction mu = 1 (the SDF default) holds below 45 degrees; the tanh regularisation lets it
    creep at v_eps atanh(tan theta / mu) (0.05 m/s x 0.27 = 13 mm/s at 15 degrees), no faster."""
    start, end = _parked(slope_deg, 4.0)
    creep = 0.05 * math.atanh(math.tan(math.radians(slope_deg)))
    assert abs(end[0] - start[0]) <= 4.0 * creep * 1.2 + 0.01
    assert np.linalg.norm(end[6:9]) <= creep * 1.2 + 1e-3
    assert math.degrees(end[4]) == pytest.approx(-slope_deg, abs=0.5)  # standing as the ground tilts (nose up-slope)


def test_on_a_slope_steeper_than_the_friction_angle_it_slides_down_at_g_sin_minus_mu_cos():
    """Beyond 45 degrees (mu = 1) it slides: a = g (sin - mu cos) against SIH's linear drag (KDV = 1 N s/m
    on 1 kg, tau = m / KDV = 1 s), so v(t) = a tau (1 - exp(-t / tau)) down the slope."""
    slope, t = 55.0, 2.0
    start, end = _parked(slope, t)
    p = QuadrotorParams()
    th, tau = math.radians(slope), p.mass / p.drag_linear
    a = p.gravity * (math.sin(th) - p.ground_friction * math.cos(th))
    v = a * tau * (1.0 - math.exp(-t / tau))
    s = a * tau * (t - tau * (1.0 - math.exp(-t / tau)))
    assert float(np.linalg.norm(end[6:9])) == pytest.approx(v, rel=0.05)
    assert start[0] - end[0] == pytest.approx(s * math.cos(th), rel=0.05)  # downhill is west


# -- the scenario ----------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def terrain_runs():
    return {seed: by_id(run_batch(_seeded(seed), None, quiet=True, record=False)) for seed in (3, 4, 5)}


def _seeded(seed: int):
    scn = load_scenario(SCENARIO)
    scn.seed = seed
    return scn


def test_terrain_scenario_takes_off_from_lands_on_and_crashes_into_the_hill(terrain_runs):
    scn = load_scenario(SCENARIO)
    ground = Terrain(scn.terrain)
    for seed, res in terrain_runs.items():
        for vid in (1, 2, 4):  # over the hill top, onto the hill top, round the flank with avoidance
            v = res[vid]
            assert v["mission_complete"] and v["landed"] and not v["crashed"], (seed, vid, v["crash"])
            # the filter knows its height over the hill: the rangefinder is read against the map's ground
            assert v["max_estimation_error_m"] < 1.5, (seed, vid)
            assert not [a for a in v["alarms"] if a["detector"] == "range_gnss"], (seed, vid, v["alarms"])
        crash = res[3]["crash"]
        assert crash["cause"] == "ground_impact" and crash["with"] == "ground", (seed, crash)
        assert 20.0 < crash["t_s"] < 45.0  # on the flank, 40-50 m east of the start
        assert res[4]["path_length_m"] > 1.1 * 130.0  # round the flank, not through it
    # each starts parked on the terrain (z = 0 in the file means "on the ground")
    start_heights = [ground.height(v.start[0], v.start[1]) for v in scn.vehicles]
    assert [v.start[2] for v in scn.vehicles] == pytest.approx(start_heights)
    assert min(start_heights) > 0.4


def test_landed_vehicles_rest_on_the_terrain_and_the_rangefinder_reads_the_height_above_it(tmp_path):
    scn = load_scenario(SCENARIO)
    run_batch(scn, str(tmp_path), quiet=True, record=True, progress=False)
    ts = np.load(tmp_path / "timeseries.npz")
    ground = Terrain(scn.terrain)
    end = ts["truth_pos"][-1]
    for i in (0, 1, 3):
        assert end[i, 2] == pytest.approx(ground.height(end[i, 0], end[i, 1]), abs=0.02)
    assert end[1, 2] > 25.0  # on the hill top
    # the run's folder repeats it: its scenario.toml finds its terrain file beside it
    again = load_scenario(tmp_path / "scenario.toml")
    assert again.terrain.heights_m == scn.terrain.heights_m
    # a level rangefinder reads the height above the terrain, not above z = 0; the lidar sees the hill
    from zuav.runtime.stack import VehicleStack

    scn.vehicles[0].lidar = True
    st = VehicleStack(scn)
    st.state[:, 0:3] = [[40.0, 0.0, 25.0], [60.0, 0.0, 31.0], [0.0, -30.0, 20.0], [0.0, -40.0, 20.0]]
    st.state[:, 3:6] = 0.0
    st.rot[:] = np.eye(3)
    under = ground.heights(st.state[:, 0:3])
    rng = st.sensors["range"].measure(st.truth(), st.clean_effects)
    ok = rng.valid
    assert ok[0] and ok[1]  # on the western flank and over the hill top, within the sensor's 12 m
    assert rng.distance_m[ok] == pytest.approx((st.state[:, 2] - under)[ok], abs=0.1)
    scan = st.sensors["lidar"].measure(st.truth(), st.clean_effects).ranges_m[0]
    east = scan[int(np.argmin(np.abs(st.lidar.params.bin_angles())))]
    assert np.isfinite(east) and east < 25.0  # the beam due east from the flank meets the rising hill
    assert np.isinf(scan[int(np.argmin(np.abs(np.abs(st.lidar.params.bin_angles()) - math.pi)))])  # west: open
    # the vehicle has the terrain on its map: those returns are the ground, not obstacles to avoid
    assert st.lidar.points_enu(scan, st.state[0, 0:3], np.eye(3)).shape[0] == 0


def test_the_distributed_runtime_stands_on_the_same_terrain(tmp_path):
    """The scenario cut to 70 s (drone 3 has hit the flank at 30 s, drone 2 has landed on the hill top and
    drone 4 is round the flank): the distributed runtime flies it as the batch runtime does."""
    import re
    import shutil

    from conftest import zuav_run

    path = tmp_path / "terrain.toml"
    path.write_text(re.sub(r"(?m)^duration_s = .*$", "duration_s = 70.0", SCENARIO.read_text(), count=1))
    shutil.copy(SCENARIO.parent / "terrain-hill.csv", tmp_path)
    batch = by_id(run_batch(load_scenario(path), None, quiet=True, record=False))
    assert batch[3]["crashed"] and batch[2]["landed"] and batch[4]["mission_complete"]
    proc = zuav_run(str(path), "--out", str(tmp_path / "d"), "--no-progress", timeout=400)
    assert proc.returncode in (0, 1), proc.stdout + proc.stderr
    dist = by_id(json.loads((tmp_path / "d" / "summary.json").read_text()))
    for vid, b in batch.items():
        for key in ("crashed", "crash", "landed", "mission_complete", "path_length_m", "max_estimation_error_m"):
            assert dist[vid][key] == b[key], (vid, key, dist[vid][key], b[key])


# -- hostile scenario files ------------------------------------------------------------------------------

BASE = """name = "t"
duration_s = 5.0
[[vehicles]]
id = 1
start = [0.0, 0.0, 0.0]
mission = [[0.0, 0.0, 30.0]]
"""


@pytest.mark.parametrize("terrain, where, says", [
    ("heights_m = [[0.0, 1.0], [2.0]]", "terrain.heights_m", "rectangular"),
    ("heights_m = [[0.0, 1.0]]", "terrain.heights_m", "at least 2 x 2"),
    ("heights_m = [[0.0, 1.0], [2.0, nan]]", "terrain.heights_m[1][1]", "finite"),
    ("heights_m = [[0.0, 1.0], [2.0, 1e5]]", "terrain.heights_m[1][1]", "9000"),
    ("heights_m = [[0.0, 1.0], [2.0, 3.0]]\nspacing_m = 0.0", "terrain.spacing_m", "0.1"),
    ("heights_m = [[0.0, 1.0], [2.0, 3.0]]\norigin_enu = [1.0]", "terrain.origin_enu", "[x0, y0]"),
    ("heights_m = [[0.0, 1.0], [2.0, 3.0]]\nspacing_m = 9000.0\norigin_enu = [99000.0, 0.0]", "terrain", "world ends"),
    ("file = 'missing.csv'", "terrain.file", "cannot read"),
    ("heights_m = [[40.0, 40.0], [40.0, 40.0]]", "vehicles[0].mission[0]", "below the terrain"),
])
def test_a_bad_terrain_is_refused_with_what_and_where(terrain, where, says):
    with pytest.raises(ScenarioError) as e:
        parse_scenario(BASE + "[terrain]\n" + terrain + "\n", "t.toml")
    assert where in str(e.value) and says in str(e.value), str(e.value)


def test_a_terrain_file_that_is_not_a_grid_and_a_start_in_the_air_are_refused(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("1,2\n3,x\n")
    scn = tmp_path / "s.toml"
    scn.write_text(BASE + "[terrain]\nfile = 'bad.csv'\n")
    with pytest.raises(ScenarioError, match="not a grid of numbers"):
        load_scenario(scn)
    air = BASE.replace("start = [0.0, 0.0, 0.0]", "start = [0.0, 0.0, 7.0]")
    with pytest.raises(ScenarioError, match="starts parked on it"):
        parse_scenario(air + "[terrain]\nheights_m = [[1.0, 1.0], [1.0, 1.0]]\n", "t.toml")
    npy = tmp_path / "g.npy"
    np.save(npy, np.full((3, 3), 2.0))
    scn.write_text(BASE + "[terrain]\nfile = 'g.npy'\n")
    ok = load_scenario(scn)
    assert ok.vehicles[0].start[2] == 2.0 and ok.terrain.file == "" and len(ok.terrain.heights_m) == 3
    # read once: the scenario as loaded validates again unchanged (a campaign rebuilds variants from it)
    again = msgspec.convert(msgspec.to_builtins(ok), type(ok))
    assert again.terrain.heights_m == ok.terrain.heights_m
