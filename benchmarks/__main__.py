"""Run every benchmark and print one JSON object per line: name, value, unit (baseline, ratio)."""

from __future__ import annotations

import json
import sys

from benchmarks import batch


def emit(name: str, value: float, unit: str, baseline: float | None = None, **extra) -> None:
    rec = {"name": name, "value": round(value, 2), "unit": unit}
    if baseline is not None:
        rec["baseline"] = round(baseline, 2)
        rec["ratio"] = round(value / baseline, 2)
    rec.update(extra)
    print(json.dumps(rec), flush=True)


def main(argv: list[str]) -> int:
    seed = batch.seed_style_dynamics()
    for n in (1, 100, 1000):
        emit(f"batch_full_loop_n{n}", batch.stack_throughput(n, True), "drone-s/s", seed,
             baseline_name="seed_style_scalar_python_dynamics_only_rk4_250hz",
             contains="dynamics, IMU, GNSS, baro, mag, range, flow, EKF, autopilot, planner, LQR, mixer")
        emit(f"batch_dynamics_controller_n{n}", batch.stack_throughput(n, False), "drone-s/s", seed,
             baseline_name="seed_style_scalar_python_dynamics_only_rk4_250hz",
             contains="dynamics, autopilot, planner, LQR, mixer on true state")
    rates = batch.planner_rates()
    emit("planner_primitives", rates["generate"], "primitives/s", rates["baseline_python_loop"],
         baseline_name="same_closed_form_python_loop")
    emit("planner_primitives_with_feasibility", rates["generate_and_feasibility"], "primitives/s",
         rates["baseline_python_loop"], baseline_name="same_closed_form_python_loop_without_feasibility")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
