"""The Remote ID observer agent (``zuav rid-observer``): one ``[[observers]]`` entry of a scenario.

It hears ``air/rid/*`` through its receivers (zuav.remoteid.observer), publishes its tracks on
``rid/<id>/track`` and, at the end of the run, what it reconstructed against the truth on
``rid/<id>/summary`` (which `zuav run` puts in summary.json). Transmissions are processed at the next
lockstep step, when the truth of their time has arrived too.
"""

from __future__ import annotations

import collections
import math
import threading

import numpy as np

from zuav.bus import keys
from zuav.bus import messages as m
from zuav.bus.agent import BusAgent
from zuav.models.frames import GeodeticOrigin
from zuav.remoteid.observer import RidObserver
from zuav.remoteid.predict import evaluate
from zuav.scenario import Scenario, ScenarioError


def _as_cylinder(ob) -> tuple[float, float, float, float]:
    """(cx, cy, radius, top) of the vertical cylinder around a standing obstacle (a box's or a prism's
    footprint inside its circle)."""
    if ob.shape == "prism":
        fp = np.asarray(ob.footprint, float)
        c = fp.mean(axis=0)
        return (ob.center[0] + c[0], ob.center[1] + c[1], float(np.max(np.linalg.norm(fp - c, axis=1))), ob.height_m)
    r = ob.radius_m if ob.shape == "cylinder" else 0.5 * math.hypot(*ob.size_m)
    return (ob.center[0], ob.center[1], r, ob.height_m)


class RidObserverAgent(BusAgent):
    def __init__(self, session, world: str, observer_id: str, scenario: Scenario, **kw) -> None:
        mine = [o for o in scenario.observers if o.id == observer_id]
        if not mine:
            ids = ", ".join(o.id for o in scenario.observers) or "none"
            raise ScenarioError(f"{scenario.source or scenario.name}: observers: no observer with id {observer_id!r} "
                                f"(ids: {ids})")
        super().__init__(session, world, "rid-observer", observer_id, **kw)
        o = scenario.origin
        self.observer = RidObserver(observer_id, mine[0].receivers, GeodeticOrigin(o.lat_deg, o.lon_deg, o.alt_m),
                                    scenario.seed, mine[0].tdoa_sigma_ns)
        self.true_operator = {f"uav-{v.id}": np.asarray(v.start, float) for v in scenario.vehicles}
        # the obstacles it knows, for the obstacle-aware predictor: (cx, cy, radius, top) of the standing
        # cylinders (a box as the cylinder around it; spheres and moving obstacles it does not model)
        self.obstacles = tuple(_as_cylinder(ob) for ob in scenario.obstacles if ob.shape != "sphere" and not ob.path)
        self._lock = threading.Lock()
        self._pending: list[m.RidBroadcast] = []
        self._truth: dict[int, collections.OrderedDict] = {}
        self._truth_s: dict[int, dict[int, np.ndarray]] = {}  # at whole seconds, for the predictions
        self.k_track, self.k_summary = keys.rid(world, observer_id, "track"), keys.rid(world, observer_id, "summary")
        self.subscribe(keys.air_all(world, "rid"), self._on_rid)
        self.subscribe(f"{keys.world(world)}/uav/*/truth", self._on_truth)
        self.start()

    def _on_rid(self, rx) -> None:
        with self._lock:
            self._pending.append(rx.msg)

    def _on_truth(self, rx) -> None:
        with self._lock:
            hist = self._truth.setdefault(rx.msg.id, collections.OrderedDict())
            hist[round(rx.msg.t, 6)] = np.array(rx.msg.pos_enu, float)
            if abs(rx.msg.t - round(rx.msg.t)) < 1e-6:
                self._truth_s.setdefault(rx.msg.id, {})[int(round(rx.msg.t))] = np.array(rx.msg.pos_enu, float)
            while len(hist) > 200:
                hist.popitem(last=False)

    def on_step(self, req: m.StepRequest) -> None:
        if req.phase == "finish":
            self._process(float("inf"))
            uas = self.observer.summary(self.true_operator)
            for entry in uas:  # how well each model predicts a real drone's path from its broadcasts
                em = entry["emitter"]
                if em in self.true_operator:
                    truth = self._truth_s.get(int(em.split("-")[1]), {})
                    track = self.observer.tracks[em].points
                    entry["prediction_error_m"] = evaluate(
                        track, lambda t, truth=truth: truth.get(int(round(t))) if abs(t - round(t)) < 1e-6 else None,
                        self.obstacles)
            self.publish(self.k_summary, m.RidObserverSummary(
                observer=self.observer.name, receivers=len(self.observer.receivers),
                uas=uas,
                detection=self.observer.detection(set(self.true_operator))), req.t)
            return
        if req.phase == "step":
            self._process(req.t)

    def _process(self, t_now: float) -> None:
        with self._lock:
            due = sorted((b for b in self._pending if b.t <= t_now + 1e-9), key=lambda b: (b.t, b.emitter, b.counter))
            self._pending = [b for b in self._pending if b.t > t_now + 1e-9]
        updated = {}
        if due:
            self.observer.check_all(due[-1].t)
        for b in due:
            vid = int(b.emitter.split("-")[1]) if b.emitter.startswith("uav-") and b.emitter[4:].isdigit() else None
            truth = self._truth.get(vid, {}).get(round(b.t, 6)) if vid is not None else None
            track = self.observer.receive(b.t, b.emitter, b.transport, b.tx_power_dbm, b.pos_enu, b.counter,
                                          bytes.fromhex(b.frame_hex), truth)
            if track is not None and track.points:
                updated[track.emitter] = (b.t, track)
        for em, (t, tr) in sorted(updated.items()):
            _, pos, vel = tr.points[-1]
            self.publish(self.k_track, m.RidTrack(
                t=t, observer=self.observer.name, emitter=em, uas_id=tr.uas_id, pos_enu=pos.tolist(),
                vel_enu=vel.tolist(), operator_enu=tr.operator_enu.tolist() if tr.operator_enu is not None else None,
                rssi_dbm=tr.best_rssi, flags=sorted(tr.checks.flags)), t)


def run(args) -> int:
    """``zuav rid-observer`` / ``python -m zuav.agents.rid_observer``."""
    from zuav.runtime.agentproc import serve

    def make(session, world, scn):
        if scn is None:
            raise ScenarioError("zuav rid-observer needs --scenario: the observer is one of its [[observers]]")
        agent = RidObserverAgent(session, world, args.id, scn)
        print(f"{agent.name} joined world {world}", flush=True)
        return agent

    return serve(args, make)


if __name__ == "__main__":
    import sys

    from zuav.runtime.agentproc import agent_main

    sys.exit(agent_main("rid-observer"))
