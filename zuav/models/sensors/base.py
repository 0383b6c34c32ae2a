"""The shape every sensor shares (DESIGN.md §6, STYLE.md "Drake's declared ports").

A sensor declares its ``name`` and ``rate_hz`` (None: every physics step) and measures N vehicles
from the :class:`Truth` *and* the :class:`~zuav.models.effects.Effects` that reach it, returning a
typed reading whose ``present`` mask says which vehicles delivered a sample. The vehicle stack holds
its sensors in a table (zuav.runtime.stack.SENSOR_TABLE): adding a sensor is one model file, one
table entry and one bus message type.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from zuav.models.effects import Effects


@dataclass
class Truth:
    """The true state of N vehicles at the start of a physics step, as sensors see it."""

    t: float  # s
    dt: float  # s, the physics step
    pos_enu: np.ndarray  # (N, 3) m
    vel_enu: np.ndarray  # (N, 3) m/s
    rotation: np.ndarray  # (N, 3, 3) body FLU to world ENU
    mean_rates_flu: np.ndarray  # (N, 3) rad/s, body rates averaged over the last step
    specific_force_flu: np.ndarray  # (N, 3) m/s^2, over the last step


class Sensor(Protocol):
    name: str
    rate_hz: float | None

    def measure(self, truth: Truth, effects: Effects): ...
