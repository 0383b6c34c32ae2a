"""The batch runtime: every vehicle of a scenario stepped in one process, no bus (DESIGN.md §1 rule 4)."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Callable

import numpy as np

from zuav.models.autopilot import MODE_NAMES
from zuav.models.detectors import STATISTICS
from zuav.models.estimator import ERROR_STATE_NAMES, INNOVATION_NAMES
from zuav.runtime.metrics import format_table, summary_text, run_summaries
from zuav.runtime.stack import VehicleStack
from zuav.runtime.twin import NominalTwin
from zuav.runtime.world import BatchWorld
from zuav.scenario import Scenario, copy_scenario


class TimeSeries:
    """Preallocated per-vehicle time series at the scenario's log rate, saved as a NumPy .npz."""

    FIELDS = {
        "truth_pos": 3, "truth_euler": 3, "truth_vel": 3, "truth_rates": 3, "est_pos": 3, "est_vel": 3,
        "est_euler": 3, "plan_pos": 3, "plan_vel": 3, "rotor_thrust": 4, "test_ratio": len(INNOVATION_NAMES),
        # what a user needs to check the EKF's consistency from the file: the covariance diagonal of the
        # 15 error states (position, velocity, attitude, gyro bias, accel bias) and the last innovations
        "est_cov_diag": 15, "innovation": len(INNOVATION_NAMES), "innovation_var": len(INNOVATION_NAMES),
        "truth_gyro_bias": 3, "truth_accel_bias": 3, "est_gyro_bias": 3, "est_accel_bias": 3, "wind": 3,
    }

    def __init__(self, n_samples: int, n: int) -> None:
        self.t = np.zeros(n_samples)
        self.data = {k: np.zeros((n_samples, n, d)) for k, d in self.FIELDS.items()}
        self.mode = np.zeros((n_samples, n), dtype=np.int8)
        self.landed = np.zeros((n_samples, n), dtype=bool)
        self.est_eph = np.zeros((n_samples, n))
        self.nis = np.zeros((n_samples, n))  # the detectors' statistics (zuav.models.detectors)
        self.cusum = np.zeros((n_samples, n))
        # every detector statistic's latest value (STATISTICS order; NaN until it has one)
        self.stats = np.full((n_samples, n, len(STATISTICS)), np.nan)
        self.count = 0

    def append(self, st: VehicleStack) -> None:
        j = self.count
        if j >= self.t.size:
            return
        s, e, ap = st.state, st.ekf, st.autopilot
        self.t[j] = st.t
        d = self.data
        d["truth_pos"][j] = s[:, 0:3]
        d["truth_euler"][j] = s[:, 3:6]
        d["truth_vel"][j] = s[:, 6:9]
        d["truth_rates"][j] = s[:, 9:12]
        d["est_pos"][j] = e.pos
        d["est_vel"][j] = e.vel
        d["est_euler"][j] = e.euler
        d["plan_pos"][j] = ap.p_ref
        d["plan_vel"][j] = ap.v_ref
        d["rotor_thrust"][j] = st.motors
        d["test_ratio"][j] = e.test_ratio
        d["est_cov_diag"][j] = np.diagonal(e.cov, axis1=1, axis2=2)
        d["innovation"][j] = e.innov
        d["innovation_var"][j] = e.innov_var
        d["truth_gyro_bias"][j] = st.imu.gyro_bias
        d["truth_accel_bias"][j] = st.imu.accel_bias
        d["est_gyro_bias"][j] = e.gyro_bias
        d["est_accel_bias"][j] = e.accel_bias
        d["wind"][j] = st.wind
        self.mode[j] = ap.mode
        self.landed[j] = st.landed
        self.est_eph[j] = e.pos_sigma_h
        self.nis[j] = st.detectors.nis
        self.cusum[j] = st.detectors.cusum
        values = st.detectors.stats.value
        for c, name in enumerate(STATISTICS):
            self.stats[j, :, c] = values[name]
        self.count += 1

    def save(self, path: Path, ids, detectors) -> None:
        c = self.count
        np.savez_compressed(
            path, t=self.t[:c], vehicle_ids=np.asarray(ids), mode=self.mode[:c], landed=self.landed[:c],
            est_eph=self.est_eph[:c], nis_window=self.nis[:c], cusum=self.cusum[:c],
            nis_threshold=detectors.nis_threshold, cusum_threshold=detectors.params.cusum_h,
            detector_stats=self.stats[:c], statistic_names=np.array(STATISTICS),
            statistic_thresholds=np.array([detectors.thresholds()[s] for s in STATISTICS]),
            mode_names=np.array(MODE_NAMES), innovation_names=np.array(INNOVATION_NAMES),
            error_state_names=np.array(ERROR_STATE_NAMES),
            **{k: v[:c] for k, v in self.data.items()},
        )


class Progress:
    """One status line on a terminal: sim time of total and the real-time factor."""

    def __init__(self, total_s: float, enabled: bool, label: str = "batch") -> None:
        self.total = total_s
        self.enabled = enabled
        self.label = label
        self.t0 = time.perf_counter()
        self._next = 0.0

    def update(self, sim_t: float, extra: str = "", force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if now < self._next and not force:
            return
        self._next = now + 0.25
        wall = max(now - self.t0, 1e-9)
        sys.stderr.write(f"\r[{self.label}] sim {sim_t:7.1f} / {self.total:.1f} s   {sim_t / wall:7.1f}x real time{extra}  ")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")


class BatchLoop:
    """The batch runtime's lockstep loop over a scenario: its vehicle stack, its world (emitters,
    attackers, faults) and, when something reaches the sensors, the nominal twin, advanced one lockstep
    step at a time, in the order the distributed runtime takes them. run_batch drives it to the end;
    zuav.gym steps it between an agent's actions."""

    def __init__(self, scenario: Scenario, observe: Callable[[VehicleStack], None] | None = None,
                 twin: bool | None = None, seeds: list[int] | None = None) -> None:
        self.scenario = scenario
        self.stack = st = VehicleStack(scenario, seeds=seeds)  # seeds: per vehicle (default: the scenario's)
        self.world = BatchWorld(scenario, st)
        # something reaches the sensors: fly the nominal twin too (twin=False: a caller that needs no deviation)
        self.twin = NominalTwin(st) if (self.world.active if twin is None else twin) else None
        self.steps = int(round(scenario.duration_s * scenario.timing.physics_hz))
        self.observe = observe

    @property
    def done(self) -> bool:
        return self.stack.k >= self.steps

    def step(self) -> None:
        """One lockstep step (the autopilot's period, or what is left of the run)."""
        st, world, twin = self.stack, self.world, self.twin
        st.judge_vehicles()  # the referee, vehicle against vehicle, over the step that ended
        world.update(st)
        # lidar peers, the inter-UAV net (and forged broadcasts on it)
        st.exchange(lambda g: world.in_effect, twin.stack if twin is not None else None, lambda g: world.injected_before)
        st.run(min(st.div_autopilot, self.steps - st.k), observe=self.observe)
        if twin is not None:
            twin.advance(st)


def run_batch(scenario: Scenario, out_dir: str | Path | None = None, *, progress: bool | None = None,
              record: bool = True, quiet: bool = False) -> dict:
    """Run a scenario to its end in this process; write summary.json and timeseries.npz into out_dir."""
    external = [i for i, v in enumerate(scenario.vehicles) if v.autopilot != "zuav"]
    if external:
        from zuav.scenario import ScenarioError

        i = external[0]
        raise ScenarioError(f"{scenario.source or scenario.name}: vehicles[{i}].autopilot: "
                            f"{scenario.vehicles[i].autopilot!r} needs its SITL process and runs in the "
                            "distributed runtime only (zuav run without --batch, or zuav up)")
    if not quiet:
        from zuav.runtime.warmup import cache_is_cold, warm_up

        if cache_is_cold():  # say what the first run spends its time on
            warm_up(announce=lambda text: print(text, file=sys.stderr, flush=True))
    t_wall0 = time.perf_counter()
    log_div = scenario.timing.physics_hz // scenario.timing.log_hz
    series: TimeSeries | None = None

    def observe(stack: VehicleStack) -> None:
        if series is not None and stack.k % log_div == 0:
            series.append(stack)

    loop = BatchLoop(scenario, observe=observe)
    st, world, twin, steps = loop.stack, loop.world, loop.twin, loop.steps
    series = TimeSeries(steps // log_div + 1, st.n) if record else None
    bar = Progress(scenario.duration_s, sys.stderr.isatty() if progress is None else progress)
    t_step0 = time.perf_counter()
    while not loop.done:  # lockstep steps, as the distributed runtime takes them
        k0 = st.k
        loop.step()
        if k0 % 250 < st.div_autopilot:
            bar.update(st.t)
    st.judge_vehicles()
    bar.update(st.t, force=True)
    bar.close()
    step_wall = time.perf_counter() - t_step0
    vehicles = run_summaries(st, twin)
    sim_time = steps * st.dt
    summary = {
        "scenario": scenario.name,
        "source": scenario.source,
        "runtime": "batch",
        "seed": scenario.seed,
        "ideal_sensors": scenario.sensors.ideal,
        "vehicles": vehicles,
        "sim_time_s": round(sim_time, 6),
        "wall_time_s": round(time.perf_counter() - t_wall0, 3),
        "realtime_factor": round(sim_time / step_wall, 2),
        "events": len(st.autopilot.events),
    }
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        if series is not None:
            series.save(out / "timeseries.npz", st.ids, st.detectors)
        if scenario.source and Path(scenario.source).is_file():  # what was run, for zuav report and reruns
            copy_scenario(scenario.source, out)
        with open(out / "events.jsonl", "w") as f:
            rows = [{"t": round(ev.t, 6), "vehicle": int(st.ids[ev.vehicle]), "kind": ev.kind, "detail": ev.detail}
                    for ev in st.autopilot.events]
            rows += [{"t": round(t, 6), "attacker": name, "kind": kind, "detail": detail}
                     for name, (t, kind, detail) in world.events()]
            for row in sorted(rows, key=lambda r: r["t"]):
                f.write(json.dumps(row) + "\n")
        summary["wall_time_s"] = round(time.perf_counter() - t_wall0, 3)
        (out / "summary.json").write_text(summary_text(summary))
    if not quiet:
        if scenario.mavlink.enabled or any(a.kind == "mavlink" for a in scenario.attackers):
            print("note: MAVLink endpoints, the ground link and MAVLink attackers run in the distributed "
                  "runtime only (zuav run without --batch, or zuav up)")
        if scenario.observers or any(a.kind == "rid-spoof" for a in scenario.attackers) \
                or any(v.rid_separation for v in scenario.vehicles):
            print("note: Remote ID observers, ghost emitters and Remote ID heard on board (rid_separation) run in "
                  "the distributed runtime only (zuav run without --batch); this batch run has none of them")
        print(format_table(vehicles))
        print(f"sim {sim_time:.1f} s in {summary['wall_time_s']:.2f} s wall, {summary['realtime_factor']:.1f}x real time")
    return summary
