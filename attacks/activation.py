"""When an attacker is on: time windows, location (a target inside a region or within range), the
user's switch, their combinations, and intermittent duty cycles.

One :class:`Activation` per attacker, evaluated once per lockstep step on what the attacker knows:
the time, its own position, the positions it observes of its targets, and the user's switch (the
scenario's script plus live ``attack/<id>/control`` messages in a distributed world).
"""

from __future__ import annotations

import numpy as np

from zuav.scenario import Activation as ActivationSpec
from zuav.scenario import Region


def inside_region(region: Region, pos: np.ndarray) -> np.ndarray:
    """Which of the positions (M, 3) lie inside the region (circle or polygon, with its altitudes)."""
    pos = np.atleast_2d(pos)
    x, y, z = pos[:, 0], pos[:, 1], pos[:, 2]
    alt_ok = (z >= region.min_alt_m) & (z <= region.max_alt_m)
    if region.center:
        return alt_ok & (np.hypot(x - region.center[0], y - region.center[1]) <= region.radius_m)
    poly = np.asarray(region.polygon, float)
    inside = np.zeros(pos.shape[0], dtype=bool)
    j = len(poly) - 1
    for i in range(len(poly)):  # even-odd rule (crossings of a ray toward +x)
        xi, yi = poly[i]
        xj, yj = poly[j]
        crosses = (yi > y) != (yj > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            x_cross = (xj - xi) * (y - yi) / (yj - yi) + xi
        inside ^= crosses & (x < x_cross)
        j = i
    return alt_ok & inside


class Activation:
    def __init__(self, spec: ActivationSpec) -> None:
        self.spec = spec
        self.user_on = spec.enabled
        self._script = sorted((float(t), bool(on)) for t, on in spec.script)
        self._next = 0

    def set_user(self, on: bool) -> None:
        """The user's switch (a live control message), from the next evaluation on."""
        self.user_on = bool(on)

    def evaluate(self, t: float, own_pos: np.ndarray, target_pos: np.ndarray) -> bool:
        s = self.spec
        while self._next < len(self._script) and self._script[self._next][0] <= t:
            self.user_on = self._script[self._next][1]
            self._next += 1
        conditions = []
        if s.windows:
            conditions.append(any(a <= t < b for a, b in s.windows))
        if s.region is not None:
            conditions.append(bool(target_pos.size and inside_region(s.region, target_pos).any()))
        if s.within_m > 0:
            d = np.linalg.norm(np.atleast_2d(target_pos) - own_pos, axis=1) if target_pos.size else np.array([])
            conditions.append(bool((d <= s.within_m).any()))
        if s.user:
            conditions.append(self.user_on)
        on = True if not conditions else (all(conditions) if s.combine == "all" else any(conditions))
        if on and s.duty_period_s > 0:
            on = (t % s.duty_period_s) < s.duty_on_s
        return on
