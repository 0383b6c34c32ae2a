"""The heartbeat and mode microservice: HEARTBEAT at 1 Hz as PX4 sends it (reference §A.2), and mode
changes by SET_MODE (QGroundControl) or MAV_CMD_DO_SET_MODE (MAVSDK, pymavlink, MAVProxy) mapped onto
zuav's autopilot. On the ground a mode is remembered and shown (Hold by default, Takeoff after a
take-off command while disarmed, as QGroundControl sends it, Mission): arming then takes off in it."""

from __future__ import annotations

from zuav.bus import messages as m
from zuav.mavlink import px4
from zuav.mavlink.vehicle import VehicleState
from zuav.mavlink.wire import mavlink as M


class Modes:
    def __init__(self) -> None:
        self.ground_mode = "hold"  # the mode shown while on the ground
        self.pending_takeoff_alt: float | None = None  # a take-off asked for while disarmed

    def heartbeat(self, s: VehicleState, hil: bool = False):
        mode = s.mode if s.flying else ("takeoff" if self.pending_takeoff_alt is not None else self.ground_mode)
        status = M.MAV_STATE_ACTIVE if s.armed else M.MAV_STATE_STANDBY
        return M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, px4.base_mode(s.armed, hil),
                                           px4.MODE_TO_PX4[mode], status, 3)

    def current_custom_mode(self, s: VehicleState) -> int:
        return self.heartbeat(s).custom_mode

    def set_mode(self, s: VehicleState, control, custom: int, takeoff_alt: float) -> tuple[int, str]:
        """(MAV_RESULT, what happened or why not) for a request to switch to PX4 custom mode ``custom``."""
        want = px4.PX4_TO_MODE.get(custom)
        if want is None:
            return M.MAV_RESULT_DENIED, f"mode {px4.mode_name(custom)} is not available (no manual or offboard control)"
        if not s.flying:
            if want == "mission" and s.armed:
                return self._ground(control, m.Command(kind="mission"), "mission")
            if want == "takeoff" and s.armed:
                return self._ground(control, m.Command(kind="takeoff", altitude=takeoff_alt), "hold")
            if want in ("hold", "mission"):
                self.ground_mode = want
                self.pending_takeoff_alt = None
                return M.MAV_RESULT_ACCEPTED, f"mode {px4.mode_name(custom)} on the ground"
            if want == "takeoff":
                self.pending_takeoff_alt = takeoff_alt
                return M.MAV_RESULT_ACCEPTED, "take-off on arming"
            return M.MAV_RESULT_DENIED, f"mode {px4.mode_name(custom)} needs the vehicle in the air"
        if want == s.mode:
            return M.MAV_RESULT_ACCEPTED, ""
        if want == "takeoff":
            return M.MAV_RESULT_DENIED, "already in the air"
        kind = {"hold": "hold", "mission": "mission", "land": "land", "rtl": "rtl"}[want]
        reason = control.command(m.Command(kind=kind))
        if reason is not None:
            return M.MAV_RESULT_DENIED, reason
        return M.MAV_RESULT_ACCEPTED, f"mode {px4.mode_name(custom)}"

    def _ground(self, control, cmd: m.Command, after: str) -> tuple[int, str]:
        reason = control.command(cmd)
        if reason is not None:
            return M.MAV_RESULT_DENIED, reason
        self.ground_mode = after
        self.pending_takeoff_alt = None
        return M.MAV_RESULT_ACCEPTED, cmd.kind

    def on_arm(self, control, takeoff_alt: float) -> tuple[int, str]:
        """Arming: take off now if a take-off or a mission was asked for on the ground, else arm and wait."""
        if self.pending_takeoff_alt is not None:
            alt = self.pending_takeoff_alt
            return self._ground(control, m.Command(kind="takeoff", altitude=alt), "hold")
        if self.ground_mode == "mission":
            return self._ground(control, m.Command(kind="mission"), "hold")
        reason = control.command(m.Command(kind="arm"))
        return (M.MAV_RESULT_DENIED, reason) if reason is not None else (M.MAV_RESULT_ACCEPTED, "armed")

    def landed(self) -> None:
        self.ground_mode = "hold"
        self.pending_takeoff_alt = None
