"""Run metrics per vehicle, accumulated step by step, and the summary.json they become."""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True)
def _update(max_track, max_est, path, last, truth, est, plan, tracking, estimating):
    for v in range(truth.shape[0]):
        dt2 = 0.0
        de2 = 0.0
        dp2 = 0.0
        for i in range(3):
            dt2 += (truth[v, i] - plan[v, i]) ** 2
            de2 += (truth[v, i] - est[v, i]) ** 2
            dp2 += (truth[v, i] - last[v, i]) ** 2
            last[v, i] = truth[v, i]
        if tracking[v]:
            max_track[v] = max(max_track[v], math.sqrt(dt2))
        if estimating[v]:
            max_est[v] = max(max_est[v], math.sqrt(de2))
        path[v] += math.sqrt(dp2)


class FlightMetrics:
    """max tracking error (truth vs plan), max estimation error (estimate vs truth), path length."""

    def __init__(self, n: int, start: np.ndarray) -> None:
        self.max_tracking_error_m = np.zeros(n)
        self.max_estimation_error_m = np.zeros(n)
        self.path_length_m = np.zeros(n)
        self._last = start.copy()

    def update(self, truth_pos: np.ndarray, est_pos: np.ndarray, plan_pos: np.ndarray, tracking: np.ndarray,
               estimating: np.ndarray) -> None:
        _update(self.max_tracking_error_m, self.max_estimation_error_m, self.path_length_m, self._last, truth_pos,
                est_pos, plan_pos, tracking, estimating)


def vehicle_summaries(ids, metrics: FlightMetrics, autopilot, landed: np.ndarray, ekf) -> list[dict]:
    out = []
    for i, vid in enumerate(ids):
        n_wp = len(autopilot.missions[i])
        out.append({
            "id": int(vid),
            "mission_complete": bool(n_wp > 0 and autopilot.mission_progress[i] >= n_wp),
            "max_tracking_error_m": round(float(metrics.max_tracking_error_m[i]), 6),
            "max_estimation_error_m": round(float(metrics.max_estimation_error_m[i]), 6),
            "path_length_m": round(float(metrics.path_length_m[i]), 6),
            "landed": bool(landed[i] and not autopilot.armed[i]),
            "waypoints_reached": int(autopilot.mission_progress[i]),
            "waypoints": n_wp,
            "gnss_pos_resets": int(ekf.gnss_pos_resets[i]),
        })
    return out


def format_table(vehicles: list[dict]) -> str:
    head = f"{'id':>4} {'mission':>8} {'landed':>7} {'track max m':>12} {'est max m':>10} {'path m':>8}"
    rows = [head, "-" * len(head)]
    for v in vehicles:
        rows.append(f"{v['id']:>4} {('yes' if v['mission_complete'] else 'NO'):>8} "
                    f"{('yes' if v['landed'] else 'NO'):>7} {v['max_tracking_error_m']:>12.3f} "
                    f"{v['max_estimation_error_m']:>10.3f} {v['path_length_m']:>8.1f}")
    return "\n".join(rows)
