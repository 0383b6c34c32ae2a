"""A zuav vehicle stack with its MAVLink endpoint and a scripted ground station, without a network:
frames go from the ground station's pymavlink encoder straight into the endpoint and back."""

from __future__ import annotations

import math

from zuav.agents.uav import SENSOR_MESSAGES
from zuav.mavlink.endpoint import VehicleEndpoint
from zuav.mavlink.signing import Signing
from zuav.mavlink.stackview import StackVehicle
from zuav.mavlink.wire import Wire
from zuav.mavlink.wire import mavlink as M
from zuav.models.commands import Geofence, check_command
from zuav.runtime.stack import VehicleStack
from zuav.scenario import parse_scenario

PARKED = '''
name = "mav"
duration_s = 1000
seed = {seed}
[[vehicles]]
id = {sysid}
start = [0, 0, 0]
takeoff_time_s = 1e12
'''


class Sim:
    def __init__(self, sysid: int = 1, seed: int = 3, signing: Signing | None = None, gcs=(255, 190)) -> None:
        scn = parse_scenario(PARKED.format(seed=seed, sysid=sysid))
        self.stack = st = VehicleStack(scn, scn.vehicles)
        self.steps_per_tick = round(st.dt ** -1 / scn.timing.autopilot_hz)
        self.view = StackVehicle(st, self.apply)
        self.ep = VehicleEndpoint(sysid, self.view, signing=signing)
        self.gcs = Wire(*gcs)
        self.got: list = []

    def apply(self, c):
        ap = self.stack.autopilot
        r = check_command(c.kind, c.target_enu, c.altitude, c.waypoints, ap.home[0], Geofence(), speed=c.speed_m_s)
        if r:
            return r
        ap.command(0, self.stack.t, c.kind, target=c.target_enu, altitude=c.altitude, waypoints=c.waypoints,
                   speed=c.speed_m_s, mission_end=c.mission_end)
        return None

    def tick(self, *inputs) -> list:
        """One agent step: inputs (messages or raw bytes) reach the endpoint, the stack advances, the
        endpoint's output is parsed back by the ground station. Returns this tick's messages."""
        self.ep.state = self.view.state()
        for x in inputs:
            self.ep.receive(x if isinstance(x, (bytes, bytearray)) else self.gcs.encode(x))
        latest = {}

        def collect(stack):  # as the UAV agent does: the latest sample of each sensor
            for kind, reading in stack.readings.items():
                if reading.present[0]:
                    latest[kind] = SENSOR_MESSAGES["gnss"](reading, stack.t, 1) if kind == "gnss" else True
        self.stack.run(self.steps_per_tick, None, collect)
        self.view.observe(latest, self.stack.t)
        self.ep.update(self.view.state())
        out = []
        for f in self.ep.take():
            out.extend(self.gcs.parse(f))
        self.got.extend(out)
        return out

    def run(self, seconds: float) -> list:
        out = []
        for _ in range(int(round(seconds * 25))):
            out += self.tick()
        return out

    def until(self, pred, seconds: float, what: str):
        for _ in range(int(round(seconds * 25))):
            for msg in self.tick():
                if pred(msg):
                    return msg
        raise AssertionError(f"no {what} within {seconds} s")

    def ask(self, msg, kind: str, seconds: float = 1.0):
        """Send msg and return the first reply of type kind."""
        for x in self.tick(msg):
            if x.get_type() == kind:
                return x
        return self.until(lambda x: x.get_type() == kind, seconds, kind)

    def command(self, cmd: int, *p, seconds: float = 1.0):
        p = list(p) + [0.0] * (7 - len(p))
        msg = M.MAVLink_command_long_message(self.ep.sysid, 1, cmd, 0, *p)
        for x in self.tick(msg):
            if x.get_type() == "COMMAND_ACK" and x.command == cmd:
                return x
        return self.until(lambda x: x.get_type() == "COMMAND_ACK" and x.command == cmd, seconds, f"ACK of {cmd}")

    def upload(self, items, mission_type=0):
        """The ground station's side of a mission upload, answering each MISSION_REQUEST_INT; returns the
        MISSION_ACK (None if none came)."""
        out = self.tick(M.MAVLink_mission_count_message(1, 1, len(items), mission_type))
        for _ in range(len(items) + 2):
            for x in out:
                if x.get_type() == "MISSION_ACK":
                    return x
                if x.get_type() == "MISSION_REQUEST_INT":
                    out = self.tick(items[x.seq])
                    break
            else:
                out = self.tick()
        return next((x for x in out if x.get_type() == "MISSION_ACK"), None)

    def heartbeat(self):
        return self.until(lambda x: x.get_type() == "HEARTBEAT", 2.0, "heartbeat")

    def ready(self) -> None:
        """Wait for a position estimate (the EKF initialises in the first seconds)."""
        self.run(0.1)
        for _ in range(25 * 20):
            if self.view.state().position_ok:
                return
            self.tick()
        raise AssertionError("no position estimate")

    def global_point(self, north: float, east: float):
        s = self.view.state()
        return (s.home_lat_deg + north / 111_320.0,
                s.home_lon_deg + east / (111_320.0 * math.cos(math.radians(s.home_lat_deg))))
