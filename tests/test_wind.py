"""The wind model (zuav.models.wind) against MIL-F-8785C, and what the default vehicle does in wind.

The scenario tests run `zuav run --batch` on scenarios/wind.toml over several seeds (a claim about
turbulence is statistical: one seed proves nothing), two processes at a time.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from zuav.models.noise import NoiseBank
from zuav.models.wind import (FT, SHEAR_REF_HEIGHT_M, SHEAR_Z0_M, DrydenParams, DrydenTurbulence, WindField, scales,
                              shear_factor)
from zuav.runtime.stack import VehicleStack
from zuav.scenario import Scenario, Vehicle, load_scenario

ROOT = Path(__file__).resolve().parents[1]


def _gusts(n: int, height: float, airspeed: float, seconds: float, dt: float, w20: float, seed: int = 3):
    mean = np.tile([airspeed, 0.0, 0.0], (n, 1))
    turb = DrydenTurbulence(DrydenParams(w20), NoiseBank(seed, list(range(1, n + 1)), 9, 3), mean)
    h, v = np.full(n, height), np.full(n, airspeed)
    out = np.empty((int(seconds / dt), n, 3))
    for k in range(out.shape[0]):
        turb.step(h, v, dt)
        out[k] = turb.uvw
    return out


def _decorrelation_s(x: np.ndarray, dt: float) -> float:
    """The lag [s] at which the autocorrelation (averaged over the columns) first falls below 1/e; the
    process's mean is zero by construction (removing a sample mean would bias the estimate low)."""
    var = np.mean(x * x)
    for lag in range(1, x.shape[0] // 4):
        if np.mean(x[lag:] * x[:-lag]) / var < math.exp(-1.0):
            return lag * dt
    return math.inf


def test_dryden_gusts_have_the_8785c_intensities_and_decorrelate_in_the_1797_times():
    """300 vehicles at 15 m in 10 m/s with W20 = 10 m/s: sigma_u = sigma_v = 1.84 m/s and sigma_w = 1.0 m/s
    (8785C Figs. 10-11); u decorrelates in L_u / V, v in L_u / (2V) and w in h / (2V) (Yeager eqs. 30-32,
    JSBSim ttMilspec)."""
    h, air, dt, w20 = 15.0, 10.0, 0.02, 10.0
    g = _gusts(300, h, air, 120.0, dt, w20)
    l_u, l_w, s_u, s_w = (float(a) for a in scales(np.array(h), w20))
    assert s_u == pytest.approx(1.84, abs=0.01) and s_w == pytest.approx(1.0)
    sigma = g.std(axis=(0, 1))
    assert sigma == pytest.approx([s_u, s_u, s_w], rel=0.05)
    assert _decorrelation_s(g[:, :, 0], dt) == pytest.approx(l_u / air, rel=0.12)
    assert _decorrelation_s(g[:, :, 1], dt) == pytest.approx(l_u / (2 * air), rel=0.12)
    assert _decorrelation_s(g[:, :, 2], dt) == pytest.approx(l_w / (2 * air), rel=0.12)


def test_the_mean_wind_follows_the_8785c_log_law_below_20_ft_and_is_the_scenario_s_above():
    z = np.array([0.0, SHEAR_Z0_M, 1.0, 10 * FT, SHEAR_REF_HEIGHT_M, 15.0, 100.0])
    f = shear_factor(z)
    law = np.log(np.maximum(z, SHEAR_Z0_M) / SHEAR_Z0_M) / math.log(20 / 0.15)
    assert f[:5] == pytest.approx(law[:5]) and f[3] == pytest.approx(0.859, abs=1e-3)
    assert f[0] == 0.0 and f[1] == 0.0 and (f[4:] == 1.0).all()
    mean = np.tile([7.0, 0.0, 0.0], (3, 1))
    heights, vel = np.array([0.0, 1.0, 12.0]), np.zeros((3, 3))
    calm = DrydenTurbulence(DrydenParams(0.0), NoiseBank(1, [1, 2, 3], 9, 3), mean)
    assert WindField(mean, calm, "log").step(heights, vel, 0.004)[:, 0] == pytest.approx(7.0 * f[[0, 2, 5]])
    assert (WindField(mean, calm, "uniform").step(heights, vel, 0.004)[:, 0] == 7.0).all()
    with pytest.raises(ValueError, match="wind profile 'sheared'"):
        WindField(mean, calm, "sheared")


def test_a_parked_vehicle_sits_in_still_air_and_climbs_into_the_wind():
    scn = Scenario(name="w", duration_s=20.0, seed=1, wind=[7.0, 0.0, 0.0], turbulence=7.0,
                   vehicles=[Vehicle(id=1, start=[0.0, 0.0, 0.0], takeoff_time_s=2.0, takeoff_alt_m=12.0)])
    st = VehicleStack(scn)
    st.run(int(1.0 / st.dt))
    assert np.abs(st.wind[0]).max() < 1e-9  # on its feet, below z0
    seen = []
    st.run(int(12.0 / st.dt), observe=lambda s: seen.append((s.state[0, 2], s.wind[0, 0])))
    z, w = np.array(seen).T
    assert z.max() > 10.0
    low, high = (z > 0.2) & (z < 1.0), z > 7.0
    assert w[low].max() < w[high].min()  # slower air near the ground, in gusts too


def _runs(scenario: Path, seeds, tmp: Path) -> list[tuple[dict, Path]]:
    """The batch runtime per seed, in this process (what `zuav run --batch --seed S` runs: no process to
    start, so no wait for the machine while a real-time test runs); (summary, out dir) per seed."""
    from zuav.runtime.batch import run_batch

    done = []
    for s in seeds:
        scn = load_scenario(scenario)
        scn.seed = s
        run_batch(scn, tmp / str(s), progress=False, quiet=True)
        done.append((json.loads((tmp / str(s) / "summary.json").read_text()), tmp / str(s)))
    return done


def _events(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines() if line.strip()]


def test_in_7_m_s_wind_with_turbulence_every_mission_completes_and_lands_and_big_errors_are_at_the_tilt_limit(
        tmp_path, capsys):
    """scenarios/wind.toml over 4 seeds: every vehicle flies its whole mission and lands, its estimate
    within 1.5 m; no vehicle gives up. Where the tracking error passes 2 m, a gust was beyond what the
    vehicle can hold: in the 5 s before, the true tilt reached MPC_TILTMAX_AIR (45 deg, 1 deg of slack)."""
    scn = load_scenario(ROOT / "scenarios" / "wind.toml")
    rows = []
    for summary, out in _runs(ROOT / "scenarios" / "wind.toml", (1, 2, 3, 4), tmp_path):
        for v in summary["vehicles"]:
            assert v["mission_complete"] and v["landed"] and not v["crashed"], v
            assert v["waypoints_reached"] == len(scn.vehicles[v["id"] - 1].mission)
            assert v["max_estimation_error_m"] < 1.5, v
            if v["max_tracking_error_m"] > 2.0:  # summary.json says why
                assert v["tilt_limited_s"] > 1.0, v
        assert not [e for e in _events(out) if e["kind"] in ("saturated", "leg_timeout", "failsafe")]
        ts = np.load(out / "timeseries.npz")
        err = np.linalg.norm(ts["truth_pos"] - ts["plan_pos"], axis=2)
        flying = (ts["mode"] != 0) & (ts["truth_pos"][:, :, 2] > 0.5)
        eu = ts["truth_euler"]
        tilt = np.degrees(np.arccos(np.cos(eu[:, :, 0]) * np.cos(eu[:, :, 1])))
        hz = round(1.0 / (ts["t"][1] - ts["t"][0]))
        for k, i in zip(*np.nonzero(flying & (err > 2.0))):
            assert tilt[max(k - 5 * hz, 0):k + 1, i].max() > 44.0, (out.name, i, ts["t"][k])
        rows.append(" ".join(f"{v['max_tracking_error_m']:5.2f} m {v['tilt_limited_s']:4.1f} s"
                             for v in summary["vehicles"]))
    with capsys.disabled():
        print("\nwind.toml max tracking error and time at the tilt limit per vehicle, seeds 1-4:\n" + "\n".join(rows))


def test_in_10_m_s_wind_every_vehicle_says_it_cannot_hold_keeps_its_estimate_and_lands_nearby(tmp_path):
    """scenarios/wind-strong.toml: 10 m/s mean wind is past the ~9.8 m/s the default vehicle holds at
    45 deg (SIH's 1 N/(m/s) drag at 1 kg): each vehicle reports `saturated`, lands where it is (no
    flyaway: within 100 m of its start), and its estimate stays within 5 m, over 2 seeds."""
    path = ROOT / "scenarios" / "wind-strong.toml"
    assert load_scenario(path).wind == [10.0, 0.0, 0.0]
    for summary, out in _runs(path, (1, 2), tmp_path):
        saturated = {e["vehicle"] for e in _events(out) if e["kind"] == "saturated"}
        assert saturated == {v["id"] for v in summary["vehicles"]}, out
        ts = np.load(out / "timeseries.npz")
        for i, v in enumerate(summary["vehicles"]):
            assert v["landed"] and not v["crashed"] and v["max_estimation_error_m"] < 5.0, v
            assert v["tilt_limited_s"] > 10.0, v
            assert np.linalg.norm(ts["truth_pos"][-1, i, :2] - ts["truth_pos"][0, i, :2]) < 100.0, v


def test_wind_and_turbulence_reach_the_distributed_runtime_exactly_as_the_batch(tmp_path):
    """The first 40 s of scenarios/wind.toml (take-off through the sheared layer, legs in gusts) give the
    same summary with `zuav run` (one process per vehicle, lockstep on Zenoh) as with --batch. (The
    whole 240 s scenario agrees too; it takes about a minute distributed, so CI runs this part.)"""
    from conftest import zuav_run

    text = (ROOT / "scenarios" / "wind.toml").read_text().replace("duration_s = 240.0", "duration_s = 40.0")
    path = tmp_path / "wind40.toml"
    path.write_text(text)
    (batch, _), = _runs(path, (42,), tmp_path)
    proc = zuav_run(str(path), "--out", str(tmp_path / "d"), "--no-progress", timeout=300)
    assert proc.returncode in (0, 1), proc.stdout + proc.stderr  # 1: missions still under way at 40 s
    dist = json.loads((tmp_path / "d" / "summary.json").read_text())
    assert max(v["max_tracking_error_m"] for v in batch["vehicles"]) > 0.2  # it did fly, in wind
    assert len(dist["vehicles"]) == len(batch["vehicles"])
    for b, d in zip(batch["vehicles"], dist["vehicles"]):
        for key, value in b.items():
            assert d[key] == value, (b["id"], key)


def test_legs_are_planned_for_the_airspeed_the_gusts_leave():
    """Steady wind: a leg may plan for 85 % of the hold airspeed; gusty wind (2 m/s about the mean): no
    more than planning_tilt_deg (30 deg) allows; before 0.5 of the averaging weight: 30 deg too."""
    from zuav.models.autopilot import Autopilot, AutopilotParams, average_wind

    p = AutopilotParams()
    ap = Autopilot(p, np.zeros((2, 3)), np.zeros(2), 9.81)
    ap.hold_airspeed, ap.max_airspeed = 9.81, 9.81 * math.tan(math.radians(p.planning_tilt_deg))
    ap.armed[:] = True
    rng = np.random.default_rng(5)
    dt = 1.0 / 25
    for k in range(int(60 / dt)):
        ap.wind_estimate[0] = (5.0, 0.0, 0.0)
        ap.wind_estimate[1] = (5.0 + 2.0 * rng.standard_normal(), 2.0 * rng.standard_normal(), 0.0)
        average_wind(ap._wind_sum, ap._wind_var, ap._wind_weight, ap.wind_estimate, ap.armed, np.full(2, 10.0),
                     p.mean_wind_min_height, dt / p.mean_wind_tau_s, 1e9, p.mean_wind_min_weight, ap._strong,
                     ap._matured)
        if k == 10:
            assert ap.planning_airspeed == pytest.approx([ap.max_airspeed] * 2)  # too little history yet
    assert ap.mean_wind[0] == pytest.approx([5.0, 0.0])
    assert ap.planning_airspeed[0] == pytest.approx(0.85 * 9.81)
    assert ap.planning_airspeed[1] == pytest.approx(ap.max_airspeed)


def test_the_issue_s_5_m_s_case_two_drones_on_100_m_legs_fly_their_missions_and_land(tmp_path):
    """Issue #6's report: in a steady 5 m/s wind two drones on 100 m legs (one upwind) lost their estimate
    or never finished take-off. Now both fly every leg within 1.5 m and land inside 240 s (2 seeds). (The
    bound was 1 m with white GNSS errors; the default sensors' correlated ones move the estimate the
    controller follows by up to ~1 m, and the tracking error is measured against the truth.)"""
    legs = ("[[vehicles]]\nid = 1\nstart = [0.0, 0.0, 0.0]\n"
            "mission = [[100.0, 0.0, 15.0], [100.0, 100.0, 15.0], [0.0, 0.0, 15.0]]\n"
            "[[vehicles]]\nid = 2\nstart = [0.0, 10.0, 0.0]\n"
            "mission = [[-100.0, 10.0, 20.0], [-100.0, 110.0, 20.0], [0.0, 10.0, 20.0]]\n")
    path = tmp_path / "legs.toml"
    path.write_text('name = "legs"\nduration_s = 240.0\nwind = [5.0, 0.0, 0.0]\n' + legs)
    for summary, out in _runs(path, (1, 2), tmp_path):
        for v in summary["vehicles"]:
            assert v["mission_complete"] and v["landed"], v
            assert v["max_tracking_error_m"] < 1.5 and v["max_estimation_error_m"] < 1.2, v
