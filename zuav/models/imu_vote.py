"""Choosing between two IMUs of different makes (redundancy against acoustic injection, which hits
one gyro's resonance and not the other's; attacks-remoteid.md §2.6).

PX4 runs an EKF per IMU and picks by their error scores; with two IMUs feeding one filter, zuav votes
[D]: when the two gyros disagree by more than EKF2_SEL_IMU_RAT (7 deg/s, PX4 params_selector.yaml) for
DISAGREE_S (a leaky timer, as the tone makes the difference cross the threshold on and off), the filter
takes the IMU whose gyro is quieter — the smaller running mean of its sample-to-sample change, an
injected tone being far rougher than flight. An IMU that delivers nothing is replaced by the other.
"""

from __future__ import annotations

import math

import numpy as np

SEL_IMU_RATE_RAD_S = math.radians(7.0)  # PX4 EKF2_SEL_IMU_RAT
DISAGREE_S = 0.02  # [D] disagreement held this long (leaky) before the vote: 5 samples at 250 Hz (an injected
#   tone integrates into attitude error fast; PX4 switches on its error scores within tens of milliseconds)
SWITCH_RATIO = 0.5  # [D] hysteresis: change IMUs only to one at most half as rough
ROUGHNESS_TAU_S = 1.0  # [D] time constant of the running roughness


class ImuSelector:
    def __init__(self, enabled: np.ndarray) -> None:
        n = enabled.shape[0]
        self.enabled = enabled.copy()
        self.selected = np.zeros(n, dtype=np.int64)  # 0: the first IMU, 1: the second
        self.roughness = np.zeros((n, 2))
        self._last = np.zeros((n, 2, 3))
        self._disagree = np.zeros(n)
        self.switches: list[tuple[int, int, str]] = []  # (vehicle, new IMU, why) since last read
        self.disagreeing = np.zeros(n, dtype=bool)  # the vote was called for (a detector's alarm)

    def choose(self, dt: float, a, b) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(gyro, accel, present) of the IMU each vehicle uses now, from readings a (imu) and b (imu2)."""
        g = np.stack([a.gyro, b.gyro], axis=1)
        k = dt / ROUGHNESS_TAU_S
        step = ((g - self._last) ** 2).sum(axis=2)
        self.roughness += k * (step - self.roughness)
        self._last = g
        differ = np.linalg.norm(a.gyro - b.gyro, axis=1) > SEL_IMU_RATE_RAD_S
        self._disagree = np.where(differ, self._disagree + dt, np.maximum(self._disagree - dt, 0.0))
        vote = self.enabled & (self._disagree >= DISAGREE_S)
        self.disagreeing = vote
        rows = np.arange(self.selected.size)
        current, other = self.roughness[rows, self.selected], self.roughness[rows, 1 - self.selected]
        want = np.where(vote & (other < SWITCH_RATIO * current), 1 - self.selected, self.selected)
        present = np.stack([a.present, b.present], axis=1)
        dead = ~present[rows, want] & present[rows, 1 - want] & self.enabled
        want = np.where(dead, 1 - want, want)
        for i in np.flatnonzero(want != self.selected):
            why = "no data" if dead[i] else "gyros disagree; the other is quieter"
            self.switches.append((int(i), int(want[i]), why))
        self.selected = want
        two = want == 1
        gyro = np.where(two[:, None], b.gyro, a.gyro)
        accel = np.where(two[:, None], b.accel, a.accel)
        return gyro, accel, np.where(two, b.present, a.present)
