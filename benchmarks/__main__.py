"""Run every benchmark and print one JSON object per line: name, value, unit (baseline, ratio)."""

from __future__ import annotations

import json
import sys

from benchmarks import batch, bus, campaign, learning


def emit(name: str, value: float, unit: str, baseline: float | None = None, **extra) -> None:
    rec = {"name": name, "value": round(value, 2), "unit": unit}
    if baseline is not None:
        rec["baseline"] = round(baseline, 2)
        rec["ratio"] = round(value / baseline, 2)
    rec.update(extra)
    print(json.dumps(rec), flush=True)


def main(argv: list[str]) -> int:
    seed = batch.seed_style_dynamics()
    full = {}
    for n in (1, 100, 1000):
        full[n] = batch.stack_throughput(n, True)
        emit(f"batch_full_loop_n{n}", full[n], "drone-s/s", seed,
             baseline_name="seed_style_scalar_python_dynamics_only_rk4_250hz",
             contains="dynamics, IMU, GNSS, baro, mag, range, flow, EKF, autopilot, planner, LQR, mixer")
        emit(f"batch_dynamics_controller_n{n}", batch.stack_throughput(n, False), "drone-s/s", seed,
             baseline_name="seed_style_scalar_python_dynamics_only_rk4_250hz",
             contains="dynamics, autopilot, planner, LQR, mixer on true state")
    peer = batch.crazyflow_rates((1, 1000))
    if peer is not None:  # ZUAV_CRAZYFLOW_PYTHON: an interpreter with crazyflow installed (benchmarks.crazyflow_peer)
        for n in (1, 1000):
            emit(f"batch_full_loop_n{n}_vs_crazyflow", full[n], "drone-s/s", peer[f"loop_n{n}"],
                 baseline_name=f"crazyflow_{peer['version']}_loop_state_control_100hz", crazyflow_fused=round(
                     peer[f"fused_n{n}"], 2), note="Crazyflow: dynamics and its state controller only, no sensors or "
                     "estimator; issue #20 target ratio >= 10 at n = 1, >= 2 at n = 1000")
    for n in (1, 1000):
        clean = batch.attacked_throughput(n, False)
        emit(f"batch_loop_under_attack_n{n}", batch.attacked_throughput(n, True), "drone-s/s", clean,
             baseline_name="same_loop_without_attackers",
             note="GNSS jammer and drag-off spoofer reaching every vehicle; target ratio >= 0.67 (within 1.5x)")
    rate, base, wall = campaign.campaign_rate()
    emit("campaign_variants_per_s", rate, "variants/s", base, baseline_name="run_batch_loop_one_variant_at_a_time",
         wall_s=round(wall, 1), variants=1000,
         note="1000 seeds of a 60-s one-vehicle scenario through zuav campaign (LocalCluster, stacked); target: 1000 in <= 60 s")
    rates = batch.planner_rates()
    emit("planner_primitives", rates["generate"], "primitives/s", rates["baseline_python_loop"],
         baseline_name="same_closed_form_python_loop")
    emit("planner_primitives_with_feasibility", rates["generate_and_feasibility"], "primitives/s",
         rates["baseline_python_loop"], baseline_name="same_closed_form_python_loop_without_feasibility")
    try:
        import gymnasium  # noqa: F401  (the gym extra)
    except ImportError:
        gymnasium = None
    if gymnasium is not None:
        for n in (1, 1000):
            rate, base = learning.env_steps(n)
            emit(f"gym_env_steps_per_s_n{n}", rate, "env-steps/s", base, baseline_name="bare_batch_loop_same_world",
                 note=("WaypointEnv" if n == 1 else f"WaypointVectorEnv({n})") + ", one step = one 40-ms lockstep "
                      "step of the full vehicle, random actions; ratio: what observation, action and reward cost")
    if "--batch-only" in argv:
        return 0
    step, raw = bus.clock_overhead()
    emit("clock_step_overhead", step * 1e6, "us/step", raw * 1e6, baseline_name="raw_zenoh_get_round_trip",
         note="one no-op lockstep agent through the embedded router; ratio target <= 2")
    rate, raw_rate, sent, recorded = bus.recorder_throughput()
    emit("recorder_throughput", rate, "msg/s", raw_rate, baseline_name="raw_publish_rate_no_subscriber",
         published=sent, recorded=recorded, lost=sent - recorded)
    dist, batch_rtf = bus.demo_lockstep()
    emit("demo_lockstep_realtime_factor", dist, "x real time", batch_rtf, baseline_name="batch_runtime_same_scenario",
         note="4 UAV processes, recorder, clock, router on this machine; target >= 5")
    for n, duration in ((4, 30.0), (20, 20.0), (50, 10.0)):
        dist, batch_rtf, wall = bus.distributed_scaling(n, duration)
        emit(f"distributed_lockstep_rtf_n{n}", dist, "x real time", batch_rtf, baseline_name="batch_runtime_same_scenario",
             wall_s=round(wall, 1), note=f"{n} UAV processes on a 12-m grid, {duration:g} s, recorder on; issue #20 "
                                         f"target ratio {'>= 0.6' if n == 4 else '>= 0.5' if n == 20 else 'value >= 1'}")
    u = bus.uav_process()
    emit("uav_step_us", u["step_us"], "us CPU/physics step", u["stack_step_us"], baseline_name="same_vehicle_stack_in_process",
         note="one UAV process in lockstep, bus and publications included; ratio: what the process and bus add")
    emit("uav_process_rss_mb", u["rss_mb"], "MB", u["floor_rss_mb"], baseline_name="python_importing_numpy_and_zenoh",
         note="resident memory of one UAV process after 20 s of flight; issue #20 target <= 100 MB")
    f = bus.forked_uav_flight()
    emit("uav_step_us_forked", f["step_us"], "us CPU/physics step", u["step_us"], baseline_name="uav_process_started_from_its_command",
         note="the same lockstep flight of a UAV process forked from the warm zygote, as zuav run starts it")
    emit("uav_process_pss_mb_forked", f["pss_mb"], "MB", u["rss_mb"], baseline_name="uav_process_rss_started_from_its_command",
         note=f"proportional memory of a forked UAV process after 20 s of flight (its resident size: {f['rss_mb']:.0f} MB, "
              "most of it shared with the zygote and its other agents); issue #20 target <= 100 MB")
    a = bus.agent_start(4)
    emit("agent_start_cpu_s", a["forked"]["cpu_s"], "s CPU", a["command"]["cpu_s"], baseline_name="started_from_its_command",
         note="CPU of one of 4 UAV processes started at once until it joined its world; forked from the warm zygote")
    emit("agent_start_wall_s_n4", a["forked"]["wall_s"], "s", a["command"]["wall_s"], baseline_name="started_from_their_commands",
         note="wall time until 4 UAV processes started at once have all joined")
    emit("uav_process_pss_mb", a["forked"]["pss_mb"], "MB", a["command"]["pss_mb"], baseline_name="started_from_its_command",
         note=f"proportional memory of a just-joined UAV process, one of 4 (resident: {a['forked']['rss_mb']:.0f} MB "
              f"forked, {a['command']['rss_mb']:.0f} MB from its command)")
    cold, warm = bus.first_run_compile()
    emit("first_run_compile_s", cold, "s", warm, baseline_name="same_kernels_loaded_from_the_cache",
         note="every kernel compiled with an empty numba cache (the first run after an install), in a fresh process")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
