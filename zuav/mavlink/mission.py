"""The mission microservice (reference §A.8): upload, download, clear and set-current for three stores
(mission, geofence, rally), the vehicle as server. Upload requests items in order with
MISSION_REQUEST_INT, never ahead; a silent client is re-asked after a time-out, 5 times at most, then
the transfer is cancelled. Items are checked (frames, commands, coordinates) before the new plan
replaces the old one: a bad item gets the MAV_MISSION_RESULT that names what is wrong, and the vehicle
keeps its previous plan.

Mission items zuav flies: NAV_WAYPOINT, NAV_LOITER_UNLIM/TIME (a waypoint), NAV_TAKEOFF (its altitude
is the take-off altitude), NAV_LAND and NAV_RETURN_TO_LAUNCH (the mission's end), DO_CHANGE_SPEED (the
cruise speed; the mission's first one applies to all of it) and NAV_DELAY / CONDITION_YAW (stored,
without effect). Fence and rally items are stored and served back; the vehicle's own geofence
(zuav.models.commands) still applies.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from zuav.mavlink.wire import mavlink as M

TYPES = (M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY)
GLOBAL_FRAMES = {M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                 M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}
RELATIVE_FRAMES = {M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}
POSITION_CMDS = {M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_UNLIM, M.MAV_CMD_NAV_LOITER_TIME,
                 M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_LAND}
SUPPORTED_CMDS = POSITION_CMDS | {M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_CMD_NAV_DELAY,
                                  M.MAV_CMD_CONDITION_YAW, M.MAV_CMD_DO_SET_HOME, M.MAV_CMD_DO_JUMP,
                                  M.MAV_CMD_DO_LAND_START}  # the marker of a landing sequence
FENCE_CMDS = {M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
              M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, M.MAV_CMD_NAV_FENCE_RETURN_POINT}
RALLY_CMDS = {M.MAV_CMD_NAV_RALLY_POINT}
MAX_ITEMS = 500  # [D] as zuav's geofence limits waypoints
TIMEOUT_S = 1.5  # the spec's recommended item time-out
RETRIES = 5


@dataclass
class Item:
    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    params: tuple  # param1..4
    x: int
    y: int
    z: float

    def to_msg(self, target_system: int, target_component: int, mission_type: int):
        return M.MAVLink_mission_item_int_message(target_system, target_component, self.seq, self.frame, self.command,
                                                  self.current, self.autocontinue, *self.params, self.x, self.y,
                                                  self.z, mission_type)


_OUT_OF_RANGE = 2**31 - 1  # what a non-finite float coordinate becomes: refused by check_item with its PARAM


def _scaled(v: float, scale: float) -> int:
    if not math.isfinite(v) or abs(v * scale) >= _OUT_OF_RANGE:
        return _OUT_OF_RANGE
    return int(round(v * scale))


def item_from_msg(msg) -> Item:
    if msg.get_type() == "MISSION_ITEM":  # the float variant: degrees in x, y
        scale = 1e7 if msg.frame in GLOBAL_FRAMES else 1e4
        x, y = _scaled(msg.x, scale), _scaled(msg.y, scale)
    else:
        x, y = msg.x, msg.y
    return Item(msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue,
                (msg.param1, msg.param2, msg.param3, msg.param4), x, y, msg.z)


def check_item(it: Item, mission_type: int) -> int:
    """MAV_MISSION_ACCEPTED, or the result naming the problem."""
    allowed = {M.MAV_MISSION_TYPE_MISSION: SUPPORTED_CMDS, M.MAV_MISSION_TYPE_FENCE: FENCE_CMDS,
               M.MAV_MISSION_TYPE_RALLY: RALLY_CMDS}[mission_type]
    if it.command not in allowed:
        return M.MAV_MISSION_UNSUPPORTED
    if it.command in POSITION_CMDS or mission_type != M.MAV_MISSION_TYPE_MISSION:
        if it.frame not in GLOBAL_FRAMES:
            return M.MAV_MISSION_UNSUPPORTED_FRAME
        if not -900_000_000 <= it.x <= 900_000_000 or (it.x == 0 and it.y == 0 and it.command != M.MAV_CMD_NAV_TAKEOFF
                                                        and it.command != M.MAV_CMD_NAV_LAND):
            return M.MAV_MISSION_INVALID_PARAM5_X
        if not -1_800_000_000 <= it.y <= 1_800_000_000:
            return M.MAV_MISSION_INVALID_PARAM6_Y
        if not math.isfinite(it.z) or abs(it.z) > 1e5:
            return M.MAV_MISSION_INVALID_PARAM7
    if it.command == M.MAV_CMD_DO_CHANGE_SPEED and not (math.isfinite(it.params[1]) or math.isnan(it.params[1])):
        return M.MAV_MISSION_INVALID_PARAM2
    return M.MAV_MISSION_ACCEPTED


@dataclass
class Upload:
    peer: tuple  # (sysid, compid)
    mission_type: int
    count: int
    items: list = field(default_factory=list)
    asked_t: float = 0.0
    retries: int = 0


class MissionServer:
    def __init__(self) -> None:
        self.stores: dict[int, list[Item]] = {t: [] for t in TYPES}
        self.ids: dict[int, int] = {t: 0 for t in TYPES}  # opaque ids: bumped by every change
        self.upload: Upload | None = None
        self.current = 0
        self.rejections: list[str] = []  # what a client was told, for STATUSTEXT
        # (mission_type, items) -> None, or (MAV_MISSION_RESULT, why): the vehicle's check of a whole upload
        self.validate = lambda mission_type, items: None

    def _ack(self, peer, result: int, mission_type: int):
        return M.MAVLink_mission_ack_message(peer[0], peer[1], result, mission_type)

    def _request(self, up: Upload, t: float):
        up.asked_t = t
        return M.MAVLink_mission_request_int_message(up.peer[0], up.peer[1], len(up.items), up.mission_type)

    # -- handlers: each returns (replies, a finished upload's (type, items) or None) ---------------
    def on_count(self, msg, t: float):
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        mt = getattr(msg, "mission_type", 0)
        if mt not in TYPES:
            return [self._ack(peer, M.MAV_MISSION_UNSUPPORTED, mt)], None
        if msg.count > MAX_ITEMS:
            return [self._ack(peer, M.MAV_MISSION_NO_SPACE, mt)], None
        if msg.count == 0:
            self.upload = None
            return [self._ack(peer, M.MAV_MISSION_ACCEPTED, mt)], (mt, [])
        self.upload = Upload(peer, mt, msg.count)
        return [self._request(self.upload, t)], None

    def on_item(self, msg, t: float):
        up = self.upload
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        mt = getattr(msg, "mission_type", 0)
        if up is None or peer != up.peer or mt != up.mission_type:
            return [], None  # not part of a transfer with this client: ignored (no half-written plan)
        if msg.seq != len(up.items):
            if msg.seq < len(up.items):
                return [], None  # a duplicate of an item we have
            return [self._ack(peer, M.MAV_MISSION_INVALID_SEQUENCE, mt)], None
        it = item_from_msg(msg)
        result = check_item(it, mt)
        if result != M.MAV_MISSION_ACCEPTED:
            self.upload = None
            self.rejections.append(f"mission item {it.seq} (command {it.command}, frame {it.frame}) refused: "
                                   f"{M.enums['MAV_MISSION_RESULT'][result].name}")
            return [self._ack(peer, result, mt)], None
        up.items.append(it)
        up.retries = 0
        if len(up.items) < up.count:
            return [self._request(up, t)], None
        self.upload = None
        bad = self.validate(mt, up.items)
        if bad is not None:  # the vehicle would not fly it: refused now, not at start; the old plan stays
            self.rejections.append(bad[1])
            return [self._ack(peer, bad[0], mt)], None
        return [self._ack(peer, M.MAV_MISSION_ACCEPTED, mt)], (mt, up.items)

    def commit(self, mission_type: int, items: list[Item]) -> None:
        self.stores[mission_type] = list(items)
        self.ids[mission_type] = (self.ids[mission_type] + 1) & 0x7FFFFFFF
        if mission_type == M.MAV_MISSION_TYPE_MISSION:
            self.current = 0

    def on_ack(self, msg):  # a client cancelled
        if self.upload is not None and (msg.get_srcSystem(), msg.get_srcComponent()) == self.upload.peer:
            self.upload = None
        return [], None

    def on_request_list(self, msg):
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        mt = getattr(msg, "mission_type", 0)
        if mt not in TYPES:
            return [self._ack(peer, M.MAV_MISSION_UNSUPPORTED, mt)], None
        return [M.MAVLink_mission_count_message(peer[0], peer[1], len(self.stores[mt]), mt)], None

    def on_request(self, msg):
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        mt = getattr(msg, "mission_type", 0)
        store = self.stores.get(mt)
        if store is None or not 0 <= msg.seq < len(store):
            return [self._ack(peer, M.MAV_MISSION_INVALID_SEQUENCE, mt)], None
        return [store[msg.seq].to_msg(peer[0], peer[1], mt)], None

    def on_clear(self, msg):
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        mt = getattr(msg, "mission_type", 0)
        types = TYPES if mt == M.MAV_MISSION_TYPE_ALL else ((mt,) if mt in TYPES else ())
        if not types:
            return [self._ack(peer, M.MAV_MISSION_UNSUPPORTED, mt)], None
        for x in types:
            self.commit(x, [])
        return [self._ack(peer, M.MAV_MISSION_ACCEPTED, mt)], ("clear", types)

    def timeouts(self, t: float) -> list:
        """Re-ask a silent uploader; give up after RETRIES."""
        up = self.upload
        if up is None or t - up.asked_t < TIMEOUT_S:
            return []
        up.retries += 1
        if up.retries > RETRIES:
            self.upload = None
            return [self._ack(up.peer, M.MAV_MISSION_OPERATION_CANCELLED, up.mission_type)]
        return [self._request(up, t)]


@dataclass
class FlightPlan:
    """A mission store as zuav's autopilot flies it."""

    waypoints: list  # ENU [x, y, z]
    seqs: list  # the item seq of each waypoint
    end: str  # land | rtl | hold
    takeoff_alt: float | None  # m above home, from a NAV_TAKEOFF item
    speed: float | None  # m/s, from the first DO_CHANGE_SPEED
    land_start: int | None = None  # index into waypoints where a DO_LAND_START marker begins the landing


HOME_ITEM_TOLERANCE_M = 1.0  # [D] a first waypoint this close to home, at ground level, is the home item


def flight_plan(items: list[Item], to_enu, home_alt_amsl: float, home_enu=(0.0, 0.0, 0.0)) -> FlightPlan:
    """Turn mission items into waypoints; ``to_enu(lat, lon, alt_amsl)`` gives the world frame. A first
    NAV_WAYPOINT at home on the ground is the home item some planners put first (ArduPilot's item 0, as
    QGroundControl writes a plan): it is not flown."""
    wps, seqs, end, takeoff_alt, speed, land_start = [], [], "hold", None, None, None
    for n, it in enumerate(items):
        if n == 0 and it.command == M.MAV_CMD_NAV_WAYPOINT:
            rel = it.frame in RELATIVE_FRAMES
            p = to_enu(it.x * 1e-7, it.y * 1e-7, home_alt_amsl + float(it.z) if rel else float(it.z))
            if (math.hypot(p[0] - home_enu[0], p[1] - home_enu[1]) <= HOME_ITEM_TOLERANCE_M
                    and p[2] - home_enu[2] <= HOME_ITEM_TOLERANCE_M):
                continue
        if it.command == M.MAV_CMD_DO_LAND_START:
            land_start = len(wps)
            continue
        if it.command in POSITION_CMDS:
            rel = it.frame in RELATIVE_FRAMES
            if it.command == M.MAV_CMD_NAV_TAKEOFF:
                takeoff_alt = float(it.z) if rel else float(it.z) - home_alt_amsl
                if it.x == 0 and it.y == 0:
                    continue
            if it.command == M.MAV_CMD_NAV_LAND:
                end = "land"
                if it.x == 0 and it.y == 0:
                    break
            alt = home_alt_amsl + float(it.z) if rel else float(it.z)
            p = to_enu(it.x * 1e-7, it.y * 1e-7, alt)
            wps.append([float(p[0]), float(p[1]), float(p[2])])
            seqs.append(it.seq)
            if it.command == M.MAV_CMD_NAV_LAND:
                wps.pop()  # land where it is: the landing is the mission's end action at the point before
                seqs.pop()
                wps.append([float(p[0]), float(p[1]), max(float(p[2]), wps[-1][2] if wps else 2.0)])
                seqs.append(it.seq)
                break
        elif it.command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            end = "rtl"
            break
        elif it.command == M.MAV_CMD_DO_CHANGE_SPEED and speed is None and math.isfinite(it.params[1]) \
                and it.params[1] > 0:
            speed = float(it.params[1])
    return FlightPlan(wps, seqs, end, takeoff_alt, speed, land_start)
