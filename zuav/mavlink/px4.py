"""PX4's personality on MAVLink: custom modes, the identity it sends, protocol capabilities and the
SYS_STATUS sensor bits (values from px4_custom_mode.h and the MAVLink common/minimal dialects, as
collected in the reference notes §A.2, §A.5, §A.10)."""

from __future__ import annotations

import struct

from zuav.mavlink.wire import mavlink

# PX4_CUSTOM_MAIN_MODE and PX4_CUSTOM_SUB_MODE_AUTO (px4_custom_mode.h)
MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD, MAIN_STABILIZED = 1, 2, 3, 4, 5, 6, 7
SUB_READY, SUB_TAKEOFF, SUB_LOITER, SUB_MISSION, SUB_RTL, SUB_LAND = 1, 2, 3, 4, 5, 6


def custom_mode(main: int, sub: int = 0) -> int:
    """The union {uint16 reserved; uint8 main_mode; uint8 sub_mode}, little endian."""
    return (sub << 24) | (main << 16)


def split_custom_mode(mode: int) -> tuple[int, int]:
    return (mode >> 16) & 0xFF, (mode >> 24) & 0xFF


# zuav's autopilot modes as PX4 reports them (zuav.models.modes; on_ground shows the mode chosen on the
# ground, Hold unless a take-off or mission was asked for)
MODE_TO_PX4 = {"takeoff": custom_mode(MAIN_AUTO, SUB_TAKEOFF), "hold": custom_mode(MAIN_AUTO, SUB_LOITER),
               "mission": custom_mode(MAIN_AUTO, SUB_MISSION), "land": custom_mode(MAIN_AUTO, SUB_LAND),
               "rtl": custom_mode(MAIN_AUTO, SUB_RTL), "on_ground": custom_mode(MAIN_AUTO, SUB_LOITER)}
# PX4 modes a client may set, and what they ask of zuav's autopilot; the manual and offboard modes need
# stick or setpoint streams zuav does not model: they are refused
PX4_TO_MODE = {custom_mode(MAIN_AUTO, SUB_TAKEOFF): "takeoff", custom_mode(MAIN_AUTO, SUB_LOITER): "hold",
               custom_mode(MAIN_AUTO, SUB_MISSION): "mission", custom_mode(MAIN_AUTO, SUB_LAND): "land",
               custom_mode(MAIN_AUTO, SUB_RTL): "rtl", custom_mode(MAIN_AUTO, SUB_READY): "hold",
               custom_mode(MAIN_POSCTL): "hold"}  # Position with centred sticks holds; QGC's default mode

PX4_MODE_NAMES = {custom_mode(MAIN_MANUAL): "MANUAL", custom_mode(MAIN_ALTCTL): "ALTCTL",
                  custom_mode(MAIN_POSCTL): "POSCTL", custom_mode(MAIN_AUTO, SUB_READY): "AUTO_READY",
                  custom_mode(MAIN_AUTO, SUB_TAKEOFF): "AUTO_TAKEOFF", custom_mode(MAIN_AUTO, SUB_LOITER): "AUTO_LOITER",
                  custom_mode(MAIN_AUTO, SUB_MISSION): "AUTO_MISSION", custom_mode(MAIN_AUTO, SUB_RTL): "AUTO_RTL",
                  custom_mode(MAIN_AUTO, SUB_LAND): "AUTO_LAND", custom_mode(MAIN_ACRO): "ACRO",
                  custom_mode(MAIN_OFFBOARD): "OFFBOARD", custom_mode(MAIN_STABILIZED): "STABILIZED"}


def mode_name(mode: int) -> str:
    return PX4_MODE_NAMES.get(mode, f"custom mode 0x{mode:08x}")


def base_mode(armed: bool, hil: bool = False) -> int:
    """As PX4's get_mavlink_navigation_mode() builds it for its auto modes (reference §A.2)."""
    m = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_AUTO_ENABLED \
        | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    if armed:
        m |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    if hil:
        m |= mavlink.MAV_MODE_FLAG_HIL_ENABLED
    return m


# AUTOPILOT_VERSION.capabilities: MISSION_FLOAT|PARAM_FLOAT|MISSION_INT|COMMAND_INT|PARAM_ENCODE_BYTEWISE|
# SET_ATTITUDE_TARGET|SET_POSITION_TARGET_LOCAL_NED|SET_POSITION_TARGET_GLOBAL_INT|MAVLINK2|MISSION_FENCE|
# MISSION_RALLY = 57823, the value the reference recommends (MISSION_INT is what MAVSDK needs to upload
# missions; FTP is not advertised: zuav NAKs it)
CAPABILITIES = 57823
# flight_sw_version bytes major.minor.patch.type: 1.15.0 official (QGC warns below 1.4.1 or at 0)
FLIGHT_SW_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 255

# MAV_SYS_STATUS_SENSOR bits
S = mavlink
SENSOR_BITS = {"gyro": S.MAV_SYS_STATUS_SENSOR_3D_GYRO, "accel": S.MAV_SYS_STATUS_SENSOR_3D_ACCEL,
               "mag": S.MAV_SYS_STATUS_SENSOR_3D_MAG, "baro": S.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE,
               "gps": S.MAV_SYS_STATUS_SENSOR_GPS, "flow": S.MAV_SYS_STATUS_SENSOR_OPTICAL_FLOW,
               "range": S.MAV_SYS_STATUS_SENSOR_LASER_POSITION, "gyro2": S.MAV_SYS_STATUS_SENSOR_3D_GYRO2,
               "accel2": S.MAV_SYS_STATUS_SENSOR_3D_ACCEL2, "ahrs": S.MAV_SYS_STATUS_AHRS,
               "prearm": S.MAV_SYS_STATUS_PREARM_CHECK, "battery": S.MAV_SYS_STATUS_SENSOR_BATTERY}
# always present and healthy on a simulated vehicle: the control loops, the motor outputs, and the
# geofence (zuav.models.commands checks every target against it; MAVProxy reads a geofence bit that is
# present but not healthy as a breach)
CONTROL_BITS = (S.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | S.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
                | S.MAV_SYS_STATUS_SENSOR_YAW_POSITION | S.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
                | S.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
                | S.MAV_SYS_STATUS_GEOFENCE)


def encode_param(value: float | int, ptype: int) -> float:
    """PX4's byte-wise parameter encoding: an INT32's bits carried in the float field (reference §A.9)."""
    if ptype == mavlink.MAV_PARAM_TYPE_INT32:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def decode_param(raw: float, ptype: int) -> float | int:
    if ptype == mavlink.MAV_PARAM_TYPE_INT32:
        return struct.unpack("<i", struct.pack("<f", raw))[0]
    return float(raw)
