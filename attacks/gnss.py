"""GNSS spoofing strategies: how the offset a spoofer encodes evolves from the attack's onset.

The offset δ is what the counterfeit adds to the victim's true position (x̂ = x + δ). A vehicle that
holds a position on GNSS then moves to x = x_ref − δ: *opposite* to the offset (Kerns et al., J. Field
Robotics 2014; Noh et al., "Tractor Beam", ACM TOPS 2019; ../shared/reference/attacks-remoteid.md §1.2).

* ``step``: δ = offset at once (overt: the EKF's 5σ gate rejects it for 7 s, then resets onto it).
* ``ramp`` (drag-off): δ grows along the offset's direction with |δ̈| ≤ accel and |δ̇| ≤ speed, braking
  so it stops at |offset|. Keeping the acceleration far below EKF2_ABL_LIM (0.4 m/s²) keeps the IMU
  from seeing it (ibid. §1.3): the covert attack.
* ``track`` (closed loop, track-to-target): the spoofer watches its victim (through its tracker) and
  steers δ so that the victim's *true* position follows a straight path from where it was at onset to
  ``target`` at ``speed``, δ's rate and acceleration capped as for ``ramp``.

With ``consistent_velocity`` the counterfeit's velocity offset is δ̇ (position and velocity agree);
otherwise it is zero. ``meacon`` (replay of the authentic signal received elsewhere) has no offset:
the victims report the replaying antenna's position (zuav.attacks.attackers).
"""

from __future__ import annotations

import numpy as np

TRACK_GAIN_PER_S = 0.5  # [D] track: the offset's rate asked for per metre of path error (a 2 s time constant)


class SpoofProfile:
    """The offset state of one spoofer (reset when the attack stops)."""

    def __init__(self, strategy: str, offset_enu, speed: float, accel: float, target_enu, consistent: bool) -> None:
        self.strategy = strategy
        self.offset = np.asarray(offset_enu, float)
        self.speed = float(speed)
        self.accel = float(accel)
        self.target = np.asarray(target_enu, float)
        self.consistent = consistent
        self.reset()

    def reset(self) -> None:
        self.delta = np.zeros(3)
        self.rate = np.zeros(3)
        self._s = 0.0  # ramp: distance along the direction
        self._s_dot = 0.0
        self._start: np.ndarray | None = None  # track: the victim's position at onset
        self._t0 = 0.0

    @property
    def velocity_offset(self) -> np.ndarray:
        return self.rate if self.consistent else np.zeros(3)

    def advance(self, t: float, dt: float, onset: bool, victim_pos: np.ndarray | None) -> None:
        """Advance δ by one step of length dt (onset: the first active step)."""
        if self.strategy == "step":
            self.delta = self.offset.copy()
        elif self.strategy == "ramp":
            self._ramp(dt)
        elif self.strategy == "track":
            if victim_pos is None:
                return  # nothing observed: hold the offset
            if onset or self._start is None:
                self._start, self._t0 = victim_pos.copy(), t
            self._track(t, dt, victim_pos)

    def _ramp(self, dt: float) -> None:
        limit = float(np.linalg.norm(self.offset))
        u = self.offset / limit
        braking = self._s_dot * self._s_dot / (2.0 * self.accel)
        if limit - self._s <= braking:
            s_dot = max(self._s_dot - self.accel * dt, 0.0)
        else:
            s_dot = min(self._s_dot + self.accel * dt, self.speed)
        s = min(self._s + 0.5 * (self._s_dot + s_dot) * dt, limit)
        self._s, self._s_dot = s, (s_dot if s < limit else 0.0)
        self.delta = s * u
        self.rate = self._s_dot * u

    def _track(self, t: float, dt: float, victim_pos: np.ndarray) -> None:
        to_target = self.target - self._start
        dist = float(np.linalg.norm(to_target))
        along = min(self.speed * (t - self._t0), dist)
        desired = self._start + (to_target / dist * along if dist > 0 else 0.0)
        error = victim_pos - desired  # the victim is here, should be there: add the difference to δ
        want = TRACK_GAIN_PER_S * error
        n = float(np.linalg.norm(want))
        if n > self.speed:
            want *= self.speed / n
        change = want - self.rate
        n = float(np.linalg.norm(change))
        if n > self.accel * dt:
            change *= self.accel * dt / n
        new_rate = self.rate + change
        self.delta = self.delta + 0.5 * (self.rate + new_rate) * dt
        self.rate = new_rate

