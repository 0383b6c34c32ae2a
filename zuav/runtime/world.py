"""The world around the vehicles, as each runtime sees it: emitters and scheduled faults, turned into
the per-vehicle :class:`~zuav.models.effects.Effects` of every lockstep step.

DESIGN.md §3: an effect between agents takes one step. An emitter's emission during the lockstep
step that starts at t_k reaches the vehicles in the step that starts at t_{k+1}, computed at the
vehicles' true positions at t_{k+1}. The UAV agent does exactly this with the ``air/*`` messages it
received in step k; :class:`BatchWorld` does it in-process, so both runtimes compute the same numbers.
"""

from __future__ import annotations

import numpy as np

from zuav.attacks.emitters import ScheduledEmitter
from zuav.models.effects import Effects
from zuav.models.propagation import Emission, effects_at
from zuav.scenario import Emitter, Scenario


def emission_template(e: Emitter) -> Emission:
    return Emission(emitter=e.id, medium=e.medium, kind=e.kind, pos_enu=tuple(e.pos), eirp_dbm=e.eirp_dbm,
                    center_hz=e.center_hz, bandwidth_hz=e.bandwidth_hz,
                    spoof_pos_offset_enu=tuple(e.spoof_pos_offset_enu),
                    spoof_vel_offset_enu=tuple(e.spoof_vel_offset_enu), spl_1m_db=e.spl_1m_db, freq_hz=e.freq_hz,
                    power_w=e.power_w, divergence_rad=e.divergence_rad, pattern_vel_enu=tuple(e.pattern_vel_enu),
                    radius_m=e.radius_m)


def scenario_emitters(scn: Scenario) -> list[ScheduledEmitter]:
    return [ScheduledEmitter(emission_template(e), e.start_s, e.stop_s) for e in scn.emitters]


def fault_effects(scn: Scenario, ids: list[int], t: float) -> Effects:
    """The scenario's faults that are on at t, for the vehicles ``ids`` (in that order)."""
    eff = Effects.none(len(ids))
    row = {vid: i for i, vid in enumerate(ids)}
    for f in scn.faults:
        if f.vehicle in row and f.start_s <= t < f.stop_s:
            eff.set_fault(f.sensor, row[f.vehicle], f.mode, f.value, f.delay_samples, f.drop_probability)
    return eff


def vehicle_effects(scn: Scenario, ids: list[int], t: float, pos_enu: np.ndarray,
                    emissions: list[Emission]) -> Effects:
    """Everything that reaches the vehicles in the step starting at t: last step's emissions at their
    positions now, and the scenario's faults."""
    base = fault_effects(scn, ids, t) if scn.faults else None
    if not emissions:
        return base if base is not None else Effects.none(len(ids))
    return effects_at(emissions, pos_enu, base)


class BatchWorld:
    """The scenario's emitters and faults stepped in-process alongside a vehicle stack."""

    def __init__(self, scn: Scenario, stack) -> None:
        self.scn = scn
        self.emitters = scenario_emitters(scn)
        self._pending: list[Emission] = []  # emitted in the previous lockstep step
        self.active = bool(scn.emitters or scn.faults)

    def update(self, stack) -> None:
        """At the start of a lockstep step: set the stack's effects, then let the emitters emit."""
        if not self.active:
            return
        t = stack.t
        stack.effects = vehicle_effects(self.scn, stack.ids, t, stack.state[:, 0:3], self._pending)
        self._pending = [e.emission(t) for e in self.emitters]


# -- the air on the bus: emissions to and from their messages ----------------------------------------
def emission_from_message(msg) -> Emission:
    from zuav.bus import messages as m

    if isinstance(msg, m.RfEmission):
        return Emission(emitter=msg.emitter, medium="rf", kind=msg.kind, pos_enu=tuple(msg.pos_enu), active=msg.active,
                        eirp_dbm=msg.eirp_dbm, center_hz=msg.center_hz, bandwidth_hz=msg.bandwidth_hz,
                        spoof_pos_offset_enu=tuple(msg.spoof_pos_offset_enu),
                        spoof_vel_offset_enu=tuple(msg.spoof_vel_offset_enu))
    if isinstance(msg, m.AcousticEmission):
        return Emission(emitter=msg.emitter, medium="acoustic", kind="tone", pos_enu=tuple(msg.pos_enu),
                        active=msg.active, spl_1m_db=msg.spl_1m_db, freq_hz=msg.freq_hz)
    if isinstance(msg, m.OpticalEmission):
        return Emission(emitter=msg.emitter, medium="optical", kind=msg.kind, pos_enu=tuple(msg.pos_enu),
                        active=msg.active, power_w=msg.power_w, divergence_rad=msg.divergence_rad,
                        pattern_vel_enu=tuple(msg.pattern_vel_enu), radius_m=msg.radius_m)
    raise TypeError(f"not an emission message: {type(msg).__name__}")


def message_from_emission(e: Emission, t: float):
    from zuav.bus import messages as m

    common = dict(t=t, emitter=e.emitter, active=e.active, pos_enu=list(e.pos_enu))
    if e.medium == "rf":
        return m.RfEmission(**common, kind=e.kind, eirp_dbm=e.eirp_dbm, center_hz=e.center_hz,
                            bandwidth_hz=e.bandwidth_hz, spoof_pos_offset_enu=list(e.spoof_pos_offset_enu),
                            spoof_vel_offset_enu=list(e.spoof_vel_offset_enu))
    if e.medium == "acoustic":
        return m.AcousticEmission(**common, spl_1m_db=e.spl_1m_db, freq_hz=e.freq_hz)
    return m.OpticalEmission(**common, kind=e.kind, power_w=e.power_w, divergence_rad=e.divergence_rad,
                             pattern_vel_enu=list(e.pattern_vel_enu), radius_m=e.radius_m)
