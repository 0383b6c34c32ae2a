"""The UAV agent: one vehicle's full model stack (zuav.runtime.stack) on the bus.

Inputs: ``uav/<id>/cmd`` (commands, applied at the start of the next step) and ``air/{rf,acoustic,
optical}/*`` (emitters' states; those of the previous step become this step's effects, DESIGN.md §3,
through zuav.runtime.world exactly as the batch runtime computes them). Outputs per lockstep step,
stamped with the simulation time after the step: truth, estimate, setpoint, the latest sample of each
sensor produced in the step, the plan when a new leg starts, events; a summary at the end of a run.
"""

from __future__ import annotations

import collections
import math
import threading

import msgspec
import numpy as np

from zuav.bus import keys
from zuav.bus import messages as m
from zuav.bus.agent import BusAgent
from zuav.models.autopilot import MODE_NAMES, Event, sample_setpoints
from zuav.models.swarm import Forged
from zuav.remoteid.detect import RSSI_WINDOW
from zuav.models.commands import Geofence, check_command
from zuav.models.estimator import INNOVATION_NAMES
from zuav.models.propagation import Emission
from zuav.runtime.metrics import run_summaries
from zuav.runtime.stack import VehicleStack
from zuav.runtime.twin import NominalTwin
from zuav.runtime.warmup import warm_up
from zuav.runtime.world import emission_from_message, emissions_before, vehicle_effects
from zuav.scenario import MAX_COORDINATE_M, Scenario, ScenarioError, Vehicle


def default_scenario(world: str, vehicle_id: int) -> Scenario:
    """A lone vehicle parked at the origin, waiting for commands (no --scenario given)."""
    return Scenario(name=world, duration_s=1e9, vehicles=[Vehicle(id=vehicle_id, start=[0.0, 0.0, 0.0],
                                                                  takeoff_time_s=1e12)])


def _l(a) -> list[float]:
    if type(a) is np.ndarray and a.dtype == np.float64:
        return a.tolist()  # the same floats, converted in one call
    return [float(x) for x in a]


def _finite(x: float, big: float = 99.99) -> float:
    return float(x) if math.isfinite(x) else big


# One message builder per sensor of the stack's sensor table (row 0: this agent's only vehicle).
SENSOR_MESSAGES = {
    "imu": lambda r, t, i: m.ImuSample(t=t, id=i, gyro_flu=_l(r.gyro[0]), accel_flu=_l(r.accel[0])),
    "imu2": lambda r, t, i: m.ImuSample(t=t, id=i, gyro_flu=_l(r.gyro[0]), accel_flu=_l(r.accel[0])),
    "gnss": lambda g, t, i: m.GnssSample(
        t=t, id=i, lat_deg=float(g.lat_deg[0]), lon_deg=float(g.lon_deg[0]), alt_m=float(g.alt_m[0]),
        vel_ned=_l(g.vel_ned[0]), fix_type=int(g.fix_type[0]), satellites_used=int(g.satellites_used[0]),
        eph_m=_finite(g.eph_m[0]), epv_m=_finite(g.epv_m[0]), sacc_m_s=_finite(g.sacc_m_s[0]),
        hdop=_finite(g.hdop[0]), vdop=_finite(g.vdop[0]), cn0_dbhz=_l(g.cn0_dbhz[0]),
        jamming_indicator=int(g.jamming_indicator[0]), jamming_state=int(g.jamming_state[0]),
        time_s=float(g.time_s[0])),
    "baro": lambda r, t, i: m.BaroSample(t=t, id=i, pressure_pa=float(r.pressure_pa[0]),
                                         temperature_k=float(r.temperature_k[0]),
                                         pressure_alt_m=float(r.pressure_alt_m[0])),
    "mag": lambda r, t, i: m.MagSample(t=t, id=i, field_flu=_l(r.field_flu[0])),
    "range": lambda r, t, i: m.RangeSample(t=t, id=i, distance=float(r.distance_m[0]), valid=bool(r.valid[0])),
    "flow": lambda r, t, i: m.FlowSample(t=t, id=i, flow_rad_s=_l(r.flow_rad_s[0]), quality=int(r.quality[0])),
    "lidar": lambda r, t, i: _lidar_message(r, t, i),
    "camera_down": lambda r, t, i: _image_message(r, t, i),
    "camera_front": lambda r, t, i: _image_message(r, t, i),
}


def _image_message(r, t: float, i: int) -> m.RawImage:
    p = r.params
    t_ns = int(round(t * 1e9))
    return m.RawImage(timestamp=m.Time(sec=t_ns // 1_000_000_000, nsec=t_ns % 1_000_000_000),
                      frame_id=f"uav/{i}/camera_{p.mount}", width=p.width, height=p.height, encoding=p.encoding,
                      step=p.width * (3 if p.color else 1), data=r.image[0].tobytes())


def _lidar_message(r, t: float, i: int):
    p = _LIDAR_PARAMS[i]
    no_hit = p.range_m + 1.0  # PX4 obstacle_distance: max_distance + 1 is "no obstacle"
    ranges = [float(x) if math.isfinite(x) else no_hit for x in r.ranges_m[0]]
    inc = p.fov_deg / p.bins
    return m.LidarScan(t=t, id=i, ranges_m=ranges, angle_offset_deg=-0.5 * p.fov_deg, increment_deg=inc,
                       max_distance_m=p.range_m)


_LIDAR_PARAMS: dict = {}  # vehicle id -> its LidarParams (set by the agent)

MAVLINK_ENCODING = "application/mavlink2"  # raw MAVLink 2 frames, one per sample

HIL_WAIT_ARMED_S = 0.5  # [D] per physics step; ten of them stay inside the clock's 10 s step time-out

# emissions older than this are off the air (an emitter that stopped publishing); its key is forgotten
EMISSION_TTL_S = 1.0
# [D] at most this many emitters per medium are considered by a vehicle, the strongest at its position
# first: anyone may publish on air/* (DESIGN.md §2), so 5,000 distinct keys must cost no more than 32
MAX_EMITTERS_PER_MEDIUM = 32
# [D] commands a step reads (each checked, which is cheap; more in one step are dropped, counted) and of
# those that pass, how many it hands to the autopilot, the newest: a flood of valid commands costs a couple
# of plannings a step; the older ones are superseded (counted, and reported once as input_rejected)
COMMANDS_READ_PER_STEP = 64
COMMANDS_PER_STEP = 2
REFUSAL_EVENTS_PER_S = 5  # [D] command_rejected events per second of sim time, at most
# [D] MAVLink frames handed to the endpoint per step (10 ms at 25 Hz is ~100 bytes at 57.6 kbit/s: a
# real radio delivers a few frames per step); the rest of a flood is dropped and counted
MAVLINK_FRAMES_PER_STEP = 64
RID_FRAMES_PER_STEP = 1024  # [D] Remote ID frames heard per step (16 ghosts x 4 messages is 64 a second)
RID_TRACK_AGE_S = 3.0  # [D] a track not heard for this long is no drone to keep away from (F3411: 1 Hz)
LINK_ATTACK_GAP_S = 2.0  # [D] another transmitter silent this long: its attack interval ends
PEER_TRUTH_KEPT = 4  # [D] truth samples kept per other vehicle (a peer may publish a step ahead)
# real time: at most this much simulated time is computed for one tick when catching up [D]
MAX_CATCH_UP_S = 1.0


class UavAgent(BusAgent):
    def __init__(self, session, world: str, vehicle_id: int, scenario: Scenario | None = None, **kw) -> None:
        scenario = scenario or default_scenario(world, vehicle_id)
        mine = [v for v in scenario.vehicles if v.id == vehicle_id]
        if not mine:
            ids = ", ".join(str(v.id) for v in scenario.vehicles)
            raise ScenarioError(f"{scenario.source or scenario.name}: vehicles: no vehicle with id {vehicle_id} "
                                f"(ids: {ids})")
        super().__init__(session, world, "uav", vehicle_id, **kw)
        self.step_dt = 1.0 / scenario.timing.autopilot_hz
        warm_up()  # before the clock can see this agent: no kernel compiles inside a step
        self.vid = vehicle_id
        self.stack = VehicleStack(scenario, mine)
        # something may reach the sensors from outside: fly the nominal twin too (summary deviations)
        attacked = bool(scenario.emitters or scenario.attackers or scenario.faults)
        external = mine[0].autopilot != "zuav"  # an external autopilot: no nominal twin of zuav's to compare with
        self.twin = NominalTwin(self.stack) if attacked and not external else None
        self.scenario = scenario
        self._commands: collections.deque = collections.deque(maxlen=COMMANDS_READ_PER_STEP)
        self._from_ground = True  # the command being applied comes from the operator (bus) or ground station
        self._cmd_lock = threading.Lock()
        self.commands_superseded = 0
        # the scenario's [geofence], centred on this vehicle's start (a new home does not move it)
        self.geofence = Geofence(**msgspec.structs.asdict(scenario.geofence))
        self.fence_centre = np.asarray(mine[0].start, float)
        self._rejected_reasons: dict[str, float] = {}  # reason -> sim time of its last command_rejected event
        self._refusal_times: collections.deque = collections.deque(maxlen=REFUSAL_EVENTS_PER_S)
        # the last few emissions per emitter key, (t, emission): an emitter may already publish its next
        # step's emission while this agent still reads the previous one
        self._air: dict[str, collections.deque[tuple[float, Emission]]] = {}
        self._air_lock = threading.Lock()
        self._events_sent = 0
        self._plan_leg = -1
        self._sp_p, self._sp_v, self._sp_a = np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3))
        self.finished = threading.Event()
        w, i = world, vehicle_id
        self.k_truth, self.k_est, self.k_sp, self.k_plan = keys.truth(w, i), keys.estimate(w, i), keys.setpoint(w, i), keys.plan(w, i)
        self.k_event = keys.event(w, self.name)
        self.k_det = keys.detectors(w, i)
        self._det_thresholds = self.stack.detectors.thresholds()
        v = mine[0]
        self.rid = None
        if v.remote_id != "off":  # broadcast Remote ID: from the take-off point, at 1 Hz (zuav.remoteid.broadcast)
            from zuav.remoteid.broadcast import TX_POWER_DBM, Broadcaster, serial_number

            lat0, lon0, alt0 = (float(np.atleast_1d(x)[0]) for x in self.stack.origin.enu_to_geodetic(
                np.array([v.start], float)))
            self.rid = Broadcaster(vehicle_id, serial_number(vehicle_id), lat0, lon0, alt0, v.remote_id)
            self.rid_power = TX_POWER_DBM[v.remote_id]
            self.k_rid = keys.air(w, "rid", f"uav-{vehicle_id}")
        self.mav = None
        self.bridge = None
        if v.autopilot != "zuav":
            self._setup_bridge(scenario, v)
        elif scenario.mavlink.enabled:
            self._setup_mavlink(scenario, v)
        self.k_sensor = {s: keys.sensor(w, i, s) for s in SENSOR_MESSAGES}
        # the referee, vehicle against vehicle: the others' true positions at each step's boundary, judged as
        # the batch runtime judges them (zuav.models.referee). In lockstep the clock hands them over with the
        # step request (StepRequest.positions, from each vehicle's reply); in real time, with no replies, this
        # vehicle subscribes to the others' truth keys on its first tick
        self._peer_truth: dict[int, dict[int, list[float]]] = {
            other.id: {} for other in scenario.vehicles if other.id != vehicle_id}
        self._peer_lock = threading.Lock()
        self._peer_subscribed = False
        self._judged: tuple[float, list[float]] | None = None
        # the inter-UAV network (zuav.models.swarm): broadcasts heard, judged by the channel at each boundary
        self._net: dict[tuple[int, int], m.NetState] = {}  # (sender, t in ns) -> its broadcast
        self._net_forged: dict[tuple[str, int], m.NetState] = {}  # (transmitter, t in ns) -> a broadcast it sent
        self._net_lock = threading.Lock()
        self._emissions: list[Emission] = []  # the RF in effect over this step (the channel's jamming)
        if self.stack.swarm is not None:
            self.subscribe(keys.net_broadcasts(w), self._on_net)
            self.k_net = keys.net(w, i, "all")
        if self.stack.lidar is not None:
            _LIDAR_PARAMS[i] = self.stack.lidar.params
        # Remote ID heard on board (rid_separation): one receiver where the vehicle is, the observer's decoding
        # and checks (zuav.remoteid); the tracks it believes are drones its avoidance keeps away from
        self.rid_rx = None
        self._rid_pending: list[m.RidBroadcast] = []
        self._rid_ignored: set[str] = set()
        if v.rid_separation:
            from zuav.remoteid.observer import RidObserver

            self.rid_rx = RidObserver(f"uav-{i}", [list(v.start)], self.stack.origin, scenario.seed)
            self._rid_checks = v.rid_checks
            self.subscribe(keys.air_all(w, "rid"), self._on_rid)
        self.subscribe(keys.cmd(w, i), self._on_cmd)
        for medium in ("rf", "acoustic", "optical", "magnetic"):
            self.subscribe(keys.air_all(w, medium), self._on_air)
        self.start()

    def _setup_mavlink(self, scenario: Scenario, v: Vehicle) -> None:
        """A PX4-style MAVLink endpoint on uav/<id>/mavlink/{up,down} (zuav.mavlink)."""
        from zuav.mavlink.endpoint import VehicleEndpoint
        from zuav.mavlink.signing import Signing, load_key
        from zuav.mavlink.stackview import StackVehicle

        mv = scenario.mavlink
        key = None
        if mv.key_hex:
            key = bytes.fromhex(mv.key_hex)
        elif mv.key_file:
            from pathlib import Path

            base = Path(scenario.source).parent if scenario.source else Path(".")
            key = load_key(base / mv.key_file)
        ap = self.stack.autopilot
        self.mav_view = StackVehicle(self.stack, self.apply_command, self.twin, check=self.check, fence=self.geofence)
        self.mav = VehicleEndpoint(self.vid, self.mav_view, signing=Signing(v.signing or mv.signing, key),
                                   takeoff_alt=float(ap.takeoff_alt[0] - ap.home[0, 2]), rtl_alt=ap.params.rtl_altitude,
                                   cruise=ap.params.cruise_speed, acc_rad=ap.params.acceptance_radius)
        for name, value in (("NAV_DLL_ACT", mv.dll_action), ("COM_DL_LOSS_T", mv.dl_loss_s)):
            self.mav.params.params[self.mav.params.index[name]].value = int(value)
        self._mav_in: collections.deque = collections.deque(maxlen=10_000)  # a flood beyond this is dropped
        self._link_open: dict[str, dict] = {}  # transmitter -> its open attack interval
        self._link_last: dict[str, float] = {}  # transmitter -> when its last frame reached the vehicle
        self.link_commands_from_others = 0
        self.k_mav_down = keys.mavlink(self.world, self.vid, "down")
        self._mav_lock = threading.Lock()
        self.subscribe(keys.mavlink(self.world, self.vid, "up"), self._on_mavlink)  # the ground station
        self.subscribe(keys.mavlink_radio_all(self.world, self.vid), self._on_mavlink)  # other transmitters

    def _setup_bridge(self, scenario: Scenario, v: Vehicle) -> None:
        """PX4 SITL (HIL) or ArduPilot SITL (JSON) flies this vehicle on zuav's physics (zuav.mavlink.hil)."""
        mv = scenario.mavlink
        instance = [x.id for x in scenario.vehicles].index(v.id)
        try:
            self._open_bridge(mv, v, instance)
        except OSError as e:
            port = (mv.hil_port if v.autopilot == "px4-hil" else mv.json_port) + instance
            raise ScenarioError(f"{scenario.source or scenario.name}: vehicles: {v.id} ({v.autopilot}): port "
                                f"{mv.host}:{port} cannot be opened ({e.strerror}); set [mavlink] "
                                f"{'hil_port' if v.autopilot == 'px4-hil' else 'json_port'}") from None

    def _open_bridge(self, mv, v: Vehicle, instance: int) -> None:
        from zuav.mavlink.hil import ArduPilotJsonBridge, Px4HilBridge

        if v.autopilot == "px4-hil":
            self.bridge = Px4HilBridge(self.stack, mv.host, mv.hil_port + instance, wait_armed_s=HIL_WAIT_ARMED_S)
            where = f"PX4 SITL: TCP {mv.host}:{mv.hil_port + instance} (px4 -i {instance})"
        else:
            self.bridge = ArduPilotJsonBridge(self.stack, mv.host, mv.json_port + instance, wait_s=HIL_WAIT_ARMED_S)
            where = f"ArduPilot SITL: UDP {mv.host}:{mv.json_port + instance} (--model JSON)"
        self.stack.external_control = self.bridge
        self.stack.autopilot.takeoff_time[0] = np.inf  # zuav's mode logic steps aside
        print(f"{self.name}: waiting for {where}", flush=True)

    def _bridge_events(self) -> None:
        b, st = self.bridge, self.stack
        for kind, detail in b.events:
            st.autopilot.events.append(Event(st.t, 0, kind, detail))
        b.events.clear()

    def _on_mavlink(self, rx) -> None:
        with self._mav_lock:
            self._mav_in.append((rx.key, rx.stamp.seq if rx.stamp else 0, rx.payload,
                                 rx.stamp.t_ns * 1e-9 if rx.stamp else -1.0))

    def _mavlink_in(self) -> None:
        """Frames that arrived since the last step reach the endpoint at the start of this one, in key and
        sequence order (the same whatever order the bus delivered them in)."""
        self.mav.state = self.mav_view.state()
        t = self.stack.t
        with self._mav_lock:  # sent before this step (a sender may already be a step ahead: those wait)
            items = list(self._mav_in)
            self._mav_in.clear()
            self._mav_in.extend(f for f in items if f[3] >= t - 1e-9)
        due = sorted((f for f in items if f[3] < t - 1e-9), key=lambda f: (f[0], f[1]))
        up = keys.mavlink(self.world, self.vid, "up")
        ground = [f for f in due if f[0] == up]  # the ground station's link and the other radios: a budget each
        other = [f for f in due if f[0] != up]
        for name, frames in (("the ground link", ground), ("other transmitters", other)):
            if len(frames) > MAVLINK_FRAMES_PER_STEP:
                self.rejections.reject(frames[0][0] if name != "other transmitters" else
                                       keys.mavlink_radio_all(self.world, self.vid),
                                       f"{len(frames)} MAVLink frames from {name} in one step: only "
                                       f"{MAVLINK_FRAMES_PER_STEP} are read per step")
                self.mav.counters.bad_frames += len(frames) - MAVLINK_FRAMES_PER_STEP
                del frames[MAVLINK_FRAMES_PER_STEP:]
        kept = {(f[0], f[1]) for f in ground + other}
        heard = set()
        for key, _seq, payload, _t in (f for f in due if (f[0], f[1]) in kept):  # in key and sequence order
            # the nominal twin follows the ground station only: what another radio gets the vehicle to do
            # is that attack's effect (a forged disarm crashes the vehicle, not its twin)
            self._from_ground = key == up
            if not self._from_ground:
                heard.add(key.rsplit("/", 1)[1])
            before = self.mav.counters.commands_accepted
            self.mav.receive(payload)
            if not self._from_ground:
                self.link_commands_from_others += self.mav.counters.commands_accepted - before
        self._from_ground = True
        self._link_attacks(t, heard)

    def _link_attacks(self, t: float, heard: set[str]) -> None:
        """Another transmitter's frames on this vehicle's link are an attack that reached it: an interval
        in summary.json's attacks (kind "mavlink"), open while its frames keep coming (LINK_ATTACK_GAP_S)."""
        log = self.stack.attack_log
        for name in heard:
            if name not in self._link_open:
                rec = self._link_open[name] = {"attacker": name, "kind": "mavlink", "start_s": round(t, 6),
                                               "end_s": None}
                log.intervals[0].append(rec)
            self._link_last[name] = t
        for name, rec in list(self._link_open.items()):
            if t - self._link_last[name] > LINK_ATTACK_GAP_S:
                rec["end_s"] = round(self._link_last.pop(name) + self.stack.dt, 6)
                del self._link_open[name]

    def _mavlink_out(self, latest: dict) -> None:
        st = self.stack
        self.mav_view.observe(latest, st.t)
        self.mav.update(self.mav_view.state())
        for frame in self.mav.take():
            self.publish_raw(self.k_mav_down, frame, MAVLINK_ENCODING, st.t)

    @property
    def sim_time(self) -> float:
        return self.stack.t

    def _join_late(self, t: float) -> None:
        """Enter a world that is already running at t: the vehicle starts there, parked at its start
        until commanded (its scenario take-off time has passed), and says so in an event."""
        for st in [self.stack] + ([self.twin.stack] if self.twin is not None else []):
            st.k = int(round(t / st.dt))
            ap = st.autopilot
            if ap.takeoff_time[0] <= t:
                ap.takeoff_time[0] = np.inf
        st = self.stack
        ap = st.autopilot
        ap.events.append(Event(t, 0, "joined", f"joined the running world at t={t:.3f} s; parked until commanded"))

    def step_position(self) -> list[float]:
        return _l(self.stack.state[0, 0:3])

    def _peers_of(self, req: m.StepRequest) -> None:
        """Where the others are at the step's start: from the clock's request in lockstep; from their
        truth keys in real time (subscribed on the first tick)."""
        if self.realtime:
            if not self._peer_subscribed:
                self._peer_subscribed = True
                for other in sorted(self._peer_truth):
                    self.subscribe(keys.truth(self.world, other), self._on_peer_truth)
            return
        k = int(round(req.t * 1e9))
        with self._peer_lock:
            for agent, pos in req.positions.items():
                kind, _, ident = agent.partition("/")
                if kind != "uav" or not ident.isdigit() or int(ident) not in self._peer_truth:
                    continue  # this vehicle, or one the scenario does not have (it is not judged against)
                if not all(math.isfinite(x) and abs(x) <= MAX_COORDINATE_M for x in pos):
                    self.rejections.reject(keys.step(self.world, "uav", self.vid), f"{agent}'s position at "
                                           f"t={req.t:.3f} s not finite or outside the world")
                    continue
                hist = self._peer_truth[int(ident)]
                hist[k] = list(pos)
                while len(hist) > PEER_TRUTH_KEPT:
                    del hist[min(hist)]

    def _on_peer_truth(self, rx) -> None:
        msg = rx.msg
        if msg.id not in self._peer_truth or rx.key != keys.truth(self.world, msg.id):
            self.rejections.reject(rx.key, f"truth of vehicle {msg.id} on another vehicle's key")
            return
        if not all(math.isfinite(x) and abs(x) <= MAX_COORDINATE_M for x in msg.pos_enu):
            self.rejections.reject(rx.key, "truth position not finite or outside the world")
            return
        with self._peer_lock:
            hist = self._peer_truth[msg.id]
            hist[int(round(msg.t * 1e9))] = list(msg.pos_enu)
            while len(hist) > PEER_TRUTH_KEPT:
                del hist[min(hist)]

    def _on_net(self, rx) -> None:
        msg = rx.msg
        sender = rx.key.split("/")[3]
        if sender == str(self.vid):  # its own broadcast, heard back
            return
        if not sender.isdigit():  # another transmitter (a net injector) under a drone's name: judged by the
            #   channel from where it says its radio is, one step later (an emission, DESIGN.md §3)
            tx, p = msg.tx_pos_enu, msg.tx_eirp_dbm
            if tx is None or p is None or not all(math.isfinite(x) and abs(x) <= MAX_COORDINATE_M for x in tx) \
                    or not -50.0 <= p <= 40.0 or not all(math.isfinite(x) and abs(x) <= MAX_COORDINATE_M
                                                         for x in msg.pos_enu + msg.vel_enu):
                self.rejections.reject(rx.key, "a transmitter's broadcast needs its finite tx_pos_enu in the world and "
                                               "tx_eirp_dbm in -50..40 dBm")
                return
            with self._net_lock:
                if len(self._net_forged) < 64:
                    self._net_forged[(sender, int(round(msg.t * 1e9)))] = msg
                else:
                    self.rejections.reject(rx.key, "more than 64 transmitter broadcasts pending: the rest are not heard")
            return
        if msg.tx_pos_enu is not None or msg.tx_eirp_dbm is not None:
            self.rejections.reject(rx.key, "a vehicle's own broadcast names no other transmitter")
            return
        if str(msg.sender) != sender or msg.sender not in self._peer_truth:
            self.rejections.reject(rx.key, f"a broadcast of vehicle {msg.sender} on {sender}'s key, or of no vehicle "
                                           "of this world")
            return
        if not all(math.isfinite(x) and abs(x) <= MAX_COORDINATE_M for x in msg.pos_enu + msg.vel_enu) \
                or max(abs(x) for x in msg.vel_enu) > 100.0:
            self.rejections.reject(rx.key, "shared position outside the world or velocity beyond 100 m/s")
            return
        with self._net_lock:
            self._net[(msg.sender, int(round(msg.t * 1e9)))] = msg
            if len(self._net) > 8 * max(len(self._peer_truth), 1):  # the oldest go (a sender a step ahead is kept)
                for k in sorted(self._net, key=lambda k: k[1])[: len(self._net) // 2]:
                    del self._net[k]

    def _on_rid(self, rx) -> None:
        if rx.msg.emitter == f"uav-{self.vid}":
            return  # its own broadcast
        with self._net_lock:
            if len(self._rid_pending) < RID_FRAMES_PER_STEP:
                self._rid_pending.append(rx.msg)
            else:
                self.rejections.reject(f"{keys.world(self.world)}/air/rid/*", f"more than {RID_FRAMES_PER_STEP} "
                                       "Remote ID frames in one step: the rest are not heard")

    def _hear_rid(self) -> None:
        """The Remote ID frames sent up to now, heard where the vehicle is now (as an observer hears them,
        zuav.agents.rid_observer); the tracks it believes go to its avoidance as drones to keep away from."""
        st, rx, t = self.stack, self.rid_rx, self.stack.t
        with self._net_lock:
            due = sorted((b for b in self._rid_pending if b.t <= t + 1e-9), key=lambda b: (b.t, b.emitter, b.counter))
            self._rid_pending = [b for b in self._rid_pending if b.t > t + 1e-9]
        rx.receivers[0] = st.state[0, 0:3]
        if due:
            rx.check_all(due[-1].t)
        for b in due:
            rx.receive(b.t, b.emitter, b.transport, b.tx_power_dbm, b.pos_enu, b.counter, bytes.fromhex(b.frame_hex))
        checks = self._rid_checks
        heard = []
        for em, tr in sorted(rx.tracks.items()):
            if not tr.points or t - tr.points[-1][0] > RID_TRACK_AGE_S:
                continue
            if checks and (tr.checks.flags or len(tr.checks.claimed) < RSSI_WINDOW):
                if tr.checks.flags and em not in self._rid_ignored:
                    self._rid_ignored.add(em)
                    st.autopilot.events.append(Event(t, 0, "rid_track_ignored", f"{tr.uas_id or em} flagged by "
                                                     f"{', '.join(sorted(tr.checks.flags))}: not a drone to keep away from"))
                continue
            heard.append(tr.points[-1])
        st.heard_rid[0] = heard

    def _exchange(self) -> None:
        """At this step's start, as the batch runtime at its boundary (VehicleStack.exchange): the lidar sees
        the others where their truth says they are now, and the broadcasts of now go through the channel."""
        st = self.stack
        if st.lidar is None and st.swarm is None:
            return
        t = st.t
        k = int(round(t * 1e9))
        with self._peer_lock:  # in real time, each one's latest
            peers = {o: (h[max(h)] if self.realtime and h else h.get(k)) for o, h in self._peer_truth.items()}
        heard = {o: p for o, p in peers.items() if p is not None}
        twin = self.twin.stack if self.twin is not None else None
        if st.lidar is not None:
            pos = np.array([heard[o] for o in sorted(heard)], float).reshape(-1, 3)
            for s in (st, twin) if twin is not None else (st,):
                if s.lidar is not None:
                    s.lidar.set_peers(pos, np.array([-1]))
        sw = st.swarm
        if sw is None:
            return
        with self._net_lock:  # lockstep: the broadcasts of now; real time: every one not judged yet
            due = [key for key in self._net if key[0] in heard and (key[1] <= k if self.realtime else key[1] == k)]
            msgs = {key: self._net.pop(key) for key in sorted(due, key=lambda q: q[1])}
        if sw.talks[0]:
            own = st.state[0, 0:3]
            for (sender, _), msg in sorted(msgs.items()):
                if sw.offer(0, sender, msg.t, msg.pos_enu, msg.vel_enu, heard[sender], own, self._emissions, st.ekf.pos[0]) \
                        and twin is not None and twin.swarm is not None:
                    twin.swarm.neighbours[0].offer(sender, sw.neighbours[0].pending[-1][1])
            # forged broadcasts sent in the step before (the batch runtime: BatchWorld.injected_before)
            before = k - int(round(self.step_dt * 1e9))
            with self._net_lock:
                due = [key for key in self._net_forged if (key[1] <= before if self.realtime else key[1] == before)]
                stale = [key for key in self._net_forged if key[1] < before]
                forged = {key: self._net_forged.pop(key) for key in sorted(due, key=lambda q: (q[1], q[0]))}
                for key in stale:
                    self._net_forged.pop(key, None)
            for (tx, _), msg in forged.items():
                if msg.sender == self.vid:
                    continue
                f = Forged(tx, msg.t, msg.sender, np.asarray(msg.pos_enu, float), np.asarray(msg.vel_enu, float),
                           np.asarray(msg.tx_pos_enu, float), float(msg.tx_eirp_dbm))
                # not the twin's: it flies without the attack
                sw.inject(0, f, own, self._emissions, st.ekf.pos[0], heard.get(msg.sender))
        sw.deliver(t)

    def _judge_peers(self) -> None:
        """The referee over the step that ended: this vehicle against each other one heard at both ends."""
        st = self.stack
        t, own = st.t, [float(x) for x in st.state[0, 0:3]]
        if self._judged is not None and self._peer_truth and t > self._judged[0]:
            t0, own0 = self._judged
            k0, k1 = int(round(t0 * 1e9)), int(round(t * 1e9))
            with self._peer_lock:
                ends = {o: (h.get(k0), h.get(k1)) for o, h in self._peer_truth.items()}
            for other in sorted(ends):
                a, b = ends[other]
                if a is not None and b is not None:
                    st.referee.pair(0, other, t0, t, own0, own, a, b)
            if st.referee.new_crashes:
                st.apply_crashes()
        self._judged = (t, own)

    def _on_cmd(self, rx) -> None:
        with self._cmd_lock:
            if len(self._commands) == self._commands.maxlen:  # the oldest of this step is superseded
                self.commands_superseded += 1
                self.rejections.reject(rx.key, f"more than {COMMANDS_READ_PER_STEP} commands in one step: the "
                                       "oldest are dropped")
            self._commands.append(rx.msg)

    def _strength(self, e: Emission) -> float:
        """How strongly an emission reaches this vehicle now, in dB of its own kind (which emitters a
        flooded vehicle keeps: only the order matters, within one medium)."""
        d = float(np.linalg.norm(self.stack.state[0, 0:3] - np.asarray(e.pos_enu, float)))
        spread = 20.0 * math.log10(max(d, 1.0))
        if not e.active:
            return -math.inf
        if e.medium == "rf":
            return e.eirp_dbm - spread
        if e.medium == "acoustic":
            return e.spl_1m_db - spread
        if e.medium == "magnetic":  # a dipole's field falls as 1 / r^3
            return 20.0 * math.log10(max(float(np.linalg.norm(e.moment_am2)), 1e-30)) - 3.0 * spread
        return 10.0 * math.log10(max(e.power_w, 1e-30)) - spread

    def _on_air(self, rx) -> None:
        e = emission_from_message(rx.msg)
        medium = rx.key.split("/")[3]
        with self._air_lock:
            history = self._air.get(rx.key)
            if history is None:
                mine = [k for k in self._air if k.split("/")[3] == medium]
                if len(mine) >= MAX_EMITTERS_PER_MEDIUM:  # full: the newcomer replaces the weakest, if stronger
                    weakest = min(mine, key=lambda k: self._strength(self._air[k][-1][1]))
                    if self._strength(self._air[weakest][-1][1]) >= self._strength(e):
                        self.rejections.reject(f"{keys.world(self.world)}/air/{medium}/*", (
                            f"more than {MAX_EMITTERS_PER_MEDIUM} {medium} emitters on the air: the weakest "
                            "at this vehicle are not considered"))
                        return
                    del self._air[weakest]
                history = self._air[rx.key] = collections.deque(maxlen=4)
            history.append((rx.msg.t, e))

    def _forget_silent_emitters(self, t: float) -> None:
        """Emitters not heard for EMISSION_TTL_S are off the air: their keys are forgotten."""
        with self._air_lock:
            for k in [k for k, h in self._air.items() if h[-1][0] < t - EMISSION_TTL_S]:
                del self._air[k]

    def _effects(self, t: float, dt: float):
        """This step's effects: the emissions of the step before (lockstep), or the latest ones
        within EMISSION_TTL_S (real time), at this vehicle's true position now."""
        self._forget_silent_emitters(t)
        with self._air_lock:
            emissions = emissions_before(self._air, t, EMISSION_TTL_S)
        self._emissions = emissions
        st = self.stack
        return vehicle_effects(self.scenario, st.ids, t, st.state[:, 0:3], emissions)

    def _apply_commands(self) -> None:
        """Commands pass the vehicle's checks (zuav.models.commands) before the autopilot sees them; a
        rejected one becomes a command_rejected event (_note_refusal) and is counted."""
        key = keys.cmd(self.world, self.vid)
        with self._cmd_lock:
            todo = list(self._commands)
            self._commands.clear()
        passed = []
        for c in todo:
            reason = self.check(c)
            if reason is None:
                passed.append(c)
                continue
            self.rejections.reject(key, f"command {c.kind}: {reason}")
            self._note_refusal(c, reason)
        if len(passed) > COMMANDS_PER_STEP:  # the newest win
            self.commands_superseded += len(passed) - COMMANDS_PER_STEP
            self.rejections.reject(key, f"{len(passed)} valid commands in one step: the newest "
                                   f"{COMMANDS_PER_STEP} are flown, the others superseded")
            passed = passed[-COMMANDS_PER_STEP:]
        for c in passed:
            reason = self.apply_command(c)
            if reason is None:
                continue
            self.rejections.reject(key, f"command {c.kind}: {reason}")
            self._note_refusal(c, reason)

    def _note_refusal(self, c: m.Command, reason: str) -> None:
        """A refused command becomes a command_rejected event (what `zuav cmd` reports), each reason at most
        once a second and at most REFUSAL_EVENTS_PER_S events a second in all: a flood of refused commands
        does not become a flood of events."""
        t = self.stack.t
        if t - self._rejected_reasons.get(reason, -math.inf) < 1.0:
            return
        if len(self._refusal_times) == self._refusal_times.maxlen and t - self._refusal_times[0] < 1.0:
            return
        self._rejected_reasons[reason] = t
        if len(self._rejected_reasons) > 1000:
            self._rejected_reasons.clear()
        self._refusal_times.append(t)
        self.stack.autopilot.events.append(Event(t, 0, "command_rejected", f"{c.kind}: {reason}"))

    def check(self, c: m.Command) -> str | None:
        """Why a command may not be flown (zuav.models.commands), or None. Terminate, and a disarm in the
        air, drop the vehicle: they need ``force`` (MAVLink sets it only for PX4's own forms of them,
        DO_FLIGHTTERMINATION and the 21196 force-disarm; on a deployment's bus only the operator may
        publish commands)."""
        if c.kind == "terminate" and not c.force:
            return "terminate drops the vehicle: it needs force = true"
        if c.kind == "disarm" and not c.force and not bool(self.stack.landed[0]):
            return "disarm in the air drops the vehicle: it needs force = true"
        return check_command(c.kind, c.target_enu, c.altitude, c.waypoints, self.fence_centre,
                             self.geofence, speed=c.speed_m_s, velocity=c.velocity_enu)

    def apply_command(self, c: m.Command) -> str | None:
        """Check one command and hand it to the autopilot (and the nominal twin); the reason it was
        refused, or None. The bus's cmd key and the MAVLink endpoint both come through here."""
        ap, t = self.stack.autopilot, self.stack.t
        reason = self.check(c)
        if reason is not None:
            return reason
        kw = dict(target=c.target_enu, altitude=c.altitude, waypoints=c.waypoints, speed=c.speed_m_s,
                  mission_end=c.mission_end, velocity=c.velocity_enu)
        try:
            ap.command(0, t, c.kind, **kw)
            if self.twin is not None and self._from_ground:  # the twin gets the operator's commands
                self.twin.command(0, t, c.kind, **kw)
        except Exception as e:  # noqa: BLE001 - no command may stop the vehicle's step
            return f"{type(e).__name__}: {e}"
        return None

    # -- stepping --------------------------------------------------------------------------------
    def on_step(self, req: m.StepRequest) -> None:
        st = self.stack
        self._peers_of(req)
        if req.phase == "finish":
            self._judge_peers()
            self.publish_summary()
            return
        if req.phase == "flush":
            return
        if self.steps == 0 and req.t > st.t + 1e-9:
            self._join_late(req.t)
        n = int(round(req.dt / st.dt))
        if self.realtime:
            # real time: step up to the tick's end even if ticks were missed (catch up, and say so)
            n = int(round((req.t + req.dt - st.t) / st.dt))
            if n <= 0:
                return  # already there (a tick that arrived late)
            behind = n * st.dt - req.dt
            lag_limit = MAX_CATCH_UP_S / st.dt
            if n > lag_limit:  # too far behind to catch up in one tick: go on over the next ones
                n = int(lag_limit)
            self.state = "lagging" if behind > 1e-9 else "stepping"
            self.state_detail = f"{behind:.2f} s behind the clock" if behind > 1e-9 else ""
        elif abs(req.t - st.t) > 1e-9:
            raise RuntimeError(f"out of step: asked to step from t={req.t:.6f} s but this vehicle is at {st.t:.6f} s")
        self._judge_peers()
        self._apply_commands()
        if self.mav is not None:
            self._mavlink_in()
        last: dict[str, tuple[float, object]] = {}

        def collect(stack: VehicleStack) -> None:  # the latest delivered sample of each sensor
            for kind, reading in stack.readings.items():
                if reading.present[0]:
                    last[kind] = (stack.t, reading)

        effects = self._effects(st.t, req.dt)
        self._exchange()
        if self.rid_rx is not None:
            self._hear_rid()
        st.run(n, effects, collect)
        if self.bridge is not None:
            self._bridge_events()
        if self.twin is not None:
            self.twin.advance(st)
        # readings are converted once, after the step (the IMU's arrays hold its last sample until then)
        latest = {kind: SENSOR_MESSAGES[kind](reading, t, self.vid) for kind, (t, reading) in last.items()}
        self.publish_state(latest)
        if self.mav is not None:
            self._mavlink_out(latest)

    def publish_state(self, latest: dict) -> None:
        st, t, i = self.stack, self.stack.t, self.vid
        s, e, ap = st.state[0], st.ekf, st.autopilot
        lat, lon, alt = st.origin.enu_to_geodetic(s[0:3])
        self.publish(self.k_truth, m.UavTruth(
            t=t, id=i, pos_enu=_l(s[0:3]), vel_enu=_l(s[6:9]), roll_pitch_yaw=_l(s[3:6]), rates_flu=_l(s[9:12]),
            lat_deg=float(lat[0]), lon_deg=float(lon[0]), alt_m=float(alt[0]), landed=bool(st.landed[0]),
            rotor_thrust=_l(st.motors[0]), crashed=bool(st.referee.crashed[0])), t)
        innov = {name: m.Innovation(value=v, variance=var, test_ratio=r, accepted=a)
                 for name, v, var, r, a in zip(INNOVATION_NAMES, e.innov[0].tolist(), e.innov_var[0].tolist(),
                                               e.test_ratio[0].tolist(), e.accepted[0].tolist())}
        self.publish(self.k_est, m.UavEstimate(
            t=t, id=i, initialised=bool(e.initialised[0]), pos_enu=_l(e.pos[0]), vel_enu=_l(e.vel[0]),
            roll_pitch_yaw=_l(e.euler[0]), gyro_bias=_l(e.gyro_bias[0]), accel_bias=_l(e.accel_bias[0]),
            pos_sigma_h=float(e.pos_sigma_h[0]), pos_sigma_v=float(e.pos_sigma_v[0]),
            gnss_pos_resets=int(e.gnss_pos_resets[0]), gnss_vel_resets=int(e.gnss_vel_resets[0]),
            innovations=innov, rates_flu=_l(e.rates[0])), t)
        stats = st.detectors.stats  # every step, as the estimate
        self.publish(self.k_det, m.UavDetectors(
            t=t, id=i, statistics={k: v for k, v in zip(stats.value, stats._value[:, 0].tolist()) if math.isfinite(v)},
            thresholds=self._det_thresholds), t)
        # sample the setpoint at t into our own arrays: the autopilot's must stay as the model left them
        sample_setpoints(t, ap.t_start, ap.duration, ap.p0, ap.v0, ap.a0, ap.alpha, ap.beta, ap.gamma, ap.post_vel,
                         self._sp_p, self._sp_v, self._sp_a)
        self.publish(self.k_sp, m.UavSetpoint(
            t=t, id=i, mode=MODE_NAMES[ap.mode[0]], armed=bool(ap.armed[0]), pos_enu=_l(self._sp_p[0]),
            vel_enu=_l(self._sp_v[0]), acc_enu=_l(self._sp_a[0]), yaw=float(ap.yaw_ref[0])), t)
        for kind in SENSOR_MESSAGES:
            if kind in latest:
                self.publish(self.k_sensor[kind], latest[kind], t)
        if self._plan_leg != ap.legs[0]:
            self._plan_leg = int(ap.legs[0])
            self.publish(self.k_plan, m.UavPlan(
                t=t, id=i, t_start=float(ap.t_start[0]), duration=float(ap.duration[0]), p0=_l(ap.p0[0]),
                v0=_l(ap.v0[0]), a0=_l(ap.a0[0]), alpha=_l(ap.alpha[0]), beta=_l(ap.beta[0]),
                gamma=_l(ap.gamma[0]), target_enu=_l(ap.target[0])), t)
        if self.rid is not None and st.k % round(1.0 / st.dt) == 0:
            self._broadcast_rid(t)
        sw = st.swarm
        if sw is not None and sw.talks[0] and sw.due(t):  # its estimate now, on the inter-UAV network
            self.publish(self.k_net, m.NetState(t=t, sender=i, pos_enu=_l(e.pos[0]), vel_enu=_l(e.vel[0])), t)
        for ev in ap.events[self._events_sent:]:
            self.publish(self.k_event, m.Event(t=ev.t, source=self.name, kind=ev.kind, detail=ev.detail), t)
        self._events_sent = len(ap.events)

    def _broadcast_rid(self, t: float) -> None:
        st, e = self.stack, self.stack.ekf
        lat, lon, alt = (float(np.atleast_1d(x)[0]) for x in st.origin.enu_to_geodetic(e.pos[0:1]))
        airborne = bool(st.autopilot.armed[0])
        # Height type 0: above the take-off point (ASTM F3411 Location message)
        # its timestamps are the GNSS receiver's time (PX4 fills them from time_utc_usec): a time spoof moves them
        utc = t + float(st.clocks.gnss_offset_s[0])
        msgs = self.rid.messages(utc, lat, lon, alt, e.vel[0], float(e.pos[0, 2] - st.autopilot.home[0, 2]), airborne)
        if self.mav is not None:  # the same data as OPEN_DRONE_ID_* on MAVLink
            self.mav_view.remote_id = msgs
        for frame in self.rid.frames(msgs):
            self.rid.counter = (self.rid.counter + 1) % 256
            self.publish(self.k_rid, m.RidBroadcast(
                t=t, emitter=f"uav-{self.vid}", transport=self.rid.transport, tx_power_dbm=self.rid_power,
                pos_enu=_l(st.state[0, 0:3]), counter=self.rid.counter, frame_hex=frame.hex()), t)

    def summary(self) -> m.UavSummary:
        st = self.stack
        d = run_summaries(st, self.twin)[0]
        if self.mav is not None:
            d["mavlink"] = self.mavlink_summary()
        return msgspec.convert({**d, "rejected_messages": self.rejections.total}, m.UavSummary)

    def mavlink_summary(self) -> dict:
        ep = self.mav
        c, sg = ep.counters, ep.signing
        return {"signing": sg.mode, "frames_received": c.received, "bad_frames": c.bad_frames,
                "rejected_by_signing": c.unsigned_rejected, "wrong_target": c.wrong_target,
                "commands": c.commands, "commands_accepted": c.commands_accepted,
                "datalink_lost": ep.link_lost_at is not None,
                "datalink_lost_at_s": None if ep.link_lost_at is None else round(ep.link_lost_at, 6),
                "commands_from_other_transmitters": self.link_commands_from_others,
                "log": [f"{t:.2f} {what}: {detail}" for t, what, detail in ep.log[-200:]]}

    def close(self) -> None:
        super().close()
        if getattr(self, "bridge", None) is not None:
            self.bridge.close()

    def publish_summary(self) -> None:
        self.publish(keys.summary(self.world, self.vid), self.summary(), self.stack.t)
        self.finished.set()

    def final(self) -> None:
        """Told to stop before its world finished (Ctrl-C on `zuav up`): the summary of what was flown
        goes out all the same, so summary.json has every vehicle (the recorder stops after the UAVs)."""
        if not self.finished.is_set() and self.steps > 0:
            with self._step_lock:
                self.publish_summary()


def run(args) -> int:
    """``zuav uav`` / ``python -m zuav.agents.uav``."""
    from zuav.runtime.agentproc import serve

    def make(session, world, scn):
        agent = UavAgent(session, world, args.id, scn)
        print(f"{agent.name} joined world {world}", flush=True)
        return agent

    return serve(args, make)


if __name__ == "__main__":
    import sys

    from zuav.runtime.agentproc import agent_main

    sys.exit(agent_main("uav"))
