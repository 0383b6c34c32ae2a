"""The world around the vehicles, as each runtime sees it: emitters and scheduled faults, turned into
the per-vehicle :class:`~zuav.models.effects.Effects` of every lockstep step.

DESIGN.md §3: an effect between agents takes one step. An emitter's emission during the lockstep
step that starts at t_k reaches the vehicles in the step that starts at t_{k+1}, computed at the
vehicles' true positions at t_{k+1}. The UAV agent does exactly this with the ``air/*`` messages it
received in step k; :class:`BatchWorld` does it in-process, so both runtimes compute the same numbers.
"""

from __future__ import annotations

import dataclasses
import functools

import msgspec
import numpy as np

from zuav.attacks.attackers import Attacker, scenario_attackers
from zuav.attacks.emitters import ScheduledEmitter
from zuav.models.effects import Effects
from zuav.models.propagation import Atmosphere, Emission, RfChannel, effects_at
from zuav.models.swarm import Forged
from zuav.scenario import Emitter, Scenario


_EMISSION_FIELDS = {f.name for f in dataclasses.fields(Emission)}


def _emission(medium: str, values: dict) -> Emission:
    """An Emission from same-named fields (lists become tuples; fields Emission lacks are dropped)."""
    kw = {k: tuple(v) if isinstance(v, list) else v for k, v in values.items() if k in _EMISSION_FIELDS}
    kw.setdefault("kind", "tone")
    return Emission(medium=medium, **kw)


def emission_template(e: Emitter) -> Emission:
    values = msgspec.structs.asdict(e)
    values["emitter"], values["pos_enu"] = values.pop("id"), values.pop("pos")
    values.pop("medium")
    return _emission(e.medium, values)


def scenario_emitters(scn: Scenario) -> list[ScheduledEmitter]:
    return [ScheduledEmitter(emission_template(e), e.start_s, e.stop_s) for e in scn.emitters]


def fault_effects(scn: Scenario, ids: list[int], t: float) -> Effects:
    """The scenario's faults that are on at t, for the vehicles ``ids`` (in that order)."""
    eff = Effects.none(len(ids))
    row = {vid: i for i, vid in enumerate(ids)}
    for f in scn.faults:
        if f.vehicle in row and f.start_s <= t < f.stop_s:
            eff.set_fault(f.sensor, row[f.vehicle], f.mode, f.value, f.delay_samples, f.drop_probability,
                          f.every_samples)
    return eff


def atmosphere_of(scn: Scenario) -> Atmosphere:
    a = scn.atmosphere
    return Atmosphere(a.temperature_c, a.humidity_pct, a.pressure_kpa, a.sound_absorption)


def vehicle_effects(scn: Scenario, ids: list[int], t: float, pos_enu: np.ndarray,
                    emissions: list[Emission]) -> Effects | None:
    """Everything that reaches the vehicles in the step starting at t: last step's emissions at their
    positions now, and the scenario's faults (None: nothing does)."""
    base = fault_effects(scn, ids, t) if scn.faults else None
    if not emissions:
        return base
    return effects_at(emissions, pos_enu, base, ids, atmosphere_of(scn), rf_channel_of(scn))


def rf_channel_of(scn: Scenario) -> RfChannel:
    return _rf_channel(scn.sensors.gnss_antenna, scn.atmosphere.rf_propagation, scn.sensors.gnss_receiver,
                       scn.sensors.gnss_capture)


@functools.lru_cache(maxsize=64)
def _rf_channel(antenna: str, propagation: str, receiver: str, capture: str) -> RfChannel:
    from zuav.models.sensors.gnss import capture_power_dbm, receiver_params

    p = dataclasses.replace(receiver_params(receiver), capture=capture)
    return RfChannel(antenna, propagation, capture_power_dbm(p))


def observed_truth(stack) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """What attackers see of the vehicles at the start of a step: their true positions and velocities."""
    st = stack.state
    return {int(vid): (st[i, 0:3].copy(), st[i, 6:9].copy()) for i, vid in enumerate(stack.ids)}


class BatchWorld:
    """The scenario's emitters, attackers and faults stepped in-process alongside a vehicle stack."""

    def __init__(self, scn: Scenario, stack) -> None:
        self.scn = scn
        self.emitters = scenario_emitters(scn)
        # Remote ID ghosts act on observers and MAVLink attackers on the radio links, which only the
        # distributed runtime runs
        every = scenario_attackers(scn, 1.0 / scn.timing.autopilot_hz)
        self.attackers: list[Attacker] = [a for a in every if a.kind not in ("rid-spoof", "mavlink", "net-inject")]
        # forged inter-UAV broadcasts: sent in one step, judged by the receivers at the next boundary
        self.injectors = [a for a in every if a.kind == "net-inject"]
        self.injected: list = []  # zuav.models.swarm.Forged sent in the step starting now
        self.injected_before: list = []  # ... and in the step before: what the receivers judge now
        self._pending: list[Emission] = []  # emitted in the previous lockstep step
        self.in_effect: list[Emission] = []  # what reaches the vehicles over the current step (the inter-UAV
        #   channel's jamming: zuav.models.swarm)
        self.active = bool(scn.emitters or scn.faults or scn.attackers)

    def events(self) -> list[tuple[str, tuple[float, str, str]]]:
        """(attacker, (t, kind, detail)) of every attacker's attack_start / attack_end so far."""
        return [(a.name, ev) for a in self.attackers + self.injectors for ev in a.events]

    def update(self, stack) -> None:
        """At the start of a lockstep step: set the stack's effects, then let emitters and attackers emit."""
        if not self.active:
            return
        t = stack.t
        self.in_effect = self._pending
        self.injected_before = self.injected
        eff = vehicle_effects(self.scn, stack.ids, t, stack.state[:, 0:3], self._pending)
        stack.effects = eff if eff is not None else stack.clean_effects
        self._pending = [e.emission(t) for e in self.emitters]
        if self.attackers or self.injectors:
            seen = observed_truth(stack)
            self._pending += [a.emission(t, seen) for a in self.attackers]
            self.injected = forged_packets(self.injectors, t, seen)


def forged_packets(injectors, t: float, seen) -> list:
    """What net injectors send in the step starting at t (zuav.models.swarm.Forged each)."""
    out = []
    for a in injectors:
        got = a.net_packet(t, seen)
        if got is not None:
            claimed, p, v = got
            out.append(Forged(a.name, t, claimed, p, v, a.position(t), a.spec.eirp_dbm))
    return out


# -- the air on the bus: emissions to and from their messages (fields share their names) -------------
def _air_messages() -> dict[str, type]:
    from zuav.bus import messages as m

    return {"rf": m.RfEmission, "acoustic": m.AcousticEmission, "optical": m.OpticalEmission,
            "magnetic": m.MagneticEmission}


def emissions_before(air: dict, t: float, ttl_s: float) -> list[Emission]:
    """Per emitter, its latest emission sent before t and no older than ttl_s: in lockstep the one of the
    step before (an emitter may already have published its next one), in real time the latest.
    ``air`` maps an emitter's key to its last few (t, Emission)."""
    out = []
    for history in air.values():
        before = [(te, e) for te, e in history if t - ttl_s <= te < t - 1e-9]
        if before:
            out.append(max(before, key=lambda x: x[0])[1])
    return out


def emission_from_message(msg) -> Emission:
    for medium, cls in _air_messages().items():
        if isinstance(msg, cls):
            return _emission(medium, msgspec.structs.asdict(msg))
    raise TypeError(f"not an emission message: {type(msg).__name__}")


def _plain(v):
    """Tuples to lists and NumPy scalars to Python numbers, all the way down (what the codec takes)."""
    if isinstance(v, (tuple, list)):
        return [_plain(x) for x in v]
    if isinstance(v, np.generic):
        return v.item()
    return v


def message_from_emission(e: Emission, t: float):
    cls = _air_messages()[e.medium]
    kw = {f: _plain(getattr(e, f)) for f in cls.__struct_fields__ if f != "t"}
    return cls(t=t, **kw)
