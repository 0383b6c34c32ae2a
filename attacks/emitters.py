"""Emitters switched on by a schedule: the simplest attack strategy (time-based activation).

A :class:`ScheduledEmitter` is on during ``[start_s, stop_s)`` and emits a fixed
:class:`~zuav.models.propagation.Emission`. The emitter agent publishes its emission on ``air/*`` in
every step; the batch runtime calls the same object in-process. Location-based and closed-loop
strategies come as further classes with the same ``emission(t)`` method.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from zuav.models.propagation import Emission


@dataclass(frozen=True)
class ScheduledEmitter:
    template: Emission
    start_s: float = 0.0
    stop_s: float = float("inf")

    @property
    def name(self) -> str:
        return self.template.emitter

    def emission(self, t: float) -> Emission:
        """What the emitter puts on the air during the step that starts at t."""
        return dataclasses.replace(self.template, active=self.start_s <= t < self.stop_s)
