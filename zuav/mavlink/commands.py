"""The command microservice (reference §A.6): COMMAND_LONG and COMMAND_INT through one table of
handlers, one COMMAND_ACK each (from this vehicle's system and component, to the sender), UNSUPPORTED
for anything not in the table, NaN accepted for every unused parameter. A resend (same sender,
command and a higher ``confirmation``) gets the first answer again instead of acting twice."""

from __future__ import annotations

import math

from zuav.bus import messages as m
from zuav.mavlink.wire import mavlink as M

FORCE_DISARM = 21196  # param2 of COMPONENT_ARM_DISARM that forces a disarm in flight (PX4, MAVLink spec)


def _nan(x) -> bool:
    return x is None or (isinstance(x, float) and math.isnan(x))


class Args:
    """A command's parameters, the same for COMMAND_LONG and COMMAND_INT (x, y as degrees, z in metres)."""

    def __init__(self, msg) -> None:
        self.command = msg.command
        self.p = [msg.param1, msg.param2, msg.param3, msg.param4]
        if msg.get_type() == "COMMAND_INT":
            self.frame = msg.frame
            scale = 1e-7 if msg.frame in (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                          M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT) else 1e-4
            self.x = None if msg.x == 0 and msg.y == 0 else msg.x * scale
            self.y = None if msg.x == 0 and msg.y == 0 else msg.y * scale
            self.z = msg.z
            self.is_int = True
        else:
            self.frame = M.MAV_FRAME_GLOBAL
            self.x = None if _nan(msg.param5) or (msg.param5 == 0 and msg.param6 == 0) else msg.param5
            self.y = None if _nan(msg.param6) or (msg.param5 == 0 and msg.param6 == 0) else msg.param6
            self.z = msg.param7
            self.is_int = False
        self.confirmation = getattr(msg, "confirmation", 0)

    def alt_amsl(self, s) -> float | None:
        if _nan(self.z):
            return None
        if self.frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
            return s.home_alt_amsl_m + self.z
        return float(self.z)


# -- handlers: (endpoint, args) -> (MAV_RESULT, text for a STATUSTEXT or "") -------------------------
def arm_disarm(ep, a: Args):
    s = ep.state
    if _nan(a.p[0]):
        return M.MAV_RESULT_DENIED, "arm/disarm: param1 must be 1 or 0"
    if a.p[0] >= 0.5:
        if s.armed:
            return M.MAV_RESULT_ACCEPTED, ""
        if not s.position_ok:
            return M.MAV_RESULT_TEMPORARILY_REJECTED, "arming denied: no position estimate yet"
        return ep.modes.on_arm(ep.control, ep.takeoff_alt())
    if not s.armed:
        ep.modes.landed()
        return M.MAV_RESULT_ACCEPTED, ""
    if s.flying and a.p[1] != FORCE_DISARM:
        return M.MAV_RESULT_DENIED, "disarming denied: not landed"
    kind = "terminate" if s.flying else "disarm"
    return ep.act(m.Command(kind=kind, force=s.flying), "disarmed" + (" in the air (forced)" if s.flying else ""))


def takeoff(ep, a: Args):
    s = ep.state
    alt = ep.takeoff_alt()
    amsl = a.alt_amsl(s)
    if amsl is not None:  # QGC sends AMSL, MAVProxy and MAVSDK's standard path a relative p7: both land here
        alt = amsl - s.home_alt_amsl_m if amsl > s.home_alt_amsl_m + 0.5 else float(a.z)
    if not math.isfinite(alt) or alt <= 0.5:
        return M.MAV_RESULT_DENIED, f"takeoff: altitude {alt:.1f} m above home is too low"
    if s.flying:
        return M.MAV_RESULT_DENIED, "takeoff: already in the air"
    reason = ep.control.check(m.Command(kind="takeoff", altitude=alt))
    if reason is not None:  # never ACK what will not be flown
        return M.MAV_RESULT_DENIED, f"takeoff: {reason}"
    if not s.armed:  # QGroundControl: take-off while disarmed, then arm
        ep.modes.pending_takeoff_alt = alt
        return M.MAV_RESULT_ACCEPTED, ""
    return ep.act(m.Command(kind="takeoff", altitude=alt), "taking off")


def land(ep, a: Args):
    if not ep.state.flying:
        return M.MAV_RESULT_DENIED, "land: not in the air"
    return ep.act(m.Command(kind="land"), "landing")


def rtl(ep, a: Args):
    if not ep.state.flying:
        return M.MAV_RESULT_DENIED, "return: not in the air"
    return ep.act(m.Command(kind="rtl"), "returning to launch")


def set_mode(ep, a: Args):
    if _nan(a.p[0]) or not int(a.p[0]) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return M.MAV_RESULT_DENIED, "set mode: only PX4 custom modes are supported"
    main = 0 if _nan(a.p[1]) else int(a.p[1])
    sub = 0 if _nan(a.p[2]) else int(a.p[2])
    return ep.set_custom_mode((sub << 24) | (main << 16))


def reposition(ep, a: Args):
    s = ep.state
    if not s.flying:
        return M.MAV_RESULT_DENIED, "reposition: not in the air"
    if a.x is None and _nan(a.z):  # QGC's pause: all NaN
        return ep.act(m.Command(kind="hold"), "")
    lat = s.lat_deg if a.x is None else a.x
    lon = s.lon_deg if a.y is None else a.y
    alt = a.alt_amsl(s)
    alt = s.alt_amsl_m if alt is None else alt
    if not (math.isfinite(lat) and math.isfinite(lon) and -90 <= lat <= 90 and -180 <= lon <= 180):
        return M.MAV_RESULT_DENIED, "reposition: latitude/longitude out of range"
    if not _nan(a.p[0]) and a.p[0] > 0:
        r = ep.act(m.Command(kind="speed", speed_m_s=float(a.p[0])), "")
        if r[0] != M.MAV_RESULT_ACCEPTED:
            return r
    return ep.act(m.Command(kind="goto", target_enu=ep.control.to_enu(lat, lon, alt)), "")


def change_speed(ep, a: Args):
    if _nan(a.p[1]) or a.p[1] < 0:  # -1: no change
        return M.MAV_RESULT_ACCEPTED, ""
    return ep.act(m.Command(kind="speed", speed_m_s=float(a.p[1])), "")


def set_home(ep, a: Args):
    s = ep.state
    if not _nan(a.p[0]) and a.p[0] >= 0.5:
        return ep.tune_home(s.lat_deg, s.lon_deg, s.alt_amsl_m)
    if a.x is None or a.alt_amsl(s) is None:
        return M.MAV_RESULT_DENIED, "set home: position missing"
    return ep.tune_home(a.x, a.y, a.alt_amsl(s))


def land_start(ep, a: Args):
    """DO_LAND_START (MAVProxy's `land`): PX4 continues the mission from its landing sequence (the
    DO_LAND_START marker); without one it lands where it is."""
    if not ep.state.flying:
        return M.MAV_RESULT_DENIED, "land start: not in the air"
    plan = getattr(ep, "plan", None)
    if plan is not None and plan.land_start is not None and plan.land_start < len(plan.waypoints):
        return ep.start_mission(plan.seqs[plan.land_start])
    return ep.act(m.Command(kind="land"), "landing (no landing sequence in the mission)")


def mission_start(ep, a: Args):
    return ep.start_mission(None if _nan(a.p[0]) else int(a.p[0]))


def set_mission_current(ep, a: Args):
    return ep.set_mission_current(-1 if _nan(a.p[0]) else int(a.p[0]))


def pause_continue(ep, a: Args):
    if _nan(a.p[0]):
        return M.MAV_RESULT_DENIED, ""
    if a.p[0] < 0.5:
        return ep.set_custom_mode(0x03040000)  # pause = Hold
    return ep.start_mission(None)


def orbit(ep, a: Args):
    """DO_ORBIT: zuav's planner has no orbit primitive; the vehicle goes to the centre and holds there."""
    s = ep.state
    if not s.flying:
        return M.MAV_RESULT_DENIED, "orbit: not in the air"
    if a.x is None:
        return M.MAV_RESULT_ACCEPTED, "orbit: holding (no orbit primitive)"
    alt = a.alt_amsl(s)
    return ep.act(m.Command(kind="goto", target_enu=ep.control.to_enu(a.x, a.y, s.alt_amsl_m if alt is None else alt)),
                  "orbit: flying to the centre and holding (no orbit primitive)")


def terminate(ep, a: Args):
    if _nan(a.p[0]) or a.p[0] < 0.5:
        return M.MAV_RESULT_ACCEPTED, ""
    return ep.act(m.Command(kind="terminate", force=True), "flight termination")


def set_message_interval(ep, a: Args):
    if _nan(a.p[0]) or _nan(a.p[1]):
        return M.MAV_RESULT_DENIED, ""
    ok = ep.telemetry.set_interval(int(a.p[0]), float(a.p[1]))
    return (M.MAV_RESULT_ACCEPTED, "") if ok else (M.MAV_RESULT_DENIED, "")


def get_message_interval(ep, a: Args):
    if _nan(a.p[0]):
        return M.MAV_RESULT_DENIED, ""
    msg_id = int(a.p[0])
    iv = ep.telemetry.intervals.get(msg_id)
    ep.send(M.MAVLink_message_interval_message(msg_id, -1 if not iv else int(iv * 1e6)))
    return M.MAV_RESULT_ACCEPTED, ""


def request_message(ep, a: Args):
    if _nan(a.p[0]):
        return M.MAV_RESULT_DENIED, ""
    msgs = ep.one_off(int(a.p[0]), a.p[1])
    if msgs is None:
        return M.MAV_RESULT_UNSUPPORTED, ""
    ep.after_ack.extend(msgs)
    return M.MAV_RESULT_ACCEPTED, ""


def autopilot_capabilities(ep, a: Args):  # the legacy request MAVSDK alternates with REQUEST_MESSAGE(148)
    ep.after_ack.extend(ep.one_off(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0.0))
    return M.MAV_RESULT_ACCEPTED, ""


def protocol_version(ep, a: Args):
    """PROTOCOL_VERSION (300) is not in every pymavlink's common dialect (2.4.50 lacks it): UNSUPPORTED
    then, which tells QGroundControl at once to assume MAVLink 2 from the capabilities."""
    msgs = ep.one_off(getattr(M, "MAVLINK_MSG_ID_PROTOCOL_VERSION", 300), 0.0)
    if not msgs:
        return M.MAV_RESULT_UNSUPPORTED, ""
    ep.after_ack.extend(msgs)
    return M.MAV_RESULT_ACCEPTED, ""


def get_home(ep, a: Args):
    ep.after_ack.extend(ep.one_off(M.MAVLINK_MSG_ID_HOME_POSITION, 0.0))
    return M.MAV_RESULT_ACCEPTED, ""


def reboot(ep, a: Args):
    return M.MAV_RESULT_DENIED, "reboot: not in a simulation (restart the world)"


TABLE = {
    M.MAV_CMD_COMPONENT_ARM_DISARM: arm_disarm, M.MAV_CMD_NAV_TAKEOFF: takeoff, M.MAV_CMD_NAV_LAND: land,
    M.MAV_CMD_NAV_RETURN_TO_LAUNCH: rtl, M.MAV_CMD_DO_SET_MODE: set_mode, M.MAV_CMD_DO_REPOSITION: reposition,
    M.MAV_CMD_DO_CHANGE_SPEED: change_speed, M.MAV_CMD_DO_SET_HOME: set_home, M.MAV_CMD_MISSION_START: mission_start,
    M.MAV_CMD_DO_SET_MISSION_CURRENT: set_mission_current, M.MAV_CMD_DO_PAUSE_CONTINUE: pause_continue,
    M.MAV_CMD_DO_ORBIT: orbit, M.MAV_CMD_DO_FLIGHTTERMINATION: terminate, M.MAV_CMD_DO_LAND_START: land_start,
    M.MAV_CMD_SET_MESSAGE_INTERVAL: set_message_interval, M.MAV_CMD_GET_MESSAGE_INTERVAL: get_message_interval,
    M.MAV_CMD_REQUEST_MESSAGE: request_message, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: autopilot_capabilities,
    M.MAV_CMD_REQUEST_PROTOCOL_VERSION: protocol_version, M.MAV_CMD_GET_HOME_POSITION: get_home,
    M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: reboot,
}
