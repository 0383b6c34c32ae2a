"""The attacker agent: one ``[[attackers]]`` entry of a scenario on the air (``zuav attacker``).

In every lockstep step it looks at its targets' truth (what the UAVs published at the end of the step
before: its tracker's view), asks its strategy (zuav.attacks.attackers.Attacker, the object the batch
runtime steps in-process) what to emit, and publishes that on ``air/<medium>/<id>``; vehicles feel it in
the next step. Its switch listens on ``attack/<id>/control`` (user-controlled activation); its
attack_start / attack_end are events.
"""

from __future__ import annotations

import collections
import threading

import numpy as np

from zuav.attacks.attackers import Attacker, scenario_capture_power_dbm
from zuav.bus import keys
from zuav.bus.agent import BusAgent
from zuav.bus.messages import Event, NetState, RidBroadcast, StepRequest
from zuav.runtime.world import message_from_emission
from zuav.scenario import Scenario, ScenarioError


class AttackerAgent(BusAgent):
    def __init__(self, session, world: str, attacker_id: str, scenario: Scenario, kind: str | None = None,
                 role: str = "attacker", **kw) -> None:
        mine = [a for a in scenario.attackers if a.id == attacker_id]
        where = scenario.source or scenario.name
        if not mine:
            ids = ", ".join(a.id for a in scenario.attackers) or "none"
            raise ScenarioError(f"{where}: attackers: no attacker with id {attacker_id!r} (ids: {ids})")
        spec = mine[0]
        if kind is not None and spec.kind != kind:
            raise ScenarioError(f"{where}: attackers: {attacker_id!r} is of kind {spec.kind!r}, not {kind!r}")
        super().__init__(session, world, role, attacker_id, **kw)
        self.step_dt = 1.0 / scenario.timing.autopilot_hz
        self.attacker = Attacker(spec, scenario.seed, self.step_dt, [v.id for v in scenario.vehicles],
                                 scenario_capture_power_dbm(scenario))
        self.link = None
        self._lock = threading.Lock()  # before any subscription: handlers may run at once
        if spec.kind == "mavlink":
            self._setup_link(scenario, spec)
        elif spec.kind == "net-inject":  # forged inter-UAV broadcasts from its own radio (zuav.models.swarm)
            self.key = keys.net(world, attacker_id, "all")
        else:
            self.key = keys.air(world, self.attacker.medium, attacker_id)
        self.ghosts = None
        if spec.kind == "rid-spoof":
            from zuav.attacks.rid_spoof import GhostFleet
            from zuav.models.frames import GeodeticOrigin

            o = scenario.origin
            self.ghosts = GhostFleet(attacker_id, spec.ghosts, spec.target_enu, spec.radius_m, spec.speed_m_s,
                                     spec.ghost_motion, spec.ghost_ids, spec.rid_transport,
                                     GeodeticOrigin(o.lat_deg, o.lon_deg, o.alt_m), scenario.seed,
                                     spec.clone_of or None, source=spec.targets[0] if spec.targets else None,
                                     delay_s=spec.delay_s, offsets=spec.ghost_offsets_enu or None)
            self._ghost_counter: dict[str, int] = {}
            self._physics_per_step = round(self.step_dt * scenario.timing.physics_hz)
            self._steps = 0
        self.k_event = keys.event(world, self.name)
        # the last few truth samples per vehicle: a UAV may publish its next step's truth before this
        # agent reads the one it needs
        self._truth: dict[int, collections.deque[tuple[float, np.ndarray, np.ndarray]]] = {}
        self._switches: collections.deque[bool] = collections.deque()
        self._events_sent = 0
        for vid in self.attacker.targets:
            self.subscribe(keys.truth(world, vid), self._on_truth)
        self.user_switch = bool(spec.activation.user)
        self.subscribe(keys.attack_control(world, attacker_id), self._on_control)
        self.start()

    def _setup_link(self, scenario: Scenario, spec) -> None:
        """A MAVLink attacker (zuav.attacks.mavlink) on its targets' radio links."""
        from zuav.agents.ground_link import link_params
        from zuav.attacks.mavlink import LinkAttack
        from zuav.models.frames import GeodeticOrigin

        if not scenario.mavlink.enabled:
            raise ScenarioError(f"{scenario.source or scenario.name}: attackers: {spec.id!r} attacks MAVLink links, "
                                "but [mavlink] enabled is false")
        o = scenario.origin
        origin = GeodeticOrigin(o.lat_deg, o.lon_deg, o.alt_m)

        def to_geodetic(p):
            lat, lon, alt = origin.enu_to_geodetic(np.array([p], float))
            return float(lat[0]), float(lon[0]), float(alt[0])

        rng = np.random.default_rng([scenario.seed, 0x6D61766C, sum(map(ord, spec.id))])  # "mavl"
        self.link = LinkAttack(spec, link_params(scenario), to_geodetic, rng)
        self.truth_home = {v.id: to_geodetic(v.start) for v in scenario.vehicles}
        self._heard: collections.deque = collections.deque(maxlen=100_000)
        self.ground = np.asarray(scenario.mavlink.ground_pos, float)
        self.k_rf = keys.air(self.world, "rf", spec.id)  # mitm: the relay's own transmissions
        for vid in self.attacker.targets:
            self.subscribe(keys.mavlink(self.world, vid, "down"), self._on_link_frame)
            self.subscribe(keys.mavlink(self.world, vid, "up"), self._on_link_frame)
            if spec.mavlink_attack == "mitm":
                self.subscribe(keys.mavlink(self.world, vid, "air"), self._on_link_frame)

    def _on_link_frame(self, rx) -> None:
        info = keys.parse(rx.key)
        with self._lock:
            self._heard.append((rx.key, rx.stamp.seq if rx.stamp else 0, int(info.rest[0]), info.rest[-1], rx.payload,
                                rx.stamp.t_ns * 1e-9 if rx.stamp else 0.0))

    def _link_step(self, req: StepRequest, seen) -> None:
        la, a = self.link, self.attacker
        own = a.position(req.t)
        ids = [v for v in a.targets if v in seen]
        pos = np.array([seen[v][0] for v in ids], float).reshape(-1, 3)
        on = a.activation.evaluate(req.t, own, pos)
        if on != a.active:
            a.events.append((req.t, "attack_start" if on else "attack_end",
                             f"{self.name} (mavlink {a.spec.mavlink_attack})"))
        a.active = on
        mitm = a.spec.mavlink_attack == "mitm"
        relayed: list[tuple[int, bytes]] = []
        with self._lock:  # frames sent before this step, in key and sequence order (whatever the delivery
            # order; a vehicle may already have published its next step's frames: they wait)
            ready = [h for h in self._heard if h[5] <= req.t + 1e-9]
            later = [h for h in self._heard if h[5] > req.t + 1e-9]
            self._heard.clear()
            self._heard.extend(later)
        heard = sorted(ready, key=lambda h: (h[0], h[1]))
        for _key, _seq, vid, direction, frame, t in heard:
            if direction == "air":  # the ground station transmitting: heard if it reaches the relay
                if mitm and on:
                    relayed += [(vid, f) for f in la.relay(frame, la.reaches(self.ground, own, len(frame)))]
                continue
            where = seen.get(vid, (None,))[0]
            reach = where is not None and la.reaches(where, own, len(frame))
            if direction == "down":
                la.hear_down(vid, frame, t, reach)
            elif not mitm:
                la.hear_up(vid, frame, reach)
        if mitm:  # the relay's carrier on the link's band: what captures the vehicle's receiver
            from zuav.models.propagation import Emission

            c = la.link
            self.publish(self.k_rf, message_from_emission(Emission(
                emitter=a.spec.id, medium="rf", kind="noise_jammer", pos_enu=tuple(float(x) for x in own), active=on,
                eirp_dbm=a.spec.eirp_dbm, center_hz=c.center_hz, bandwidth_hz=c.bandwidth_hz), req.t),
                req.t)
            for vid, frame in relayed:
                if vid in seen and la.reaches(own, seen[vid][0], len(frame)):
                    la.sent += 1
                    la.delivered += 1
                    self.publish_raw(keys.mavlink_radio(self.world, vid, a.spec.id), frame, "application/mavlink2", req.t)
        for vid in ids:
            for frame in la.frames(req.t, on, vid, self.step_dt):
                la.sent += 1
                if la.reaches(own, seen[vid][0], len(frame)):
                    la.delivered += 1
                    self.publish_raw(keys.mavlink_radio(self.world, vid, a.spec.id), frame, "application/mavlink2", req.t)

    def _on_truth(self, rx) -> None:
        msg = rx.msg
        with self._lock:
            self._truth.setdefault(msg.id, collections.deque(maxlen=4)).append(
                (msg.t, np.array(msg.pos_enu, float), np.array(msg.vel_enu, float)))

    def _on_control(self, rx) -> None:
        if not self.user_switch:
            self.rejections.reject(rx.key, "this attacker's activation is not user-switchable (activation.user = false)")
            return
        self._switches.append(bool(rx.msg.enabled))

    def on_step(self, req: StepRequest) -> None:
        if req.phase == "finish" and self.link is not None:
            la = self.link
            self.publish(self.k_event, Event(t=req.t, source=self.name, kind="link_attack", detail=(
                f"{self.attacker.spec.mavlink_attack}: {la.sent} frames sent, {la.delivered} reached their "
                f"targets, {la.rewritten} rewritten; eavesdropped: {la.report(self.truth_home)}")[:500]), req.t)
            return
        if req.phase != "step":
            return
        while self._switches:
            self.attacker.set_user(self._switches.popleft())
        seen = {}
        with self._lock:  # the truth at the step's start (published at the end of the step before)
            for vid, history in self._truth.items():
                before = [h for h in history if h[0] <= req.t + 1e-9]
                if before:
                    _, p, v = max(before, key=lambda h: h[0])
                    seen[vid] = (p, v)
        if self.link is not None:
            self._link_step(req, seen)
        elif self.ghosts is not None:
            self._ghost_step(req.t, seen)
        elif self.attacker.kind == "net-inject":
            got = self.attacker.net_packet(req.t, seen)
            if got is not None:
                claimed, p, v = got
                self.publish(self.key, NetState(t=req.t, sender=claimed, pos_enu=[float(x) for x in p],
                                                vel_enu=[float(x) for x in v],
                                                tx_pos_enu=[float(x) for x in self.attacker.position(req.t)],
                                                tx_eirp_dbm=float(self.attacker.spec.eirp_dbm)), req.t)
        else:
            emission = self.attacker.emission(req.t, seen)
            self.publish(self.key, message_from_emission(emission, req.t), req.t)
        for t, kind, detail in self.attacker.events[self._events_sent:]:
            self.publish(self.k_event, Event(t=t, source=self.name, kind=kind, detail=detail), req.t)
        self._events_sent = len(self.attacker.events)


    def _ghost_step(self, t: float, seen) -> None:
        """Move the ghosts; at whole seconds, broadcast every ghost's frames from the emitter's position."""
        on = self.attacker.activation.evaluate(t, self.attacker.position(t), np.zeros((0, 3)))
        if on != self.attacker.active:
            self.attacker.events.append((t, "attack_start" if on else "attack_end", f"{self.name} (rid-spoof)"))
        self.attacker.active = on
        observed = None
        if self.ghosts.motion == "replay":  # the real track through the attacker's tracker (its noise)
            ids, pos, vel = self.attacker._seen(t, seen)
            observed = {v: (pos[k], vel[k]) for k, v in enumerate(ids)}
        self.ghosts.step(self.step_dt, observed)
        whole = abs(t - round(t)) < 1e-6
        if not (on and whole):
            return
        pos = [float(x) for x in self.attacker.position(t)]
        for sender, b, frame in self.ghosts.frames(t):
            n = self._ghost_counter[sender] = (self._ghost_counter.get(sender, 0) + 1) % 256
            self.publish(keys.air(self.world, "rid", sender), RidBroadcast(
                t=t, emitter=sender, transport=b.transport, tx_power_dbm=self.attacker.spec.eirp_dbm, pos_enu=pos,
                counter=n, frame_hex=frame.hex()), t)


def run(args, role: str = "attacker") -> int:
    """``zuav attacker`` / ``zuav jammer`` / ``python -m zuav.agents.attacker``."""
    from zuav.runtime.agentproc import serve

    def make(session, world, scn):
        if scn is None:
            raise ScenarioError(f"zuav {role} needs --scenario: the attacker is one of its [[attackers]]")
        kind = "jammer" if role == "jammer" else args.kind
        agent = AttackerAgent(session, world, args.id, scn, kind=kind, role=role)
        print(f"{agent.name} joined world {world}", flush=True)
        return agent

    return serve(args, make)


if __name__ == "__main__":
    import sys

    from zuav.runtime.agentproc import agent_main

    sys.exit(agent_main("attacker"))
