"""Predicting an unknown UAV's path from its Remote ID broadcasts alone, and how well each model does.

Every model predicts the position h seconds after a received Location, from what was received up to
then; :func:`evaluate` compares each prediction with the truth at that time (the referee's), for the
horizons of HORIZONS_S:

* ``constant_velocity``: p + v h with the broadcast velocity.
* ``markov``: the acceleration as a first-order Markov process (Singer, IEEE Trans. AES 6(4), 1970) with
  time constant SINGER_TAU_S, its current value from the last two broadcast velocities:
  p + v h + a tau^2 (h/tau - 1 + e^(-h/tau)).
* ``dynamics``: the Markov prediction integrated with what a small quadrotor can do: horizontal
  acceleration at most g tan(MPC_TILTMAX_AIR = 45 deg), speed at most MPC_XY_VEL_MAX = 12 m/s (PX4).
* ``ekf``: a constant-velocity Kalman filter on the broadcast positions only (white-acceleration
  process noise EKF_Q, measurement noise from the "< 3 m" accuracy class), predicting p + v h.

* ``obstacle_aware``: constant velocity, deflected by the obstacles the observer knows (the scenario's
  ``[[obstacles]]``, vertical cylinders): integrated in 0.1 s steps, a step that would enter an
  obstacle's radius plus OBSTACLE_MARGIN_M below its top is taken along the tangent on the side the
  vehicle already heads to, at the same speed, and the heading is taken up again once clear (a
  tangent-following avoider [D]). With no obstacle on
  the way it is the constant-velocity prediction. zuav's own autopilot does not avoid obstacles yet, so
  only drones that do (real ones, another autopilot) show what it gains.
"""

from __future__ import annotations

import math

import numpy as np

HORIZONS_S = (1.0, 2.0, 5.0)
SINGER_TAU_S = 2.0  # [D] manoeuvre time constant of a small multirotor
G = 9.80665
A_MAX = G * math.tan(math.radians(45.0))  # PX4 MPC_TILTMAX_AIR
V_MAX = 12.0  # m/s, PX4 MPC_XY_VEL_MAX
EKF_Q = 1.0  # [D] m^2/s^3 white acceleration
EKF_R = 1.5 ** 2  # m^2: half of the "< 3 m" horizontal accuracy class, per axis
OBSTACLE_MARGIN_M = 2.0  # [D] the clearance an avoiding drone keeps
MODELS = ("constant_velocity", "markov", "dynamics", "ekf", "obstacle_aware")


def deflected(p: np.ndarray, v: np.ndarray, h: float, obstacles) -> np.ndarray:
    """Where a drone at p flying v is after h seconds if it slides around the obstacles on its way and
    takes up its heading again once clear of them."""
    pp, goal = p.astype(float).copy(), v.astype(float)
    n = max(int(round(h / 0.1)), 1)
    dt = h / n
    speed = float(np.linalg.norm(goal[0:2]))
    for _ in range(n):
        vv = goal.copy()
        nxt = pp + vv * dt
        for cx, cy, r, top in obstacles:
            rel = nxt[0:2] - (cx, cy)
            reach = r + OBSTACLE_MARGIN_M
            if nxt[2] <= top and float(rel @ rel) < reach * reach:
                out = pp[0:2] - (cx, cy)
                d = max(float(np.linalg.norm(out)), 1e-6)
                radial = out / d
                tangent = np.array([-radial[1], radial[0]])
                if float(tangent @ goal[0:2]) < 0.0:
                    tangent = -tangent
                vv[0:2] = speed * tangent
                nxt = pp + vv * dt
                rel = nxt[0:2] - (cx, cy)
                dn = max(float(np.linalg.norm(rel)), 1e-6)
                if dn < reach:  # the tangent step cuts the margin's chord: back onto the margin
                    nxt[0:2] = np.array((cx, cy)) + rel / dn * reach
        pp = nxt
    return pp


def _markov_offset(a: np.ndarray, h: float) -> np.ndarray:
    tau = SINGER_TAU_S
    return a * tau * tau * (h / tau - 1.0 + math.exp(-h / tau))


def predictions(points: list[tuple[float, np.ndarray, np.ndarray]], h: float,
                obstacles=()) -> dict[str, list[tuple[float, np.ndarray]]]:
    """(time predicted for, position) per model, one per received point after the first; ``obstacles``
    (cx, cy, radius, top) in ENU metres, for the obstacle-aware model."""
    out = {m: [] for m in MODELS}
    x = None  # the Kalman filter's state [p(3), v(3)] and covariance, per axis (independent)
    P = None
    for k, (t, p, v) in enumerate(points):
        if x is None:
            x, P = np.concatenate([p, np.zeros(3)]), np.diag([EKF_R] * 3 + [25.0] * 3)
        else:
            dt = t - points[k - 1][0]
            F = np.eye(6)
            F[0:3, 3:6] = dt * np.eye(3)
            Q = EKF_Q * np.block([[dt ** 3 / 3 * np.eye(3), dt ** 2 / 2 * np.eye(3)],
                                  [dt ** 2 / 2 * np.eye(3), dt * np.eye(3)]])
            x, P = F @ x, F @ P @ F.T + Q
            H = np.hstack([np.eye(3), np.zeros((3, 3))])
            S = H @ P @ H.T + EKF_R * np.eye(3)
            K = P @ H.T @ np.linalg.inv(S)
            x, P = x + K @ (p - H @ x), (np.eye(6) - K @ H) @ P
        if k == 0:
            continue
        t0, _, v0 = points[k - 1]
        a = (v - v0) / max(t - t0, 1e-3)
        out["constant_velocity"].append((t + h, p + v * h))
        out["markov"].append((t + h, p + v * h + _markov_offset(a, h)))
        # dynamics: integrate the decaying acceleration with the vehicle's limits, 0.1 s steps
        pp, vv, aa = p.copy(), v.copy(), a.copy()
        n = max(int(round(h / 0.1)), 1)
        dt = h / n
        for _ in range(n):
            ah = np.linalg.norm(aa[0:2])
            if ah > A_MAX:
                aa[0:2] *= A_MAX / ah
            vv = vv + aa * dt
            vh = np.linalg.norm(vv[0:2])
            if vh > V_MAX:
                vv[0:2] *= V_MAX / vh
            pp = pp + vv * dt
            aa = aa * math.exp(-dt / SINGER_TAU_S)
        out["dynamics"].append((t + h, pp))
        out["ekf"].append((t + h, x[0:3] + x[3:6] * h))
        out["obstacle_aware"].append((t + h, deflected(p, v, h, obstacles) if obstacles else p + v * h))
    return out


def evaluate(points, truth_at, obstacles=()) -> dict[str, dict[str, float | None]]:
    """Mean horizontal error [m] per model and horizon; truth_at(t) gives the true position or None."""
    table: dict[str, dict[str, float | None]] = {m: {} for m in MODELS}
    for h in HORIZONS_S:
        for model, preds in predictions(points, h, obstacles).items():
            errs = [float(np.linalg.norm((p - q)[0:2])) for t, p in preds if (q := truth_at(t)) is not None]
            table[model][f"{h:g}s"] = round(float(np.mean(errs)), 3) if errs else None
    return table
