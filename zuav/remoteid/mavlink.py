"""The same Remote ID data as MAVLink OPEN_DRONE_ID_* messages (common dialect), both ways.

Units as ../shared/reference/mavlink.md §C lists them: direction in cdeg (36100 unknown), speeds in cm/s
(25500 / 6300 unknown), latitudes and longitudes in degE7, altitudes and heights in m, the Location
timestamp in s after the hour (0xFFFF unknown), Authentication and System timestamps in s since
2019-01-01. A Message Pack carries the encoded 25-byte messages themselves.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mav

from zuav.remoteid import codec as c


def _chars(s: str, size: int) -> bytes:
    return s.encode("ascii").ljust(size, b"\0")


def _text(v) -> str:
    b = v if isinstance(v, (bytes, bytearray)) else str(v).encode("latin-1")
    return bytes(b).split(b"\0", 1)[0].decode("ascii", "replace")


def _bytes(v) -> bytes:
    return bytes(v) if isinstance(v, (bytes, bytearray, list)) else str(v).encode("latin-1")


def to_mavlink(m: dict, target_system: int = 0, target_component: int = 0, id_or_mac: bytes = bytes(20)):
    """A Remote ID message dict (codec field names) as a pymavlink OPEN_DRONE_ID_* message."""
    c.encode(m)  # the same checks (and errors naming the field) as a broadcast
    kind = m["MessageType"]
    head = (target_system, target_component, list(id_or_mac))
    g = m.get
    if kind == c.BASIC_ID:
        return mav.MAVLink_open_drone_id_basic_id_message(*head, g("IDType", 0), g("UAType", 0),
                                                          list(_chars(g("UASID", ""), 20)))
    if kind == c.LOCATION:
        return mav.MAVLink_open_drone_id_location_message(
            *head, g("Status", 0), c.c_round(g("Direction", c.INV_DIR) * 100), c.c_round(g("SpeedHorizontal", c.INV_SPEED_H) * 100),
            c.c_round(g("SpeedVertical", c.INV_SPEED_V) * 100), c.c_round(g("Latitude", 0.0) * 1e7),
            c.c_round(g("Longitude", 0.0) * 1e7), g("AltitudeBaro", c.MIN_ALT), g("AltitudeGeo", c.MIN_ALT),
            g("HeightType", 0), g("Height", c.MIN_ALT), g("HorizAccuracy", 0), g("VertAccuracy", 0),
            g("BaroAccuracy", 0), g("SpeedAccuracy", 0), g("TimeStamp", c.INV_TIMESTAMP), g("TSAccuracy", 0))
    if kind == c.AUTH:
        data = bytes.fromhex(g("AuthData", "")).ljust(23, b"\0")
        return mav.MAVLink_open_drone_id_authentication_message(
            *head, g("AuthType", 0), g("DataPage", 0), g("LastPageIndex", 0), g("Length", 0), g("Timestamp", 0), list(data))
    if kind == c.SELF_ID:
        return mav.MAVLink_open_drone_id_self_id_message(*head, g("DescType", 0), _chars(g("Desc", ""), 23))
    if kind == c.SYSTEM:
        return mav.MAVLink_open_drone_id_system_message(
            *head, g("OperatorLocationType", 0), g("ClassificationType", 0), c.c_round(g("OperatorLatitude", 0.0) * 1e7),
            c.c_round(g("OperatorLongitude", 0.0) * 1e7), g("AreaCount", 1), g("AreaRadius", 0), g("AreaCeiling", c.MIN_ALT),
            g("AreaFloor", c.MIN_ALT), g("CategoryEU", 0), g("ClassEU", 0), g("OperatorAltitudeGeo", c.MIN_ALT),
            g("Timestamp", 0))
    if kind == c.OPERATOR_ID:
        return mav.MAVLink_open_drone_id_operator_id_message(*head, g("OperatorIdType", 0),
                                                             _chars(g("OperatorId", ""), 20))
    packed = c.encode(m)
    return mav.MAVLink_open_drone_id_message_pack_message(*head, c.MESSAGE_SIZE, packed[2],
                                                          list(packed[3:].ljust(225, b"\0")))


def from_mavlink(msg) -> dict:
    """A pymavlink OPEN_DRONE_ID_* message as a Remote ID message dict (codec field names); RidError if
    its content is not a valid Remote ID message."""
    name = msg.get_type()
    if name == "OPEN_DRONE_ID_BASIC_ID":
        out = {"MessageType": c.BASIC_ID, "IDType": msg.id_type, "UAType": msg.ua_type, "UASID": _text(_bytes(msg.uas_id))}
    elif name == "OPEN_DRONE_ID_LOCATION":
        out = {"MessageType": c.LOCATION, "Status": msg.status, "Direction": msg.direction / 100.0,
               "SpeedHorizontal": msg.speed_horizontal / 100.0, "SpeedVertical": msg.speed_vertical / 100.0,
               "Latitude": msg.latitude / 1e7, "Longitude": msg.longitude / 1e7, "AltitudeBaro": msg.altitude_barometric,
               "AltitudeGeo": msg.altitude_geodetic, "HeightType": msg.height_reference, "Height": msg.height,
               "HorizAccuracy": msg.horizontal_accuracy, "VertAccuracy": msg.vertical_accuracy,
               "BaroAccuracy": msg.barometer_accuracy, "SpeedAccuracy": msg.speed_accuracy,
               "TimeStamp": msg.timestamp, "TSAccuracy": msg.timestamp_accuracy}
    elif name == "OPEN_DRONE_ID_AUTHENTICATION":
        size = 17 if msg.data_page == 0 else 23
        out = {"MessageType": c.AUTH, "AuthType": msg.authentication_type, "DataPage": msg.data_page,
               "AuthData": _bytes(msg.authentication_data)[:size].hex()}
        if msg.data_page == 0:
            out.update(LastPageIndex=msg.last_page_index, Length=msg.length, Timestamp=msg.timestamp)
    elif name == "OPEN_DRONE_ID_SELF_ID":
        out = {"MessageType": c.SELF_ID, "DescType": msg.description_type, "Desc": _text(_bytes(msg.description))}
    elif name == "OPEN_DRONE_ID_SYSTEM":
        out = {"MessageType": c.SYSTEM, "OperatorLocationType": msg.operator_location_type,
               "ClassificationType": msg.classification_type, "OperatorLatitude": msg.operator_latitude / 1e7,
               "OperatorLongitude": msg.operator_longitude / 1e7, "AreaCount": msg.area_count,
               "AreaRadius": msg.area_radius, "AreaCeiling": msg.area_ceiling, "AreaFloor": msg.area_floor,
               "CategoryEU": msg.category_eu, "ClassEU": msg.class_eu, "OperatorAltitudeGeo": msg.operator_altitude_geo,
               "Timestamp": msg.timestamp}
    elif name == "OPEN_DRONE_ID_OPERATOR_ID":
        out = {"MessageType": c.OPERATOR_ID, "OperatorIdType": msg.operator_id_type,
               "OperatorId": _text(_bytes(msg.operator_id))}
    elif name == "OPEN_DRONE_ID_MESSAGE_PACK":
        n = msg.msg_pack_size
        if msg.single_message_size != c.MESSAGE_SIZE or not 1 <= n <= c.PACK_MAX_MESSAGES:
            raise c.RidError("msg_pack_size", f"{n} messages of {msg.single_message_size} bytes")
        raw = bytes([(c.PACK << 4) | c.PROTOCOL_VERSION, c.MESSAGE_SIZE, n]) + _bytes(msg.messages)[:25 * n]
        return c.decode(raw)
    else:
        raise c.RidError("(message)", f"{name} is not an OPEN_DRONE_ID message")
    c.encode(out)  # what came in must be a message zuav could broadcast
    return out
