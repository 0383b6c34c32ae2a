"""ASTM F3411-22a (protocol version 2) broadcast Remote ID messages, byte for byte as the reference
encoder opendroneid-core-c does them (../shared/reference/attacks-remoteid.md §6.2, core-c HEAD beb5639).

Every message is 25 bytes, little-endian; byte 0 is MessageType (high nibble) | ProtoVersion (low).
A message is a dict with the field names of core-c's ``ODID_*_data`` structs plus ``MessageType`` (0
Basic ID, 1 Location, 2 Authentication, 3 Self-ID, 4 System, 5 Operator ID, 15 Message Pack, whose
``Messages`` is a list of such dicts).

Arithmetic follows the reference exactly. Its data structs hold ``float`` (single precision) for speeds,
direction, altitudes and the Location timestamp, and ``double`` for latitudes and longitudes, so values
are taken to float32 first and computed in float32 there. Where the reference rounds (latitude and
longitude ``round(deg·1e7)``, horizontal speed, direction, the Location timestamp) it uses C's
``round``/``roundf``, halves away from zero; where it truncates with an integer cast (vertical speed,
altitudes and heights, the area radius) so does this code. Decoded float fields are reported as the
shortest decimal that gives back the same float32, so decode -> encode reproduces the bytes (but for
63.75 m/s, which both speed scales hold: the reference decodes (mult 1, 0) to it and encodes it as
(mult 0, 255)).

Decoding validates: a wrong length, an unknown type or protocol version, a pack of the wrong size or
content, or a field outside its defined range raises :class:`RidError` naming the field; nothing is
half-decoded.
"""

from __future__ import annotations

import math
import struct

import numpy as np

MESSAGE_SIZE = 25
PROTOCOL_VERSION = 2  # F3411-22a (0: F3411-19, 1: prEN 4709-002 P1)
BASIC_ID, LOCATION, AUTH, SELF_ID, SYSTEM, OPERATOR_ID, PACK = 0, 1, 2, 3, 4, 5, 15
TYPE_NAMES = {BASIC_ID: "Basic ID", LOCATION: "Location", AUTH: "Authentication", SELF_ID: "Self-ID",
              SYSTEM: "System", OPERATOR_ID: "Operator ID", PACK: "Message Pack"}
PACK_MAX_MESSAGES = 9  # 3 + 9 x 25 = 228 bytes (BT5 / Wi-Fi)
PACK_LIMITS = {BASIC_ID: 2, LOCATION: 1, AUTH: 16, SELF_ID: 1, SYSTEM: 1, OPERATOR_ID: 1}

# opendroneid.h limits and "unknown" values
INV_DIR, MAX_DIR = 361.0, 360.0
INV_SPEED_H, MAX_SPEED_H = 255.0, 254.25
INV_SPEED_V, MAX_SPEED_V = 63.0, 62.0
MIN_ALT, MAX_ALT = -1000.0, 31767.5  # unknown altitude is MIN_ALT (encodes 0)
MAX_TIMESTAMP_S, INV_TIMESTAMP = 3600.0, 0xFFFF
MAX_AREA_RADIUS = 2550
SPEED_DIV = (np.float32(0.25), np.float32(0.75))
SPEED_MULT_THRESHOLD = np.float32(255) * SPEED_DIV[0]  # 63.75 m/s
VSPEED_DIV = np.float32(0.5)
ALT_DIV, ALT_ADDER = np.float32(0.5), np.float32(1000)
LATLON_MULT = 10_000_000

# enumerations (ranges a valid message stays inside)
ID_TYPES = 5  # 0 none, 1 serial (CTA-2063-A), 2 CAA registration, 3 UTM UUID, 4 specific session ID
STATUSES = 5  # 0 undeclared, 1 ground, 2 airborne, 3 emergency, 4 remote ID system failure
HORIZ_ACC, VERT_ACC, SPEED_ACC = 13, 7, 5  # 0..12, 0..6, 0..4
OPERATOR_LOCATION_TYPES = 3  # 0 take-off, 1 live GNSS, 2 fixed
CLASSIFICATION_TYPES = 2  # 0 undeclared, 1 EU
CATEGORIES_EU, CLASSES_EU = 4, 8


class RidError(ValueError):
    """A message that cannot be encoded or decoded; ``field`` names what is wrong."""

    def __init__(self, field: str, problem: str) -> None:
        super().__init__(f"{field}: {problem}")
        self.field = field


# -- the reference's arithmetic -----------------------------------------------------------------------
def c_round(x: float) -> int:
    """C ``round``: to the nearest integer, halves away from zero (Python's round() goes to even)."""
    a = abs(x)
    r = math.floor(a)
    if a - r >= 0.5:  # exact for doubles: a - floor(a) has no rounding error
        r += 1
    return int(math.copysign(r, x))


def c_roundf(x: np.float32) -> int:
    """C ``roundf`` on a single-precision value."""
    x = np.float32(x)
    a = np.abs(x)
    r = np.floor(a)
    if np.float32(a - r) >= np.float32(0.5):
        r = r + np.float32(1)
    return int(math.copysign(float(r), float(x)))


def _clamp(v: int, lo: int, hi: int) -> int:
    return lo if v < lo else hi if v > hi else v


def _f32(x: float) -> np.float32:
    return np.float32(x)


def _out(x: np.float32) -> float:
    """A float32 as the shortest decimal that gives back the same float32."""
    return float(np.format_float_positional(np.float32(x), unique=True))


def encode_direction(deg: float) -> tuple[int, int]:
    d = c_roundf(_f32(deg))
    if d == 360:  # north, not "360"
        d = 0
    return (d - 180, 1) if d >= 180 else (d, 0)


def decode_direction(enc: int, ew: int) -> float:
    return float(enc + 180) if ew else float(enc)


def encode_speed_h(v: float) -> tuple[int, int]:
    v = _f32(v)
    if v <= SPEED_MULT_THRESHOLD:
        return _clamp(c_roundf(v / SPEED_DIV[0]), 0, 255), 0
    return _clamp(c_roundf(np.float32(v - SPEED_MULT_THRESHOLD) / SPEED_DIV[1]), 0, 255), 1


def decode_speed_h(enc: int, mult: int) -> float:
    if mult:
        return _out(np.float32(enc) * SPEED_DIV[1] + SPEED_MULT_THRESHOLD)
    return _out(np.float32(enc) * SPEED_DIV[0])


def encode_speed_v(v: float) -> int:
    return _clamp(int(_f32(v) / VSPEED_DIV), -128, 127)  # the cast truncates toward zero


def decode_speed_v(enc: int) -> float:
    return _out(np.float32(enc) * VSPEED_DIV)


def encode_latlon(deg: float) -> int:
    return _clamp(c_round(deg * LATLON_MULT), -180 * LATLON_MULT, 180 * LATLON_MULT)


def decode_latlon(enc: int) -> float:
    return enc / LATLON_MULT


def encode_altitude(m: float) -> int:
    return _clamp(int(np.float32(_f32(m) + ALT_ADDER) / ALT_DIV), 0, 0xFFFF)  # truncating cast


def decode_altitude(enc: int) -> float:
    return _out(np.float32(np.float32(enc) * ALT_DIV) - ALT_ADDER)


def encode_timestamp(s: float) -> int:
    if s == INV_TIMESTAMP:
        return INV_TIMESTAMP
    return _clamp(c_roundf(np.float32(_f32(s) * np.float32(10))), 0, 36000)


def decode_timestamp(enc: int) -> float:
    return float(INV_TIMESTAMP) if enc == INV_TIMESTAMP else _out(np.float32(enc) / np.float32(10))


def encode_area_radius(m: int) -> int:
    return _clamp(int(m) // 10, 0, 255)


# -- input checks (naming the field) ------------------------------------------------------------------
def _int(msg: dict, name: str, lo: int, hi: int, default: int = 0) -> int:
    v = msg.get(name, default)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or (isinstance(v, float) and not v.is_integer()):
        raise RidError(name, f"expected an integer, got {v!r}")
    v = int(v)
    if not lo <= v <= hi:
        raise RidError(name, f"{v} is outside {lo}..{hi}")
    return v


def _num(msg: dict, name: str, lo: float, hi: float, default: float, unknown: float | None = None) -> float:
    v = msg.get(name, default)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise RidError(name, f"expected a finite number, got {v!r}")
    if not (lo <= v <= hi or (unknown is not None and v == unknown)):
        extra = f" (or {unknown:g}: unknown)" if unknown is not None else ""
        raise RidError(name, f"{v} is outside {lo:g}..{hi:g}{extra}")
    return float(v)


def _text(msg: dict, name: str, size: int) -> bytes:
    v = msg.get(name, "")
    if not isinstance(v, str):
        raise RidError(name, f"expected text, got {v!r}")
    try:
        b = v.encode("ascii")
    except UnicodeEncodeError:
        raise RidError(name, "only ASCII characters can be broadcast") from None
    if len(b) > size:
        raise RidError(name, f"{len(b)} characters; at most {size}")
    if any(c < 0x20 or c > 0x7E for c in b):
        raise RidError(name, "only printable ASCII characters can be broadcast")
    return b.ljust(size, b"\0")


def _data(msg: dict, name: str, size: int) -> bytes:
    v = msg.get(name, "")
    if not isinstance(v, str):
        raise RidError(name, f"expected hex bytes, got {v!r}")
    try:
        b = bytes.fromhex(v)
    except ValueError:
        raise RidError(name, f"{v!r} is not hex") from None
    if len(b) > size:
        raise RidError(name, f"{len(b)} bytes; this page holds at most {size}")
    return b.ljust(size, b"\0")


def _header(kind: int) -> int:
    return (kind << 4) | PROTOCOL_VERSION


# -- encoders -----------------------------------------------------------------------------------------
BINARY_ID_TYPES = (3, 4)  # UTM-assigned UUID, Specific Session ID: binary UAS IDs (F3411-22a), as hex in JSON


def _enc_basic_id(m: dict) -> bytes:
    id_type = _int(m, "IDType", 0, ID_TYPES - 1)
    b1 = (id_type << 4) | _int(m, "UAType", 0, 15)
    uasid = _data(m, "UASID", 20) if id_type in BINARY_ID_TYPES else _text(m, "UASID", 20)
    return bytes([_header(BASIC_ID), b1]) + uasid + bytes(3)


def _enc_location(m: dict) -> bytes:
    status = _int(m, "Status", 0, STATUSES - 1)
    height_type = _int(m, "HeightType", 0, 1)
    direction, ew = encode_direction(_num(m, "Direction", 0.0, MAX_DIR, INV_DIR, INV_DIR))
    speed, mult = encode_speed_h(_num(m, "SpeedHorizontal", 0.0, MAX_SPEED_H, INV_SPEED_H, INV_SPEED_H))
    vspeed = encode_speed_v(_num(m, "SpeedVertical", -MAX_SPEED_V, MAX_SPEED_V, INV_SPEED_V, INV_SPEED_V))
    lat = encode_latlon(_num(m, "Latitude", -90.0, 90.0, 0.0))
    lon = encode_latlon(_num(m, "Longitude", -180.0, 180.0, 0.0))
    alts = [encode_altitude(_num(m, f, MIN_ALT, MAX_ALT, MIN_ALT)) for f in ("AltitudeBaro", "AltitudeGeo", "Height")]
    acc1 = (_int(m, "VertAccuracy", 0, VERT_ACC - 1) << 4) | _int(m, "HorizAccuracy", 0, HORIZ_ACC - 1)
    acc2 = (_int(m, "BaroAccuracy", 0, VERT_ACC - 1) << 4) | _int(m, "SpeedAccuracy", 0, SPEED_ACC - 1)
    ts = encode_timestamp(_num(m, "TimeStamp", 0.0, MAX_TIMESTAMP_S, INV_TIMESTAMP, INV_TIMESTAMP))
    tsacc = _int(m, "TSAccuracy", 0, 15)
    b1 = (status << 4) | (height_type << 2) | (ew << 1) | mult
    return struct.pack("<BBBBbiiHHHBBHBB", _header(LOCATION), b1, direction, speed, vspeed, lat, lon, *alts,
                       acc1, acc2, ts, tsacc & 0x0F, 0)


def _enc_auth(m: dict) -> bytes:
    page = _int(m, "DataPage", 0, 15)
    b1 = (_int(m, "AuthType", 0, 15) << 4) | page
    if page == 0:
        return struct.pack("<BBBBI", _header(AUTH), b1, _int(m, "LastPageIndex", 0, 15), _int(m, "Length", 0, 255),
                           _int(m, "Timestamp", 0, 0xFFFFFFFF)) + _data(m, "AuthData", 17)
    return bytes([_header(AUTH), b1]) + _data(m, "AuthData", 23)


def _enc_self_id(m: dict) -> bytes:
    return bytes([_header(SELF_ID), _int(m, "DescType", 0, 255)]) + _text(m, "Desc", 23)


def _enc_system(m: dict) -> bytes:
    b1 = (_int(m, "ClassificationType", 0, CLASSIFICATION_TYPES - 1) << 2) \
        | _int(m, "OperatorLocationType", 0, OPERATOR_LOCATION_TYPES - 1)
    lat = encode_latlon(_num(m, "OperatorLatitude", -90.0, 90.0, 0.0))
    lon = encode_latlon(_num(m, "OperatorLongitude", -180.0, 180.0, 0.0))
    count = _int(m, "AreaCount", 0, 0xFFFF, 1)
    radius = encode_area_radius(_int(m, "AreaRadius", 0, MAX_AREA_RADIUS))
    ceiling = encode_altitude(_num(m, "AreaCeiling", MIN_ALT, MAX_ALT, MIN_ALT))
    floor = encode_altitude(_num(m, "AreaFloor", MIN_ALT, MAX_ALT, MIN_ALT))
    eu = (_int(m, "CategoryEU", 0, CATEGORIES_EU - 1) << 4) | _int(m, "ClassEU", 0, CLASSES_EU - 1)
    alt = encode_altitude(_num(m, "OperatorAltitudeGeo", MIN_ALT, MAX_ALT, MIN_ALT))
    ts = _int(m, "Timestamp", 0, 0xFFFFFFFF)
    return struct.pack("<BBiiHBHHBHIB", _header(SYSTEM), b1, lat, lon, count, radius, ceiling, floor, eu, alt, ts, 0)


def _enc_operator_id(m: dict) -> bytes:
    return bytes([_header(OPERATOR_ID), _int(m, "OperatorIdType", 0, 255)]) + _text(m, "OperatorId", 20) + bytes(3)


def _enc_pack(m: dict) -> bytes:
    msgs = m.get("Messages")
    if not isinstance(msgs, list) or not 1 <= len(msgs) <= PACK_MAX_MESSAGES:
        raise RidError("Messages", f"a pack holds 1..{PACK_MAX_MESSAGES} messages")
    body = []
    for i, sub in enumerate(msgs):
        try:
            raw = encode(sub)
        except RidError as e:
            raise RidError(f"Messages[{i}].{e.field}", str(e).split(": ", 1)[1]) from None
        if raw[0] >> 4 == PACK:
            raise RidError(f"Messages[{i}].MessageType", "a pack cannot hold a pack")
        body.append(raw)
    _check_pack_content([raw[0] >> 4 for raw in body])
    return bytes([_header(PACK), MESSAGE_SIZE, len(body)]) + b"".join(body)


def _check_pack_content(kinds: list[int]) -> None:
    for kind, limit in PACK_LIMITS.items():
        if kinds.count(kind) > limit:
            raise RidError("Messages", f"{kinds.count(kind)} {TYPE_NAMES[kind]} messages; a pack holds at most {limit}")


ENCODERS = {BASIC_ID: _enc_basic_id, LOCATION: _enc_location, AUTH: _enc_auth, SELF_ID: _enc_self_id,
            SYSTEM: _enc_system, OPERATOR_ID: _enc_operator_id, PACK: _enc_pack}


def encode(msg: dict) -> bytes:
    """One message (or pack) to its bytes."""
    if not isinstance(msg, dict):
        raise RidError("(message)", f"expected an object, got {type(msg).__name__}")
    kind = msg.get("MessageType")
    if kind not in ENCODERS or isinstance(kind, bool):
        raise RidError("MessageType", f"{kind!r}; expected one of {', '.join(map(str, ENCODERS))}")
    return ENCODERS[kind](msg)


# -- decoders -----------------------------------------------------------------------------------------
def _check(ok: bool, field: str, problem: str) -> None:
    if not ok:
        raise RidError(field, problem)


def _dec_text(raw: bytes, field: str) -> str:
    s = raw.split(b"\0", 1)[0]
    _check(all(0x20 <= c <= 0x7E for c in s), field, "not printable ASCII")
    return s.decode("ascii")


def _dec_basic_id(b: bytes) -> dict:
    id_type, ua_type = b[1] >> 4, b[1] & 0x0F
    _check(id_type < ID_TYPES, "IDType", f"{id_type} is not defined (0..{ID_TYPES - 1})")
    if id_type in BINARY_ID_TYPES:  # binary: hex, without the zero padding (encode restores it)
        return {"IDType": id_type, "UAType": ua_type, "UASID": b[2:22].rstrip(b"\0").hex()}
    return {"IDType": id_type, "UAType": ua_type, "UASID": _dec_text(b[2:22], "UASID")}


def _dec_location(b: bytes) -> dict:
    (_, b1, direction, speed, vspeed, lat, lon, alt_baro, alt_geo, height, acc1, acc2, ts, tsacc,
     _) = struct.unpack("<BBBBbiiHHHBBHBB", b)
    status, height_type, ew, mult = b1 >> 4, (b1 >> 2) & 1, (b1 >> 1) & 1, b1 & 1
    _check(status < STATUSES, "Status", f"{status} is not defined (0..{STATUSES - 1})")
    _check(direction < 180 or (ew and direction == 181), "Direction", f"encoded {direction} with E-W bit {ew}")
    _check(abs(vspeed) <= 124 or vspeed == 126, "SpeedVertical", f"encoded {vspeed} is beyond +-62 m/s")
    _check(abs(lat) <= 90 * LATLON_MULT, "Latitude", f"{lat / LATLON_MULT} deg")
    _check(abs(lon) <= 180 * LATLON_MULT, "Longitude", f"{lon / LATLON_MULT} deg")
    horiz, vert, baro, speed_acc = acc1 & 0x0F, acc1 >> 4, acc2 >> 4, acc2 & 0x0F
    _check(horiz < HORIZ_ACC, "HorizAccuracy", f"{horiz} is not defined (0..{HORIZ_ACC - 1})")
    _check(vert < VERT_ACC, "VertAccuracy", f"{vert} is not defined (0..{VERT_ACC - 1})")
    _check(baro < VERT_ACC, "BaroAccuracy", f"{baro} is not defined (0..{VERT_ACC - 1})")
    _check(speed_acc < SPEED_ACC, "SpeedAccuracy", f"{speed_acc} is not defined (0..{SPEED_ACC - 1})")
    _check(ts <= 36000 or ts == INV_TIMESTAMP, "TimeStamp", f"encoded {ts} is past the hour")
    return {"Status": status, "Direction": decode_direction(direction, ew), "SpeedHorizontal": decode_speed_h(speed, mult),
            "SpeedVertical": decode_speed_v(vspeed), "Latitude": decode_latlon(lat), "Longitude": decode_latlon(lon),
            "AltitudeBaro": decode_altitude(alt_baro), "AltitudeGeo": decode_altitude(alt_geo), "HeightType": height_type,
            "Height": decode_altitude(height), "HorizAccuracy": horiz, "VertAccuracy": vert, "BaroAccuracy": baro,
            "SpeedAccuracy": speed_acc, "TSAccuracy": tsacc & 0x0F, "TimeStamp": decode_timestamp(ts)}


def _dec_auth(b: bytes) -> dict:
    out = {"AuthType": b[1] >> 4, "DataPage": b[1] & 0x0F}
    if out["DataPage"] == 0:
        last, length, ts = struct.unpack("<BBI", b[2:8])
        _check(last <= 15, "LastPageIndex", f"{last}: an authentication has at most 16 pages (0..15)")
        out.update(LastPageIndex=last, Length=length, Timestamp=ts, AuthData=b[8:25].hex())
    else:
        out["AuthData"] = b[2:25].hex()
    return out


def _dec_self_id(b: bytes) -> dict:
    return {"DescType": b[1], "Desc": _dec_text(b[2:25], "Desc")}


def _dec_system(b: bytes) -> dict:
    _, b1, lat, lon, count, radius, ceiling, floor, eu, alt, ts, _ = struct.unpack("<BBiiHBHHBHIB", b)
    loc_type, cls = b1 & 0x03, (b1 >> 2) & 0x07
    _check(loc_type < OPERATOR_LOCATION_TYPES, "OperatorLocationType", f"{loc_type} is not defined (0..2)")
    _check(cls < CLASSIFICATION_TYPES, "ClassificationType", f"{cls} is not defined (0..1)")
    _check(abs(lat) <= 90 * LATLON_MULT, "OperatorLatitude", f"{lat / LATLON_MULT} deg")
    _check(abs(lon) <= 180 * LATLON_MULT, "OperatorLongitude", f"{lon / LATLON_MULT} deg")
    cat, cls_eu = eu >> 4, eu & 0x0F
    _check(cat < CATEGORIES_EU, "CategoryEU", f"{cat} is not defined (0..{CATEGORIES_EU - 1})")
    _check(cls_eu < CLASSES_EU, "ClassEU", f"{cls_eu} is not defined (0..{CLASSES_EU - 1})")
    return {"OperatorLocationType": loc_type, "ClassificationType": cls, "OperatorLatitude": decode_latlon(lat),
            "OperatorLongitude": decode_latlon(lon), "AreaCount": count, "AreaRadius": radius * 10,
            "AreaCeiling": decode_altitude(ceiling), "AreaFloor": decode_altitude(floor), "CategoryEU": cat,
            "ClassEU": cls_eu, "OperatorAltitudeGeo": decode_altitude(alt), "Timestamp": ts}


def _dec_operator_id(b: bytes) -> dict:
    return {"OperatorIdType": b[1], "OperatorId": _dec_text(b[2:22], "OperatorId")}


DECODERS = {BASIC_ID: _dec_basic_id, LOCATION: _dec_location, AUTH: _dec_auth, SELF_ID: _dec_self_id,
            SYSTEM: _dec_system, OPERATOR_ID: _dec_operator_id}


def decode(raw: bytes) -> dict:
    """One message (25 bytes) or pack (3 + 25 N bytes) to its fields; RidError if it is not valid."""
    if not isinstance(raw, (bytes, bytearray, memoryview)):
        raise RidError("(message)", f"expected bytes, got {type(raw).__name__}")
    raw = bytes(raw)
    _check(len(raw) >= 1, "(length)", "empty")
    kind, version = raw[0] >> 4, raw[0] & 0x0F
    _check(kind in DECODERS or kind == PACK, "MessageType", f"{kind} is not a message type")
    _check(version == PROTOCOL_VERSION, "ProtoVersion", f"{version}; this decoder reads version {PROTOCOL_VERSION}")
    head = {"MessageType": kind, "ProtoVersion": version}
    if kind != PACK:
        _check(len(raw) == MESSAGE_SIZE, "(length)", f"{len(raw)} bytes; a {TYPE_NAMES[kind]} message has 25")
        return head | DECODERS[kind](raw)
    _check(len(raw) >= 3, "(length)", f"{len(raw)} bytes; a pack has 3 + 25 N")
    _check(raw[1] == MESSAGE_SIZE, "SingleMessageSize", f"{raw[1]}; must be 25")
    n = raw[2]
    _check(1 <= n <= PACK_MAX_MESSAGES, "MsgPackSize", f"{n}; a pack holds 1..{PACK_MAX_MESSAGES}")
    _check(len(raw) == 3 + MESSAGE_SIZE * n, "(length)", f"{len(raw)} bytes for {n} messages (need {3 + 25 * n})")
    parts = [raw[3 + MESSAGE_SIZE * i: 3 + MESSAGE_SIZE * (i + 1)] for i in range(n)]
    kinds = [p[0] >> 4 for p in parts]
    for i, k in enumerate(kinds):
        _check(k != PACK, f"Messages[{i}].MessageType", "a pack cannot hold a pack")
    _check_pack_content(kinds)
    messages = []
    for i, p in enumerate(parts):
        try:
            messages.append(decode(p))
        except RidError as e:
            raise RidError(f"Messages[{i}].{e.field}", str(e).split(": ", 1)[1]) from None
    return head | {"SingleMessageSize": MESSAGE_SIZE, "MsgPackSize": n, "Messages": messages}
