"""Run metrics per vehicle, accumulated step by step, and the summary.json they become."""

from __future__ import annotations

import json

import math

import numba
import numpy as np


@numba.njit(cache=True)
def _update(max_track, max_est, path, last, truth, est, plan, tracking, except_, estimating, limited_s, saturated,
            dt):
    """Tracking: where tracking[v] and not except_[v]."""
    for v in range(truth.shape[0]):
        tracks = tracking[v] and not except_[v]
        if tracks and saturated[v]:
            limited_s[v] += dt
        dt2 = 0.0
        de2 = 0.0
        dp2 = 0.0
        for i in range(3):
            dt2 += (truth[v, i] - plan[v, i]) ** 2
            de2 += (truth[v, i] - est[v, i]) ** 2
            dp2 += (truth[v, i] - last[v, i]) ** 2
            last[v, i] = truth[v, i]
        if tracks:
            max_track[v] = max(max_track[v], math.sqrt(dt2))
        if estimating[v]:
            max_est[v] = max(max_est[v], math.sqrt(de2))
        path[v] += math.sqrt(dp2)


class FlightMetrics:
    """max tracking error (truth vs plan), max estimation error (estimate vs truth), path length, and the
    time the controller's tilt limit bound while tracking (the wind or a manoeuvre asked for more)."""

    def __init__(self, n: int, start: np.ndarray) -> None:
        self.max_tracking_error_m = np.zeros(n)
        self.tilt_limited_s = np.zeros(n)
        self.max_estimation_error_m = np.zeros(n)
        self.path_length_m = np.zeros(n)
        self._last = start.copy()
        self._none = np.zeros(n, dtype=bool)
        # the filter's consistency on this flight: position NEES e^T P^-1 e (3 for a consistent filter),
        # summed at each autopilot tick once the filter is initialised
        self.nees_sum = np.zeros(n)
        self.nees_count = np.zeros(n, dtype=np.int64)

    def consistency(self, truth_pos: np.ndarray, est_pos: np.ndarray, cov: np.ndarray, live: np.ndarray) -> None:
        """Accumulate the position NEES; cov (N, 3, 3). The 3x3 inverse is written out so each vehicle's
        number is the same alone and in a batch (no library picks an order by the batch's shape)."""
        _consistency(truth_pos, est_pos, cov, live, self.nees_sum, self.nees_count)

    def update(self, truth_pos: np.ndarray, est_pos: np.ndarray, plan_pos: np.ndarray, tracking: np.ndarray,
               estimating: np.ndarray, saturated: np.ndarray, dt: float, except_: np.ndarray | None = None) -> None:
        """One step; the tracking error counts where ``tracking`` and not ``except_`` (the autopilot's armed
        and touchdown: Autopilot.tracking without building it)."""
        _update(self.max_tracking_error_m, self.max_estimation_error_m, self.path_length_m, self._last, truth_pos,
                est_pos, plan_pos, tracking, self._none if except_ is None else except_, estimating,
                self.tilt_limited_s, saturated, dt)


@numba.njit(cache=True)
def _consistency(truth_pos, est_pos, cov, live, nees_sum, nees_count):
    """FlightMetrics.consistency, one vehicle at a time: e^T P^-1 e through P's symmetric adjugate."""
    for v in range(truth_pos.shape[0]):
        if not live[v]:
            continue
        e0, e1, e2 = truth_pos[v, 0] - est_pos[v, 0], truth_pos[v, 1] - est_pos[v, 1], truth_pos[v, 2] - est_pos[v, 2]
        a, b, c = cov[v, 0, 0], cov[v, 0, 1], cov[v, 0, 2]
        d, f, i = cov[v, 1, 1], cov[v, 1, 2], cov[v, 2, 2]
        A, B, C = d * i - f * f, c * f - b * i, b * f - c * d
        D, F, I = a * i - c * c, b * c - a * f, a * d - b * b
        det = a * A + b * B + c * C
        if det > 0:
            q = e0 * (A * e0 + B * e1 + C * e2) + e1 * (B * e0 + D * e1 + F * e2) + e2 * (C * e0 + F * e1 + I * e2)
            nees_sum[v] += q / det
            nees_count[v] += 1


class AttackLog:
    """Which emissions reached which vehicle when: per vehicle, intervals {attacker, kind, start_s, end_s}."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.intervals: list[list[dict]] = [[] for _ in range(n)]
        # (attacker, kind) -> (the vehicles it reaches now (N,) bool, their open intervals by vehicle)
        self._open: dict[tuple[str, str], tuple[np.ndarray, dict[int, dict]]] = {}

    @property
    def open(self) -> bool:
        return bool(self._open)

    def update(self, t: float, sources: list[tuple[str, str, np.ndarray]]) -> None:
        """The emissions reaching vehicles from t on (until the next update): an interval opens where a
        source reaches a vehicle it did not reach, and closes where it no longer does (by masks: a
        thousand vehicles under attack cost a few array operations per source and step, not a loop)."""
        now: dict[tuple[str, str], np.ndarray] = {}
        for name, kind, reached in sources:
            key = (name, kind)
            r = np.asarray(reached, dtype=bool)
            now[key] = r if key not in now else now[key] | r
            entry = self._open.get(key)
            if entry is None:
                entry = self._open[key] = (np.zeros(self.n, dtype=bool), {})
            mask, recs = entry
            fresh = r & ~mask
            if fresh.any():
                for i in np.flatnonzero(fresh):
                    rec = {"attacker": name, "kind": kind, "start_s": round(t, 6), "end_s": None}
                    recs[int(i)] = rec
                    self.intervals[int(i)].append(rec)
                mask |= fresh
        for key in list(self._open):
            mask, recs = self._open[key]
            reached = now.get(key)
            ended = mask if reached is None else mask & ~reached
            if ended.any():
                for i in np.flatnonzero(ended):
                    recs.pop(int(i))["end_s"] = round(t, 6)
                mask &= ~ended
            if not recs:
                del self._open[key]

    def first_start(self, i: int) -> float | None:
        return min((r["start_s"] for r in self.intervals[i]), default=None)


def vehicle_summaries(ids, metrics: FlightMetrics, autopilot, landed: np.ndarray, ekf) -> list[dict]:
    out = []
    for i, vid in enumerate(ids):
        n_wp = len(autopilot.missions[i])
        out.append({
            "id": int(vid),
            "mission_complete": bool(n_wp > 0 and autopilot.mission_progress[i] >= n_wp),
            "max_tracking_error_m": round(float(metrics.max_tracking_error_m[i]), 6),
            "tilt_limited_s": round(float(metrics.tilt_limited_s[i]), 6),
            "max_estimation_error_m": round(float(metrics.max_estimation_error_m[i]), 6),
            "path_length_m": round(float(metrics.path_length_m[i]), 6),
            "landed": bool(landed[i] and not autopilot.armed[i]),
            "waypoints_reached": int(autopilot.mission_progress[i]),
            "waypoints": n_wp,
            "gnss_pos_resets": int(ekf.gnss_pos_resets[i]),
            # the filter's consistency: mean position NEES (3 for a consistent filter) and mean GNSS NIS
            # per epoch over position and velocity (6)
            "nees_pos_mean": (round(float(metrics.nees_sum[i] / metrics.nees_count[i]), 6)
                              if metrics.nees_count[i] else None),
        })
    return out


FAILSAFE_EVENTS = ("failsafe", "failsafe_action", "saturated", "leg_timeout", "leg_refused")


def run_summaries(stack, twin=None) -> list[dict]:
    """summary.json's per-vehicle entries: the flight metrics plus what attacks did (DESIGN.md §6):
    the attacks that reached the vehicle, the first alarm per detector, the time to detect, deviations
    from the nominal twin (0 without one: nothing reached the vehicle), crash and failsafe actions."""
    out = vehicle_summaries(stack.ids, stack.metrics, stack.autopilot, stack.landed, stack.ekf)
    det, log = stack.detectors, stack.attack_log
    for i, v in enumerate(out):
        v["attacks"] = [dict(r, end_s=r["end_s"] if r["end_s"] is not None else round(stack.t, 6))
                        for r in log.intervals[i]]
        v["alarms"] = sorted(({"detector": d, "t_s": round(float(a[i]), 6)} for d, a in det.first_alarm.items()
                              if not np.isnan(a[i])), key=lambda a: a["t_s"])
        start, found = log.first_start(i), det.detection_time(i)
        v["time_to_detect_s"] = (round(float(found - start), 6) if start is not None and found is not None
                                 else None)
        for key, arr in (("max_deviation_m", "max_deviation_m"), ("max_deviation_before_detection_m",
                                                                   "max_before_detection_m"),
                         ("final_deviation_m", "final_deviation_m")):
            v[key] = round(float(getattr(twin, arr)[i]), 6) if twin is not None else 0.0
        v.update(stack.referee.summary(i))  # crashed, crash, collisions, min separation, near misses, fence
        v["landed"] = v["landed"] and not v["crashed"]
        v["nis_gnss_mean"] = round(float(det.nis_sum[i] / det.nis_epochs[i]), 6) if det.nis_epochs[i] else None
        v["detector_stats"] = det.stats.summary(i)
        v["failsafe"] = [{"t_s": round(e.t, 6), "kind": e.kind, "detail": e.detail} for e in stack.autopilot.events
                         if e.vehicle == i and e.kind in FAILSAFE_EVENTS]
    return out


def format_table(vehicles: list[dict]) -> str:
    head = (f"{'id':>4} {'mission':>8} {'landed':>7} {'track max m':>12} {'est max m':>10} {'path m':>8} "
            f"{'tilt-limited s':>14}  crash")
    rows = [head, "-" * len(head)]
    for v in vehicles:
        c = v.get("crash")
        crash = f"{c['cause']} ({c['with']}) at {c['t_s']:.1f} s" if c else "-"
        rows.append(f"{v['id']:>4} {('yes' if v['mission_complete'] else 'NO'):>8} "
                    f"{('yes' if v['landed'] else 'NO'):>7} {v['max_tracking_error_m']:>12.3f} "
                    f"{v['max_estimation_error_m']:>10.3f} {v['path_length_m']:>8.1f} "
                    f"{v.get('tilt_limited_s', 0.0):>14.1f}  {crash}")
    return "\n".join(rows)


def json_safe(v):
    """A summary as strict JSON: NaN and infinities (a vehicle whose state blew up) become null, so every
    JSON reader takes summary.json (Python's json writes NaN literals, which JSON has not)."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: json_safe(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [json_safe(x) for x in v]
    return v


def summary_text(summary: dict) -> str:
    return json.dumps(json_safe(summary), indent=2, allow_nan=False) + "\n"
