"""The ground link: the far end of every vehicle's telemetry radio (zuav.mavlink.link), exposed on the
ports PX4 SITL uses, so MAVSDK, QGroundControl, MAVProxy and pymavlink scripts attach to a running
world as they attach to PX4.

Per vehicle instance i (its position in [[vehicles]]): frames from the vehicle (``uav/<id>/mavlink/down``)
go through the link model to UDP ``host:api_port+i`` (MAVSDK's ``udpin://…:14540``), to UDP
``host:gcs_port`` (QGroundControl, MAVProxy on 14550) and to the clients of TCP ``host:tcp_port+i``;
whatever those clients send back goes through the link model to ``uav/<id>/mavlink/up``. The link's
range, loss, latency, capacity and jamming (in-band emitters on ``air/rf``) are computed every step,
from the vehicles' truth and the ground antenna's position.
"""

from __future__ import annotations

import collections
import heapq
import itertools
import selectors
import socket
import threading

import numpy as np

from zuav.bus import keys
from zuav.bus.agent import BusAgent
from zuav.mavlink.link import Direction, LinkParams, sinr_db
from zuav.mavlink.wire import StreamFramer, frame_is_valid
from zuav.runtime.world import emission_from_message, emissions_before
from zuav.scenario import BAND_HZ, Scenario

MAVLINK_ENCODING = "application/mavlink2"
EMISSION_TTL_S = 1.0
MAX_DATAGRAM = 65535


def link_params(scn: Scenario) -> LinkParams:
    ln = scn.mavlink.link
    center, _ = BAND_HZ[ln.band]
    return LinkParams(center_hz=center, bitrate_bps=ln.bitrate_bps, bandwidth_hz=ln.bitrate_bps,
                      tx_power_dbm=ln.tx_power_dbm, extra_loss=ln.extra_loss, base_latency_s=ln.base_latency_s)


class _Port:
    """One vehicle's sockets: UDP to the API port, UDP to the GCS port, a TCP server."""

    def __init__(self, vid: int, host: str, api: int, gcs: int, tcp: int | None) -> None:
        self.vid = vid
        self.api_addr = (host, api)
        self.gcs_addr = (host, gcs)
        self.udp_api = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.udp_api.bind((host, 0))
        self.udp_gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.udp_gcs.bind((host, 0))
        for s in (self.udp_api, self.udp_gcs):
            s.setblocking(False)
        self.tcp = None
        self.tcp_clients: list[socket.socket] = []
        if tcp:
            self.tcp = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self.tcp.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.tcp.bind((host, tcp))
            self.tcp.listen(4)
            self.tcp.setblocking(False)
        self.lock = threading.Lock()

    def send(self, frame: bytes) -> None:
        for sock, addr in ((self.udp_api, self.api_addr), (self.udp_gcs, self.gcs_addr)):
            try:
                sock.sendto(frame, addr)
            except OSError:  # nobody listening yet (ICMP port unreachable) or a full buffer: a lost frame
                pass
        with self.lock:
            for c in list(self.tcp_clients):
                try:
                    c.sendall(frame)
                except OSError:
                    # the client is gone (reset, or too slow to keep up): stop sending to it, and shut it down
                    # so the socket reader sees the end and closes it. Closing it here, while the reader's
                    # selector still holds it, freed its descriptor for the next connection to reuse, whose
                    # registration then failed and ended the reader: every uplink of the world went dead
                    self.tcp_clients.remove(c)
                    try:
                        c.shutdown(socket.SHUT_RDWR)
                    except OSError:
                        pass

    def close(self) -> None:
        for s in [self.udp_api, self.udp_gcs, self.tcp, *self.tcp_clients]:
            if s is not None:
                s.close()


class GroundLinkAgent(BusAgent):
    def __init__(self, session, world: str, scenario: Scenario, **kw) -> None:
        super().__init__(session, world, "ground-link", "0", **kw)
        mv = scenario.mavlink
        self.step_dt = 1.0 / scenario.timing.autopilot_hz
        self.params = link_params(scenario)
        self.ground = np.asarray(mv.ground_pos, float)
        self.gcs_heartbeat = mv.gcs_heartbeat
        # a man in the middle hears the ground station's frames where it is, not where the vehicle is:
        # with one in the world, every uplink frame is also published as transmitted
        self.publish_air = any(a.kind == "mavlink" and a.mavlink_attack == "mitm" for a in scenario.attackers)
        self._gcs_wire = None
        if mv.gcs_heartbeat:
            from zuav.mavlink.wire import Wire

            self._gcs_wire = Wire(255, 190)  # QGroundControl's ids
        self.ports: dict[int, _Port] = {}
        self.down: dict[int, Direction] = {}
        self.up: dict[int, Direction] = {}
        self.pos: dict[int, np.ndarray] = {}
        for i, v in enumerate(scenario.vehicles):
            try:
                self.ports[v.id] = _Port(v.id, mv.host, mv.api_port + i, mv.gcs_port,
                                         mv.tcp_port + i if mv.tcp_port else None)
            except OSError as e:
                for p in self.ports.values():
                    p.close()
                from zuav.scenario import ScenarioError

                raise ScenarioError(f"{scenario.source or scenario.name}: mavlink: vehicle {v.id}'s TCP port "
                                    f"{mv.host}:{mv.tcp_port + i} cannot be opened ({e.strerror}): another world "
                                    "or tool holds it; set [mavlink] tcp_port (0: none)") from None
            # each direction draws its losses from its own generator: independent of delivery order
            self.down[v.id] = Direction(self.params, np.random.default_rng([scenario.seed, 0x6C696E6B, v.id, 0]))
            self.up[v.id] = Direction(self.params, np.random.default_rng([scenario.seed, 0x6C696E6B, v.id, 1]))
            self.pos[v.id] = np.asarray(v.start, float)
        self._down_in: collections.deque = collections.deque(maxlen=100_000)  # (vid, frame, t)
        self._up_in: collections.deque = collections.deque(maxlen=100_000)  # (vid, frame)
        self.lost_log: dict[int, int] = {}
        self._pending: list = []  # heap of (arrival, n, direction, vid, frame)
        self._n = itertools.count()
        self._air: dict[str, collections.deque] = {}  # the last few emissions per emitter key, (t, emission)
        self._truth: dict[int, collections.deque] = {}
        self._lock = threading.Lock()
        self.t = 0.0
        self.subscribe(f"{keys.world(world)}/uav/*/mavlink/down", self._on_down)
        self.subscribe(f"{keys.world(world)}/uav/*/truth", self._on_truth)
        # other transmitters on a vehicle's uplink (MAVLink attackers) share its channel's air time
        self._foreign: collections.deque = collections.deque(maxlen=100_000)
        self.subscribe(keys.mavlink_radio_all(world), self._on_foreign_up)
        self.subscribe(keys.air_all(world, "rf"), self._on_air)
        self._sel = selectors.DefaultSelector()
        for p in self.ports.values():
            self._sel.register(p.udp_api, selectors.EVENT_READ, (p, "udp"))
            self._sel.register(p.udp_gcs, selectors.EVENT_READ, (p, "udp"))
            if p.tcp is not None:
                self._sel.register(p.tcp, selectors.EVENT_READ, (p, "accept"))
        self._reader = threading.Thread(target=self._read_sockets, name="ground-link-sockets", daemon=True)
        self._reader.start()
        self.start()

    @staticmethod
    def _vid(key: str) -> int | None:
        info = keys.parse(key)
        try:
            return int(info.rest[0]) if info is not None and info.rest else None
        except (TypeError, ValueError):
            return None

    def _on_down(self, rx) -> None:
        vid = self._vid(rx.key)
        if vid in self.ports:
            with self._lock:
                self._down_in.append((vid, rx.payload, rx.stamp.t_ns * 1e-9 if rx.stamp is not None else self.t))

    def _on_foreign_up(self, rx) -> None:
        vid = self._vid(rx.key)
        if vid in self.ports:
            with self._lock:
                self._foreign.append((vid, len(rx.payload), rx.stamp.t_ns * 1e-9 if rx.stamp else self.t))

    def _on_truth(self, rx) -> None:
        if rx.msg is not None and rx.msg.id in self.pos:
            with self._lock:
                self._truth.setdefault(rx.msg.id, collections.deque(maxlen=4)).append(
                    (rx.msg.t, np.asarray(rx.msg.pos_enu, float)))

    def _on_air(self, rx) -> None:
        with self._lock:
            self._air.setdefault(rx.key, collections.deque(maxlen=4)).append((rx.msg.t, emission_from_message(rx.msg)))

    def _read_sockets(self) -> None:
        while not self.stopped.is_set():
            try:
                events = self._sel.select(timeout=0.2)
            except (OSError, ValueError):
                return
            for key, _ in events:
                try:
                    self._read_one(key)
                except Exception as e:  # noqa: BLE001 - one client's failure must not end every vehicle's uplink
                    import sys

                    print(f"ground-link: reading {key.fileobj!r} failed ({type(e).__name__}: {e}); "
                          "that client is dropped, the others go on", file=sys.stderr, flush=True)
                    self._drop(key)

    def _drop(self, key) -> None:
        port, what = key.data
        if not isinstance(what, StreamFramer):
            return  # a UDP socket or the listener: kept, it serves every client
        try:
            self._sel.unregister(key.fileobj)
        except (KeyError, ValueError):
            pass
        with port.lock:
            if key.fileobj in port.tcp_clients:
                port.tcp_clients.remove(key.fileobj)
        key.fileobj.close()

    def _read_one(self, key) -> None:
        port, what = key.data
        try:
            if what == "accept":
                conn, _ = key.fileobj.accept()
                conn.setblocking(False)
                # TCP is a stream: each connection has its framer (zuav.mavlink.wire.StreamFramer)
                self._sel.register(conn, selectors.EVENT_READ, (port, StreamFramer(frame_is_valid)))
                with port.lock:
                    port.tcp_clients.append(conn)
            elif what == "udp":
                data, _addr = key.fileobj.recvfrom(MAX_DATAGRAM)
                self._up_in.append((port.vid, data))
            else:
                data = key.fileobj.recv(MAX_DATAGRAM)
                if not data:
                    raise OSError("closed")
                frames = what.feed(data)
                if frames:
                    self._up_in.append((port.vid, b"".join(frames)))
        except OSError:
            self._drop(key)

    def _take(self, queue: collections.deque, ready) -> list:
        """The queued items that are ready, in their order; the others stay queued."""
        with self._lock:
            items = list(queue)
            queue.clear()
            queue.extend(x for x in items if not ready(x))
        return [x for x in items if ready(x)]

    def _emissions(self, t: float) -> list:
        """The emissions of the step before (lockstep: an emitter may already be on its next step)."""
        with self._lock:
            return emissions_before(self._air, t, EMISSION_TTL_S)

    def _positions(self, t: float) -> None:
        """Each vehicle's truth at t (published at the end of the step before; a vehicle may already
        have published its next one)."""
        with self._lock:
            for vid, history in self._truth.items():
                before = [h for h in history if h[0] <= t + 1e-9]
                if before:
                    self.pos[vid] = max(before, key=lambda h: h[0])[1]

    def on_step(self, req) -> None:
        if req.phase != "step":
            return
        t, end = req.t, req.t + req.dt
        self.t = t
        air = self._emissions(t)
        self._positions(t)
        sinr_down = {vid: sinr_db(self.pos[vid], self.ground, air, self.params) for vid in self.ports}
        sinr_up = {vid: sinr_db(self.ground, self.pos[vid], air, self.params) for vid in self.ports}
        # frames published before this step only (a vehicle or attacker may already be a step ahead), so
        # the link decides the same whatever the delivery order
        for vid, frame, tf in self._take(self._down_in, lambda x: x[2] <= t + 1e-9):
            arrival = self.down[vid].offer(max(tf, t - req.dt), frame, sinr_down[vid])
            if arrival is not None:
                heapq.heappush(self._pending, (arrival, next(self._n), "down", vid, frame))
        if self._gcs_wire is not None and int(round(t / req.dt)) % int(round(1.0 / req.dt)) == 0:
            from zuav.mavlink.wire import mavlink as M

            beat = self._gcs_wire.encode(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0,
                                                                      M.MAV_STATE_ACTIVE, 3))
            for vid in sorted(self.ports):
                self._up_in.append((vid, beat))
        for vid, nbytes, tf in self._take(self._foreign, lambda x: x[2] < t - 1e-9):
            self.up[vid].occupy(t, nbytes)  # on the air in this step, with the ground station's own frames
        while self._up_in:
            vid, data = self._up_in.popleft()
            if self.publish_air:
                self.publish_raw(keys.mavlink(self.world, vid, "air"), data, MAVLINK_ENCODING, t)
            arrival = self.up[vid].offer(t, data, sinr_up[vid])
            if arrival is not None:
                heapq.heappush(self._pending, (arrival, next(self._n), "up", vid, data))
        while self._pending and self._pending[0][0] <= end:
            _, _, direction, vid, frame = heapq.heappop(self._pending)
            if direction == "down":
                self.ports[vid].send(frame)
            else:
                self.publish_raw(keys.mavlink(self.world, vid, "up"), frame, MAVLINK_ENCODING, t)

    def close(self) -> None:
        super().close()
        try:
            self._sel.close()
        except Exception:
            pass
        for p in self.ports.values():
            p.close()


def run(args) -> int:
    """``zuav ground-link`` / ``python -m zuav.agents.ground_link``."""
    from zuav.runtime.agentproc import serve
    from zuav.scenario import ScenarioError

    def make(session, world, scn):
        if scn is None or not scn.mavlink.enabled:
            raise ScenarioError("ground-link: the scenario needs [mavlink] enabled = true (or --mavlink)")
        agent = GroundLinkAgent(session, world, scn)
        mv = scn.mavlink
        for i, v in enumerate(scn.vehicles):
            print(f"vehicle {v.id}: MAVLink on udp {mv.host}:{mv.api_port + i} (API) and {mv.host}:{mv.gcs_port} "
                  f"(GCS)" + (f", tcp {mv.host}:{mv.tcp_port + i}" if mv.tcp_port else ""), flush=True)
        return agent

    return serve(args, make)


if __name__ == "__main__":
    import sys

    from zuav.runtime.agentproc import agent_main

    sys.exit(agent_main("ground-link"))
