"""The batch runtime as a user runs it: `zuav run ... --batch`, its files, and its determinism."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from zuav.runtime.stack import VehicleStack
from zuav.scenario import load_scenario


def zuav(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "zuav.cli", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=300, env=os.environ | {"PYTHONUNBUFFERED": "1"})


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    res = zuav("run", "scenarios/demo.toml", "--batch", "--out", str(out))
    return res, out


def test_demo_missions_complete_and_land_with_tracking_under_one_metre(demo_run):
    res, out = demo_run
    assert res.returncode == 0, res.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert [v["id"] for v in summary["vehicles"]] == [1, 2, 3, 4]
    for v in summary["vehicles"]:
        assert v["mission_complete"] and v["landed"]
        assert v["max_tracking_error_m"] < 1.0
        assert v["tilt_limited_s"] == 0.0  # calm air: the plan never asks for more than 45 deg
        assert 0 < v["max_estimation_error_m"] < 1.5
        assert v["path_length_m"] > 80.0
    assert summary["sim_time_s"] == 100.0 and summary["realtime_factor"] > 1.0 and summary["wall_time_s"] > 0
    # the printed table names every vehicle
    assert "track max m" in res.stdout and res.stdout.count(" yes ") >= 8


def test_demo_writes_time_series_and_events(demo_run):
    _, out = demo_run
    ts = np.load(out / "timeseries.npz")
    n = ts["t"].size
    assert n == 1000 and ts["truth_pos"].shape == (n, 4, 3) and ts["est_pos"].shape == (n, 4, 3)
    assert list(ts["vehicle_ids"]) == [1, 2, 3, 4]
    assert ts["truth_pos"][:, :, 2].max() > 20.0
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    assert sum(e["kind"] == "landed" for e in events) == 4
    assert sum(e["kind"] == "waypoint_reached" for e in events) == 16


def test_ideal_sensors_track_under_ten_centimetres(tmp_path):
    res = zuav("run", "scenarios/demo.toml", "--batch", "--ideal", "--out", str(tmp_path))
    assert res.returncode == 0, res.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["ideal_sensors"]
    for v in summary["vehicles"]:
        assert v["mission_complete"] and v["landed"] and v["max_tracking_error_m"] < 0.1


def test_a_broken_scenario_file_fails_with_its_name_and_field(tmp_path):
    bad = tmp_path / "broken.toml"
    bad.write_text('name = "x"\nduration_s = 5.0\n[[vehicles]]\nid = 1\nstart = [0.0, "a", 0.0]\n')
    res = zuav("run", str(bad), "--batch", "--out", str(tmp_path / "o"))
    assert res.returncode == 2
    assert f"{bad}: vehicles[0].start[1]: Expected `float`, got `str`" in res.stderr
    assert not (tmp_path / "o").exists()


def test_batch_of_n_equals_n_single_vehicle_stacks(demo_path):
    scn = load_scenario(demo_path)
    batch = VehicleStack(scn)
    singles = [VehicleStack(scn, [v]) for v in scn.vehicles]
    for _ in range(int(30.0 * scn.timing.physics_hz)):
        batch.step()
        for s in singles:
            s.step()
    for i, s in enumerate(singles):
        assert np.array_equal(batch.state[i], s.state[0])
        assert np.array_equal(batch.ekf.pos[i], s.ekf.pos[0])
        assert np.array_equal(batch.ekf.cov[i], s.ekf.cov[0])
