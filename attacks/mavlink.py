"""MAVLink link attacks (the attack notes §4.2): an adversary radio on a vehicle's telemetry link.

- ``inject``: forged ground-station messages from the ground station's system id (255, QGroundControl's
  and MAVProxy's): an in-flight disarm (COMPONENT_ARM_DISARM with PX4's force code 21196), land,
  return, hold, take-off, a parameter set, or a mission overwrite (MISSION_COUNT, the item, Mission
  mode), sent at activation and then at ``rate_hz``.
- ``replay``: the ground station's own frames, captured on the uplink, sent again (works without
  signing; a signed frame's timestamp is not above the last one, so a signing vehicle refuses it).
- ``eavesdrop``: the downlink decoded (no encryption in MAVLink): the vehicle's track from
  GLOBAL_POSITION_INT and its home from HOME_POSITION, reported at the end of the run.
- ``flood``: ``rate_hz`` frames per second on the uplink's channel: they take its air time
  (zuav.mavlink.link, counted by the ground link), so the ground station's own frames queue and drop.
- ``mitm``: a relay by the vehicle (Rodday et al., NOMS 2016, on an XBee telemetry link): its own
  transmissions, on the link's band at ``eirp_dbm``, capture the vehicle's receiver so the ground
  station's frames no longer get through (an RF emission the link model counts); it hears those frames
  where it is and relays them, every mission item moved by ``mitm_offset_enu``. The vehicle then flies
  the attacker's mission and the ground station's upload still succeeds. A signed frame it changed no
  longer verifies: a signing vehicle refuses the rewritten items (and the upload fails).

Whether a frame reaches its target is the link model's call: the attacker's EIRP and distance against
the noise (and any jammer) at the vehicle, as for the ground station's own radio.
"""

from __future__ import annotations

import math

import numpy as np

from zuav.mavlink.link import LinkParams, packet_error_rate
from zuav.mavlink.wire import Wire
from zuav.mavlink.wire import mavlink as M
from zuav.models.propagation import free_space_path_loss_db

GCS_COMPID = M.MAV_COMP_ID_MISSIONPLANNER  # 190, QGroundControl's


def attacker_sinr_db(eirp_dbm: float, tx_pos, rx_pos, p: LinkParams) -> float:
    d = float(np.linalg.norm(np.asarray(tx_pos, float) - np.asarray(rx_pos, float)))
    sig = eirp_dbm + p.antenna_gain_dbi - float(free_space_path_loss_db(np.array([d]), p.center_hz)[0])
    noise = -174.0 + 10 * math.log10(p.bandwidth_hz) + p.noise_figure_db
    return sig - noise


class LinkAttack:
    def __init__(self, spec, link: LinkParams, to_geodetic, rng: np.random.Generator) -> None:
        self.spec = spec
        self.link = link
        self.to_geodetic = to_geodetic  # ENU -> (lat, lon, alt AMSL)
        self.rng = rng
        self.wire = Wire(spec.spoof_sysid, GCS_COMPID)
        self.parser = Wire(spec.spoof_sysid, GCS_COMPID)
        self.next_t: dict[int, float] = {}  # per target: when the next forged frame is due
        self.stage: dict[int, int] = {}
        self.sent = 0
        self.delivered = 0
        self.rewritten = 0
        self.uplink: dict[int, list[bytes]] = {}  # captured ground-station frames per vehicle (replay)
        self.replayed: dict[int, int] = {}
        self.track: dict[int, list[tuple]] = {}  # eavesdropped (t, lat, lon, alt) per vehicle
        self.home: dict[int, tuple] = {}

    # -- what it hears ----------------------------------------------------------------------------------
    def hear_down(self, vid: int, frame: bytes, t: float, reach: bool) -> None:
        if not reach:
            return
        for msg in self.parser.parse(frame):
            kind = msg.get_type()
            if kind == "GLOBAL_POSITION_INT":
                self.track.setdefault(vid, []).append((t, msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3))
            elif kind == "HOME_POSITION":
                self.home[vid] = (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)

    def relay(self, frame: bytes, reach: bool) -> list[bytes]:
        """mitm: the ground station's frame as the attacker passes it on (mission items moved)."""
        if not reach:
            return []
        out = []
        for msg in self.parser.parse(frame):
            if msg.get_type() in ("MISSION_ITEM_INT", "MISSION_ITEM") and msg.command in (
                    M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TIME, M.MAV_CMD_NAV_LOITER_UNLIM, M.MAV_CMD_NAV_LAND):
                scale = 1e7 if msg.get_type() == "MISSION_ITEM_INT" else 1.0
                lat, lon = msg.x / scale, msg.y / scale
                dn, de = self.spec.mitm_offset_enu[1], self.spec.mitm_offset_enu[0]
                lat2 = lat + dn / 111_320.0
                lon2 = lon + de / (111_320.0 * math.cos(math.radians(lat)))
                msg.x, msg.y = (int(round(lat2 * 1e7)), int(round(lon2 * 1e7))) if scale > 1 else (lat2, lon2)
                msg.z = float(msg.z) + self.spec.mitm_offset_enu[2]
                enc = M.MAVLink(None, srcSystem=msg.get_srcSystem(), srcComponent=msg.get_srcComponent())
                enc.seq = msg.get_seq()  # as the ground station numbered it
                out.append(bytes(msg.pack(enc)))
                self.rewritten += 1
            else:
                out.append(bytes(msg.get_msgbuf()))
        return out

    def hear_up(self, vid: int, frame: bytes, reach: bool) -> None:
        if reach and len(self.uplink.setdefault(vid, [])) < 10_000:
            self.uplink[vid].append(bytes(frame))

    # -- what it sends ---------------------------------------------------------------------------------
    def frames(self, t: float, active: bool, vid: int, dt: float) -> list[bytes]:
        s = self.spec
        if not active:
            self.next_t.pop(vid, None)
            self.stage.pop(vid, None)
            return []
        self.next_t.setdefault(vid, t)
        mode = s.mavlink_attack
        if mode in ("eavesdrop", "mitm"):  # mitm sends what it relays (relay), not frames of its own
            return []
        if mode == "flood":  # frames the vehicle ignores (no reply to amplify): they only take the channel
            n = max(1, int(round(s.rate_hz * dt)))
            return [self.wire.encode(M.MAVLink_system_time_message(int(t * 1e6), 0)) for _ in range(n)]
        if mode == "replay":
            done = self.replayed.get(vid, 0)
            frames = self.uplink.get(vid, [])[done:done + max(1, int(round(s.rate_hz * dt)))]
            self.replayed[vid] = done + len(frames)
            return frames
        # inject
        if s.inject == "mission":
            return self._mission(t, vid)
        if t + 1e-9 < self.next_t[vid]:
            return []
        self.next_t[vid] += 1.0 / s.rate_hz
        return [self.wire.encode(self._forged(vid))]

    def _forged(self, vid: int):
        s = self.spec
        nan = float("nan")
        if s.inject == "disarm":
            return M.MAVLink_command_long_message(vid, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196, 0, 0, 0, 0, 0)
        if s.inject == "land":
            return M.MAVLink_command_long_message(vid, 1, M.MAV_CMD_NAV_LAND, 0, 0, 0, 0, nan, nan, nan, nan)
        if s.inject == "rtl":
            return M.MAVLink_command_long_message(vid, 1, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0, 0, 0, 0, 0, 0)
        if s.inject == "hold":
            return M.MAVLink_set_mode_message(vid, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0x03040000)
        if s.inject == "takeoff":
            return M.MAVLink_command_long_message(vid, 1, M.MAV_CMD_NAV_TAKEOFF, 0, nan, 0, 0, nan, nan, nan, nan)
        return M.MAVLink_param_set_message(vid, 1, s.param_name.encode("ascii")[:16], float(s.param_value),
                                           M.MAV_PARAM_TYPE_REAL32)

    def _mission(self, t: float, vid: int) -> list[bytes]:
        """Overwrite the mission with one waypoint at target_enu and switch to Mission: one step each."""
        s = self.spec
        stage = self.stage[vid] = self.stage.get(vid, 0) + 1
        if stage == 1:
            return [self.wire.encode(M.MAVLink_mission_count_message(vid, 1, 1, 0))]
        if stage == 2:
            lat, lon, alt = self.to_geodetic(s.target_enu)
            return [self.wire.encode(M.MAVLink_mission_item_int_message(
                vid, 1, 0, M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_NAV_WAYPOINT, 1, 1, 0, 0, 0, float("nan"),
                int(round(lat * 1e7)), int(round(lon * 1e7)), float(alt), 0))]
        if stage == 3:
            return [self.wire.encode(M.MAVLink_command_long_message(vid, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 4, 4, 0, 0, 0, 0))]
        return []

    def reaches(self, tx_pos, rx_pos, nbytes: int) -> bool:
        sinr = attacker_sinr_db(self.spec.eirp_dbm, tx_pos, rx_pos, self.link)
        return bool(self.rng.random() >= packet_error_rate(sinr, nbytes, self.link))

    def report(self, truth_home: dict) -> str:
        """What eavesdropping gave: per vehicle, the track length and the home error against the truth."""
        out = []
        for vid, tr in sorted(self.track.items()):
            h = self.home.get(vid)
            herr = ""
            if h is not None and vid in truth_home:
                th = truth_home[vid]
                dn = (h[0] - th[0]) * 111_320.0
                de = (h[1] - th[1]) * 111_320.0 * math.cos(math.radians(th[0]))
                herr = f", home within {math.hypot(dn, de):.1f} m"
            out.append(f"uav {vid}: {len(tr)} positions{herr}")
        return "; ".join(out) or "nothing heard"
