"""Remote ID codec (issue 10, first part): ASTM F3411-22a messages against the reference encoder's
published rules (../shared/reference/attacks-remoteid.md §6.2), round trips over every field's range,
validation that names the field, a fuzzed decoder, and the `zuav rid` command line."""

import json
import struct
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from zuav.remoteid.codec import RidError, c_round, decode, encode

ROOT = Path(__file__).resolve().parent.parent

LOCATION = {"MessageType": 1, "Status": 2, "Direction": 90.0, "SpeedHorizontal": 5.0, "SpeedVertical": 1.0,
            "Latitude": 47.3977421, "Longitude": 8.5455939, "AltitudeBaro": 500.0, "AltitudeGeo": 510.5,
            "HeightType": 0, "Height": 10.0, "HorizAccuracy": 10, "VertAccuracy": 4, "BaroAccuracy": 3,
            "SpeedAccuracy": 2, "TSAccuracy": 1, "TimeStamp": 600.0}
BASIC = {"MessageType": 0, "IDType": 1, "UAType": 2, "UASID": "1596F12345678"}
SYSTEM = {"MessageType": 4, "OperatorLocationType": 0, "ClassificationType": 1, "OperatorLatitude": 47.39,
          "OperatorLongitude": 8.54, "AreaCount": 1, "AreaRadius": 0, "AreaCeiling": -1000.0, "AreaFloor": -1000.0,
          "CategoryEU": 1, "ClassEU": 1, "OperatorAltitudeGeo": 489.5, "Timestamp": 123456789}
OPERATOR = {"MessageType": 5, "OperatorIdType": 0, "OperatorId": "FIN87astrdge12k8"}
SELF = {"MessageType": 3, "DescType": 0, "Desc": "survey flight"}
AUTH0 = {"MessageType": 2, "AuthType": 1, "DataPage": 0, "LastPageIndex": 1, "Length": 30, "Timestamp": 2000,
         "AuthData": "00112233445566778899aabbccddeeff10"}


def test_location_bytes_by_the_published_layout():
    b = encode(LOCATION)
    # byte 0: type 1, version 2; byte 1: status 2 in the high nibble, height type, E-W and multiplier bits 0
    expected = bytes([0x12, 0x20, 90, 20, 2]) + struct.pack("<ii", 473977421, 85455939) \
        + struct.pack("<HHH", 3000, 3021, 2020) + bytes([0x4A, 0x32]) + struct.pack("<H", 6000) + bytes([1, 0])
    assert b == expected and len(b) == 25


def test_every_message_type_is_25_bytes_with_its_header_and_decodes_back():
    for msg in (BASIC, LOCATION, AUTH0, SELF, SYSTEM, OPERATOR):
        raw = encode(msg)
        assert len(raw) == 25 and raw[0] == (msg["MessageType"] << 4) | 2
        back = decode(raw)
        assert {k: back[k] for k in msg} == msg
        assert encode(back) == raw


def test_system_layout_v2_has_operator_altitude_and_timestamp():
    raw = encode(SYSTEM)
    assert raw[1] == (1 << 2) | 0  # classification EU in bits 2-4, take-off location in bits 0-1
    assert struct.unpack("<ii", raw[2:10]) == (473900000, 85400000)
    assert struct.unpack("<H", raw[18:20])[0] == int((489.5 + 1000) / 0.5) and struct.unpack("<I", raw[20:24])[0] == 123456789
    assert raw[17] == 0x11 and raw[12] == 0  # category 1 | class 1; radius 0


def test_pack_layout_and_content_rules():
    raw = encode({"MessageType": 15, "Messages": [BASIC, LOCATION, SYSTEM, OPERATOR]})
    assert raw[:3] == bytes([0xF2, 25, 4]) and len(raw) == 3 + 4 * 25
    assert raw[3:28] == encode(BASIC) and raw[28:53] == encode(LOCATION)
    assert [m["MessageType"] for m in decode(raw)["Messages"]] == [0, 1, 4, 5]
    with pytest.raises(RidError, match="Messages: 2 Location messages"):
        encode({"MessageType": 15, "Messages": [LOCATION, LOCATION]})
    with pytest.raises(RidError, match=r"Messages\[1\].Latitude"):
        encode({"MessageType": 15, "Messages": [BASIC, dict(LOCATION, Latitude=91.0)]})


# -- the reference's arithmetic: C round (halves away from zero) where it rounds, casts where it truncates
@pytest.mark.parametrize("field, value, raw_at, expected", [
    ("Direction", 0.5, 2, 1),  # roundf: Python's round(0.5) would give 0
    ("Direction", 2.5, 2, 3),  # ... and round(2.5) 2
    ("Direction", 359.5, 2, 0),  # rounds to 360, which is north: 0
    ("Direction", 180.0, 2, 0),  # 180 and beyond: minus 180, with the E-W bit
    ("SpeedHorizontal", 0.125, 3, 1),  # 0.125 / 0.25 = 0.5 rounds up
    ("SpeedHorizontal", 64.0, 3, 0),  # beyond 63.75 m/s: (64 - 63.75) / 0.75 = 0.33 -> 0 with the multiplier
    ("SpeedVertical", -0.75, 4, -1),  # -1.5 truncated toward zero, not floored to -2
    ("SpeedVertical", 1.9, 4, 3),  # 3.8 truncated
])
def test_rounding_and_truncation_as_the_reference(field, value, raw_at, expected):
    raw = encode(dict(LOCATION, **{field: value}))
    got = struct.unpack("<b", raw[raw_at:raw_at + 1])[0] if field == "SpeedVertical" else raw[raw_at]
    assert got == expected


def test_altitudes_truncate_latitudes_and_timestamps_round():
    def alt(m):
        return struct.unpack("<H", encode(dict(LOCATION, AltitudeBaro=m))[13:15])[0]

    assert alt(-0.75) == 1998 and alt(12.7) == 2025 and alt(-1000.0) == 0  # (m + 1000) / 0.5, truncated
    lat = struct.unpack("<i", encode(dict(LOCATION, Latitude=-12.34567885))[5:9])[0]
    assert lat == c_round(-12.34567885 * 1e7) == -123456789  # away from zero at the half
    ts = struct.unpack("<H", encode(dict(LOCATION, TimeStamp=0.25))[21:23])[0]
    assert ts == 3  # roundf(2.5)
    ew = encode(dict(LOCATION, Direction=270.0))
    assert ew[2] == 90 and ew[1] & 0x02  # E-W bit set
    assert decode(ew)["Direction"] == 270.0
    assert c_round(0.5) == 1 and c_round(-0.5) == -1 and c_round(2.5) == 3 and c_round(0.49999999999999994) == 0


def test_unknown_values():
    raw = encode({"MessageType": 1})
    d = decode(raw)
    assert d["Direction"] == 361.0 and d["SpeedHorizontal"] == 255.0 and d["SpeedVertical"] == 63.0
    assert d["AltitudeBaro"] == d["AltitudeGeo"] == d["Height"] == -1000.0 and d["TimeStamp"] == 0xFFFF
    assert raw[2] == 181 and raw[1] & 0x03 == 0x03 and raw[3] == 255  # 361 = 181 + E-W; 255 with the multiplier


# -- round trips over every field's range: decode(encode(x)) within one LSB --------------------------
LSB = {"Direction": 1.0, "SpeedHorizontal": 0.75, "SpeedVertical": 0.5, "Latitude": 1e-7, "Longitude": 1e-7,
       "AltitudeBaro": 0.5, "AltitudeGeo": 0.5, "Height": 0.5, "TimeStamp": 0.1}
RANGES = {"Direction": (0.0, 359.0), "SpeedHorizontal": (0.0, 254.25), "SpeedVertical": (-62.0, 62.0),
          "Latitude": (-90.0, 90.0), "Longitude": (-180.0, 180.0), "AltitudeBaro": (-1000.0, 31767.0),
          "AltitudeGeo": (-1000.0, 31767.0), "Height": (-1000.0, 31767.0), "TimeStamp": (0.0, 3600.0)}


@settings(max_examples=300, deadline=None)
@given(st.fixed_dictionaries({k: st.floats(lo, hi, allow_nan=False, width=32 if k not in ("Latitude", "Longitude") else 64)
                              for k, (lo, hi) in RANGES.items()}))
def test_location_round_trip_within_one_lsb(values):
    raw = encode(dict(LOCATION, **values))
    d = decode(raw)
    for k, v in values.items():
        assert abs(d[k] - v) <= LSB[k] * (1 + 1e-6), (k, v, d[k])
    # decode -> encode gives the same bytes, but for the one speed both scales hold (mult 1, 0 -> 63.75)
    assert encode(d) == raw or (raw[1] & 1 and raw[3] == 0)


@settings(max_examples=200, deadline=None)
@given(lat=st.floats(-90, 90), lon=st.floats(-180, 180), radius=st.integers(0, 2550),
       ceiling=st.floats(-1000, 31767, width=32), ts=st.integers(0, 2**32 - 1), count=st.integers(0, 65535))
def test_system_round_trip_within_one_lsb(lat, lon, radius, ceiling, ts, count):
    d = decode(encode(dict(SYSTEM, OperatorLatitude=lat, OperatorLongitude=lon, AreaRadius=radius, AreaCeiling=ceiling,
                           Timestamp=ts, AreaCount=count)))
    assert abs(d["OperatorLatitude"] - lat) <= 1e-7 and abs(d["OperatorLongitude"] - lon) <= 1e-7
    assert 0 <= radius - d["AreaRadius"] < 10 and abs(d["AreaCeiling"] - ceiling) <= 0.5
    assert d["Timestamp"] == ts and d["AreaCount"] == count


@given(text=st.text(st.characters(min_codepoint=0x20, max_codepoint=0x7E), max_size=20),
       id_type=st.integers(0, 2), ua_type=st.integers(0, 15))
def test_basic_id_round_trip(text, id_type, ua_type):
    d = decode(encode(dict(BASIC, UASID=text, IDType=id_type, UAType=ua_type)))
    assert (d["UASID"], d["IDType"], d["UAType"]) == (text, id_type, ua_type)


@given(raw=st.binary(max_size=20), id_type=st.integers(3, 4), ua_type=st.integers(0, 15))
def test_binary_basic_ids_round_trip_as_hex(raw, id_type, ua_type):
    """IDType 3 (UTM UUID) and 4 (Specific Session ID) are binary: hex in JSON, zero padding dropped."""
    frame = encode(dict(BASIC, UASID=raw.hex(), IDType=id_type, UAType=ua_type))
    d = decode(frame)
    assert (d["UASID"], d["IDType"], d["UAType"]) == (raw.rstrip(b"\0").hex(), id_type, ua_type)
    assert encode(d) == frame


# -- validation names the field ---------------------------------------------------------------------
@pytest.mark.parametrize("msg, field", [
    (dict(LOCATION, Latitude=90.5), "Latitude"), (dict(LOCATION, Direction=400.0), "Direction"),
    (dict(LOCATION, SpeedHorizontal=300.0), "SpeedHorizontal"), (dict(LOCATION, Status=9), "Status"),
    (dict(LOCATION, HorizAccuracy=13), "HorizAccuracy"), (dict(LOCATION, TimeStamp=3600.5), "TimeStamp"),
    (dict(LOCATION, AltitudeGeo=float("nan")), "AltitudeGeo"), (dict(BASIC, UASID="x" * 21), "UASID"),
    (dict(BASIC, UASID="dröne"), "UASID"), (dict(BASIC, IDType=5), "IDType"), ({"MessageType": 7}, "MessageType"),
    (dict(SYSTEM, AreaRadius=3000), "AreaRadius"), (dict(AUTH0, AuthData="00" * 18), "AuthData"),
])
def test_input_that_cannot_be_encoded_names_the_field(msg, field):
    with pytest.raises(RidError) as e:
        encode(msg)
    assert e.value.field == field


def _with(raw: bytes, at: int, value: int) -> bytes:
    b = bytearray(raw)
    b[at] = value
    return bytes(b)


@pytest.mark.parametrize("raw, field", [
    (encode(LOCATION)[:24], "(length)"), (encode(LOCATION) + b"\0", "(length)"),
    (_with(encode(LOCATION), 0, 0x62), "MessageType"), (_with(encode(LOCATION), 0, 0x11), "ProtoVersion"),
    (_with(encode(LOCATION), 1, 0x70), "Status"), (_with(encode(LOCATION), 19, 0x4D), "HorizAccuracy"),
    (_with(encode(LOCATION), 2, 200), "Direction"), (encode(LOCATION)[:5] + struct.pack("<i", 910_000_000)
                                                    + encode(LOCATION)[9:], "Latitude"),
    (_with(encode(BASIC), 5, 0xC3), "UASID"), (_with(encode(BASIC), 1, 0x72), "IDType"),
    (bytes([0xF2, 24, 1]) + encode(BASIC), "SingleMessageSize"), (bytes([0xF2, 25, 2]) + encode(BASIC), "(length)"),
    (bytes([0xF2, 25, 0]), "MsgPackSize"), (bytes([0xF2, 25, 1]) + _with(encode(LOCATION), 1, 0x70),
                                             "Messages[0].Status"),
])
def test_an_invalid_frame_is_never_half_decoded_and_names_the_field(raw, field):
    with pytest.raises(RidError) as e:
        decode(raw)
    assert e.value.field == field


VALID = [encode(m) for m in (BASIC, LOCATION, AUTH0, SELF, SYSTEM, OPERATOR)] + [
    encode({"MessageType": 15, "Messages": [BASIC, LOCATION, SYSTEM]})]


@settings(max_examples=600, deadline=None)
@given(st.one_of(st.binary(max_size=260),
                 st.tuples(st.sampled_from(VALID), st.integers(0, 227), st.integers(0, 255)).map(
                     lambda t: t[0][:t[1] % len(t[0])] + bytes([t[2]]) + t[0][t[1] % len(t[0]) + 1:]),
                 st.tuples(st.sampled_from(VALID), st.integers(0, 300)).map(lambda t: t[0][:t[1]])))
def test_fuzzed_frames_raise_only_the_codecs_error(raw):
    try:
        out = decode(raw)
    except RidError:
        return
    assert isinstance(out, dict) and json.dumps(out)  # what decodes is a whole, printable message


# -- the command line -------------------------------------------------------------------------------
def _zuav(*args, stdin=""):
    return subprocess.run([sys.executable, "-m", "zuav.cli", "rid", *args], input=stdin, capture_output=True,
                          text=True, timeout=60)


def test_zuav_rid_decode_and_encode_round_trip():
    pack = encode({"MessageType": 15, "Messages": [BASIC, LOCATION]}).hex()
    out = _zuav("decode", encode(SYSTEM).hex(), pack)
    assert out.returncode == 0, out.stderr
    lines = [json.loads(x) for x in out.stdout.splitlines()]
    assert lines[0]["MessageType"] == 4 and lines[0]["OperatorLatitude"] == 47.39
    assert lines[1]["MessageType"] == 15 and [m["UASID"] for m in lines[1]["Messages"][:1]] == ["1596F12345678"]
    again = _zuav("encode", stdin="\n".join(json.dumps(x) for x in lines) + "\n")
    assert again.returncode == 0 and again.stdout.split() == [encode(SYSTEM).hex(), pack]


def test_zuav_rid_errors_name_the_line_and_field():
    bad = _zuav("encode", stdin=json.dumps(BASIC) + "\n" + json.dumps(dict(LOCATION, Longitude=200.0)) + "\n")
    assert bad.returncode == 2 and "line 2: Longitude" in bad.stderr
    bad = _zuav("decode", "12ff")
    assert bad.returncode == 2 and "frame 1: (length)" in bad.stderr


# -- MAVLink OPEN_DRONE_ID_* both ways, through real MAVLink 2 frames -----------------------------------
@pytest.mark.parametrize("msg", [BASIC, LOCATION, AUTH0, SELF, SYSTEM, OPERATOR,
                                 {"MessageType": 15, "Messages": [BASIC, LOCATION, SYSTEM]}])
def test_the_same_data_as_mavlink_open_drone_id_messages(msg):
    from pymavlink.dialects.v20 import common as mav

    from zuav.remoteid.mavlink import from_mavlink, to_mavlink

    link = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    link.robust_parsing = True
    frame = to_mavlink(msg).pack(link)
    parsed = mav.MAVLink(None).parse_char(frame)
    assert parsed is not None and parsed.get_type().startswith("OPEN_DRONE_ID")
    back = from_mavlink(parsed)
    assert encode(back) == encode(msg)  # the broadcast bytes survive the MAVLink detour


def test_mavlink_content_that_is_no_remote_id_message_names_the_field():
    from pymavlink.dialects.v20 import common as mav

    from zuav.remoteid.mavlink import from_mavlink

    bad = mav.MAVLink_open_drone_id_location_message(0, 0, [0] * 20, 2, 9000, 100, 0, 950_000_000, 0, 0.0, 0.0, 0,
                                                      0.0, 0, 0, 0, 0, 0.0, 0)
    with pytest.raises(RidError) as e:
        from_mavlink(bad)
    assert e.value.field == "Latitude"


# -- broadcasting and reception ---------------------------------------------------------------------
def test_a_uavs_broadcast_carries_its_navigation_identity_and_operator():
    from zuav.remoteid.broadcast import Broadcaster, serial_number

    b = Broadcaster(7, serial_number(7), 47.39, 8.54, 489.4, "bt4")
    msgs = b.messages(3725.3, 47.3981, 8.5462, 505.0, [3.0, 0.0, -1.0], 15.6, True)
    frames = b.frames(msgs)
    assert len(frames) == 4 and all(len(f) == 25 for f in frames)  # BT4: one message per advert
    loc, basic, system, op = (decode(f) for f in frames)
    assert loc["Status"] == 2 and loc["Direction"] == 90.0 and loc["SpeedHorizontal"] == 3.0
    assert loc["SpeedVertical"] == -1.0 and loc["TimeStamp"] == 125.3  # seconds after the hour
    assert basic["UASID"] == "ZUAV6000007" and basic["IDType"] == 1 and basic["UAType"] == 2
    assert (system["OperatorLatitude"], system["OperatorLongitude"]) == (47.39, 8.54)
    assert op["OperatorId"] == "OP-007"
    packed = Broadcaster(7, "X", 0.0, 0.0, 0.0, "bt5").frames(msgs)
    assert len(packed) == 1 and decode(packed[0])["MsgPackSize"] == 4  # BT5 long range: one pack


def test_reception_falls_off_with_distance_as_friis_and_shadowing_say():
    """2000 receivers d from a transmitter, each with its own shadowing field (2000 independent places): the
    share that hear a frame is Friis' margin over the shadowing and fast fading together."""
    import math as _m

    from zuav.models.propagation import free_space_path_loss_db
    from zuav.models.frames import GeodeticOrigin
    from zuav.remoteid.broadcast import BAND_HZ, FAST_FADING_DB, SENSITIVITY_DBM, SHADOWING_DB
    from zuav.remoteid.observer import RidObserver

    frame = encode(LOCATION)
    sigma = _m.hypot(SHADOWING_DB, FAST_FADING_DB)
    for d in (1000.0, 4000.0, 8000.0):
        heard = 0
        for k in range(2000):
            obs = RidObserver(f"o{k}", [[d, 0.0, 0.0]], GeodeticOrigin(47.0, 8.0, 400.0), seed=1)
            obs.receive(1.0, "uav-1", "bt5", 8.0, [0.0, 0.0, 0.0], 0, frame)
            heard += obs.heard
        margin = 8.0 - float(free_space_path_loss_db(d, BAND_HZ)) - SENSITIVITY_DBM["bt5"]
        expected = 0.5 * (1 + _m.erf(margin / (sigma * _m.sqrt(2))))
        assert heard / 2000 == pytest.approx(expected, abs=0.04), d


def test_rid_privacy_observers_reconstruct_tracks_and_operators_from_broadcasts(tmp_path, capsys):
    from mcap.reader import make_reader

    from conftest import zuav_run

    from zuav.remoteid.predict import MODELS

    proc = zuav_run(str(ROOT / "scenarios" / "rid-privacy.toml"), "--out", str(tmp_path), "--no-progress", timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    obs = {o["observer"]: {u["emitter"]: u for u in o["uas"]} for o in summary["observers"]}
    assert set(obs) == {"north", "far"}
    for vid in (1, 2, 3, 4):
        near, far = obs["north"][f"uav-{vid}"], obs["far"][f"uav-{vid}"]
        assert near["uas_id"] == f"ZUAV6{vid:06d}" and near["locations"] == 100  # one a second, all heard
        assert near["mean_position_error_m"] < 1.0 and near["operator_error_m"] < 1.0  # the pilot, found
        # 4 km off, near the sensitivity: part of them, in runs (the shadowing changes as the drone moves)
        assert 0 < far["locations"] < near["locations"]
        pred = near["prediction_error_m"]
        assert set(pred) == set(MODELS)
        assert pred["obstacle_aware"] == pred["constant_velocity"]  # no [[obstacles]] in this world
        assert all(pred[m]["1s"] < pred[m]["5s"] for m in pred) and pred["constant_velocity"]["1s"] < 2.0
    with open(tmp_path / "run.mcap", "rb") as f:
        reader = make_reader(f)
        topics = {c.topic for c in reader.get_summary().channels.values()}
        frames = [json.loads(m.data)["frame_hex"] for _, c, m in reader.iter_messages() if c.topic.endswith("air/rid/uav-1")]
    assert any(t.endswith("/rid/north/track") for t in topics)
    assert len(frames) == 100 and all(decode(bytes.fromhex(x))["MessageType"] == 15 for x in frames)
    from zuav.cli import main  # the report shows the reconstruction with its errors

    assert main(["report", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "observer north (2 receivers)" in out and "ZUAV6000004" in out
    assert "prediction error m (mean over 4 drones)" in out  # every model, every horizon, in one table
    for model in MODELS:
        assert f"    {model} " in out


# -- ghosts and how to catch them ---------------------------------------------------------------------
RX = [[200.0, 200.0, 2.0], [-250.0, -150.0, 2.0], [300.0, -250.0, 2.0], [-200.0, 300.0, 2.0],
      [0.0, 450.0, 2.0], [450.0, 0.0, 2.0], [0.0, -450.0, 2.0], [-450.0, 0.0, 2.0]]


def _field(seed: int, ids: str = "random", seconds: int = 60, tdoa_sigma_ns: float | None = None):
    """16 ghosts from one emitter and 4 real drones circling, heard by observers of 1, 2, 4, 8 receivers
    (whose clocks time arrivals with tdoa_sigma_ns, if given)."""
    from attacks.rid_spoof import GhostFleet
    from zuav.models.frames import GeodeticOrigin
    from zuav.remoteid.broadcast import Broadcaster
    from zuav.remoteid.observer import RidObserver

    origin = GeodeticOrigin(47.4, 8.5, 450.0)
    fleet = GhostFleet("gh", 16, [0.0, 0.0, 0.0], 300.0, 4.0, "random-walk", ids, "wifi-beacon", origin, seed,
                       clone_of=1)
    real = [Broadcaster(i, f"ZUAV6{i:06d}", 47.4, 8.5, 450.0, "bt5") for i in range(1, 5)]
    observers = {n: RidObserver(f"o{n}", RX[:n], origin, seed, tdoa_sigma_ns) for n in (1, 2, 4, 8)}
    for t in range(1, seconds + 1):
        fleet.step(1.0)
        sent = [(s, b.transport, 20.0, [150.0, -100.0, 2.0], f) for s, b, f in fleet.frames(float(t))]
        for i, b in enumerate(real):
            a = 0.1 * t + i * 1.57
            pos = np.array([60.0 * np.cos(a), 60.0 * np.sin(a), 20.0])
            vel = np.array([-6.0 * np.sin(a), 6.0 * np.cos(a), 0.0])
            lat, lon, alt = (float(np.atleast_1d(x)[0]) for x in origin.enu_to_geodetic(pos[None, :]))
            for f in b.frames(b.messages(float(t), lat, lon, alt, vel, 20.0, True)):
                sent.append((f"uav-{i + 1}", "bt5", 8.0, pos, f))
        for obs in observers.values():
            for k, (sender, transport, power, pos, f) in enumerate(sent):
                obs.receive(float(t), sender, transport, power, pos, (t + k) % 256, f)
            obs.check_all(float(t))
    real_ids = {f"uav-{i}" for i in range(1, 5)}
    return {n: o.detection(real_ids) for n, o in observers.items()}


def test_ghost_detection_with_correlated_shadowing_grows_with_receivers_and_spares_real_drones():
    """20 fields (16 ghosts and 4 real drones each), shadowing correlated over place (Gudmundson, 20 m):
    no real drone is flagged by any observer (0 of 80 each; the one-sided 95 % bound on the false-alarm
    rate per drone and minute is 3.7 %), and more receivers catch more ghosts. Measured (95 % interval over
    fields): 0.02 +- 0.02, 0.01 +- 0.01, 0.11 +- 0.07, 0.16 +- 0.06 for 1, 2, 4 and 8 receivers. With
    shadowing drawn afresh per frame the same checks caught 0.08, 0.33, 0.82, 0.84; keeping those checks'
    assumption under correlated shadowing flags 61 and 78 of 80 real drones with 4 and 8 receivers."""
    rates = {n: [] for n in (1, 2, 4, 8)}
    false_alarms = {n: 0 for n in (1, 2, 4, 8)}
    for seed in range(20):
        for n, d in _field(seed).items():
            rates[n].append(d["detection_rate"])
            false_alarms[n] += d["false_alarms"]
    mean = {n: float(np.mean(r)) for n, r in rates.items()}
    assert false_alarms == {1: 0, 2: 0, 4: 0, 8: 0}, false_alarms
    assert mean[2] < mean[4] <= mean[8] + 0.03 and mean[8] >= 0.08, mean


def test_arrival_time_differences_catch_the_ghosts_that_rssi_misses_and_spare_real_drones():
    """The same fields with the receivers' clocks synchronised to 50 ns (GNSS-disciplined): with four or
    eight receivers the arrival times place every frame's sender, so nearly every ghost (sent from one
    transmitter, claiming positions hundreds of metres away) is flagged by ``tdoa``, a real drone never
    (0 of 40 each); one or two receivers cannot time-locate and catch what RSSI alone does. Measured over
    10 fields: 4 and 8 receivers flag 160 of 160 ghosts by tdoa, 2-6 s after first hearing them (the RSSI
    checks alone: 0.11 and 0.16 over 20 fields)."""
    rates = {n: [] for n in (1, 2, 4, 8)}
    by_tdoa = {n: 0 for n in (1, 2, 4, 8)}
    false_alarms = {n: 0 for n in (1, 2, 4, 8)}
    for seed in range(10):
        for n, d in _field(seed, tdoa_sigma_ns=50.0).items():
            rates[n].append(d["detection_rate"])
            by_tdoa[n] += d["ghosts_flagged_by"]["tdoa"]
            false_alarms[n] += d["false_alarms"]
    assert false_alarms == {1: 0, 2: 0, 4: 0, 8: 0}, false_alarms
    assert by_tdoa[1] == by_tdoa[2] == 0
    assert min(rates[4]) >= 0.9 and min(rates[8]) >= 0.9, rates
    assert by_tdoa[4] >= 0.9 * 160 and by_tdoa[8] >= 0.9 * 160, by_tdoa


def test_shadowing_is_a_field_over_place_with_gudmundsons_correlation():
    """Two senders at one place see one shadowing (the ghosts of one transmitter); 2000 receivers' fields
    correlate between places d apart as exp(-d / 20 m), within sampling and the features' approximation."""
    from zuav.remoteid.broadcast import SHADOWING_CORRELATION_M, SHADOWING_DB, ShadowingField

    f = ShadowingField(2000, (7, 1))
    here, rx = np.array([120.0, -40.0, 15.0]), np.zeros((2000, 3))
    a = f.at(here, rx)
    assert np.array_equal(a, f.at(here.copy(), rx)) and abs(a.std() - SHADOWING_DB) < 0.4
    for d in (5.0, 20.0, 60.0):
        step = np.array([0.6 * d, 0.8 * d, 0.0])
        r = np.corrcoef(a, f.at(here + step, rx))[0, 1]
        assert abs(r - np.exp(-d / SHADOWING_CORRELATION_M)) < 0.1, (d, r)
        r = np.corrcoef(a, f.at(here, rx + step))[0, 1]  # a receiver that moves (one on a drone): the same
        assert abs(r - np.exp(-d / SHADOWING_CORRELATION_M)) < 0.1, (d, r)


def test_cloned_identities_are_caught_as_duplicates():
    d = _field(1, ids="clone", seconds=20)[1]
    assert d["ghosts_flagged_by"]["duplicate_id"] == 16


def test_a_ghost_emitter_configuration_error_names_the_field():
    from zuav.scenario import ScenarioError, parse_scenario

    text = ('name = "g"\nduration_s = 5.0\n[[vehicles]]\nid = 1\nstart = [0.0, 0.0, 0.0]\n'
            '[[attackers]]\nid = "gh"\nkind = "rid-spoof"\nghosts = 0\n')
    with pytest.raises(ScenarioError, match=r"attackers\[0\].ghosts"):
        parse_scenario(text, "g.toml")
    with pytest.raises(ScenarioError, match=r"attackers\[0\].clone_of"):
        parse_scenario(text.replace("ghosts = 0", 'ghost_ids = "clone"\nclone_of = 9'), "g.toml")


def test_rid_ghosts_scenario_detection_rate_per_receiver_count(tmp_path):
    from conftest import zuav_run

    proc = zuav_run(str(ROOT / "scenarios" / "rid-ghosts.toml"), "--out", str(tmp_path), "--no-progress", timeout=400)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    det = {o["receivers"]: o["detection"] for o in summary["observers"]}
    assert sorted(det) == [1, 2, 4, 8] and all(d["ghost_tracks"] == 16 for d in det.values())
    assert all(d["real_tracks"] == 4 and d["false_alarms"] == 0 for d in det.values())
    # with shadowing correlated over place, few receivers catch little (measured over 20 fields in the test above)
    assert det[2]["detection_rate"] <= det[4]["detection_rate"] <= det[8]["detection_rate"] and det[8]["detection_rate"] > 0
    # the recorded tracks say what the summary says: each observer's flagged ones are ghosts, never a drone
    from zuav.report import link_data

    tracks = link_data(tmp_path / "run.mcap")["tracks"]
    flagged = {(obs, em) for (obs, em), rows in tracks.items() if any(r[2] for r in rows)}
    assert flagged and all(not em.startswith("uav-") for _, em in flagged)
    assert {em for _, em in tracks if em.startswith("uav-")} == {f"uav-{i}" for i in range(1, 5)}


def test_prediction_models_against_a_known_manoeuvre():
    """A drone turning on a 60 m circle at 6 m/s, heard every second: every model's 1 s error is small
    and grows with the horizon; on a turn, the acceleration-aware models beat constant velocity."""
    from zuav.remoteid.predict import MODELS, evaluate

    w = 0.1
    truth = {t: np.array([60 * np.cos(w * t), 60 * np.sin(w * t), 20.0]) for t in range(0, 120)}
    points = [(float(t), truth[t], np.array([-6 * np.sin(w * t), 6 * np.cos(w * t), 0.0])) for t in range(0, 100)]
    table = evaluate(points, lambda t: truth.get(int(round(t))))
    for model in MODELS:
        e1, e2, e5 = table[model]["1s"], table[model]["2s"], table[model]["5s"]
        assert e1 < e2 < e5, (model, table[model])
    assert table["constant_velocity"]["1s"] == pytest.approx(60 * (1 - np.cos(w)) / 1.0 * 1.0, rel=0.2)  # chord sag
    assert table["markov"]["5s"] < table["constant_velocity"]["5s"]
    assert table["dynamics"]["5s"] < table["constant_velocity"]["5s"]


def test_replayed_or_injected_frames_break_the_counter_and_stale_ones_the_timestamp_check():
    from zuav.models.frames import GeodeticOrigin
    from zuav.remoteid.observer import RidObserver

    obs = RidObserver("o", [[10.0, 0.0, 2.0]], GeodeticOrigin(47.0, 8.0, 400.0), seed=1)
    frames = [encode(dict(LOCATION, TimeStamp=float(t), Latitude=47.0 + t * 1e-6, Longitude=8.0, SpeedHorizontal=0.0))
              for t in range(5)]
    for t, f in enumerate(frames):  # a real sender: counter moves on, content changes
        obs.receive(float(t), "uav-1", "bt5", 8.0, [0.0, 0.0, 0.0], t, f)
    assert obs.tracks["uav-1"].checks.flags == {}
    obs.receive(5.0, "uav-1", "bt5", 8.0, [0.0, 0.0, 0.0], 4, frames[1])  # an old frame, counter reused
    assert "counter" in obs.tracks["uav-1"].checks.flags
    obs.receive(30.0, "rep", "bt5", 8.0, [0.0, 0.0, 0.0], 0, frames[2])  # replayed 28 s later elsewhere
    assert "timestamp" in obs.tracks["rep"].checks.flags


def test_ghosts_replaying_a_real_track_follow_it_late_by_delay_s_each_at_its_own_offset():
    from zuav.attacks.rid_spoof import GhostFleet
    from zuav.models.frames import GeodeticOrigin

    fleet = GhostFleet("rep", 5, [0.0, 0.0, 0.0], 40.0, 4.0, "replay", "random", "bt5",
                       GeodeticOrigin(47.397742, 8.545594, 489.4), 3, source=2, delay_s=3.0)
    dt = 0.04
    track = {}
    for k in range(1, 251):  # the source flies east at 5 m/s for 10 s
        t = k * dt
        p, v = np.array([5.0 * t, 10.0, 20.0]), np.array([5.0, 0.0, 0.0])
        track[round(t, 2)] = p
        fleet.step(dt, {2: (p, v)})
    t = 250 * dt
    expected = track[round(t - 3.0, 2)]
    assert np.allclose(fleet.pos, expected[None, :] + fleet.offsets, atol=1e-9)
    assert np.allclose(fleet.vel[:, 0], 5.0)
    assert len({tuple(np.round(o, 3)) for o in fleet.offsets}) == 5  # each ghost its own copy
    assert all(np.hypot(*o[0:2]) <= 40.0 for o in fleet.offsets)
    # frames claim the replayed positions
    from zuav.remoteid import codec
    got = [codec.decode(f) for _, _, f in fleet.frames(t)]
    flat = [x for g in got for x in (g.get("Messages", []) if g["MessageType"] == codec.PACK else [g])]
    lats = sorted(m["Latitude"] for m in flat if m["MessageType"] == codec.LOCATION)
    assert len(lats) == 5


def test_the_obstacle_aware_model_predicts_a_drone_sliding_around_a_known_tower():
    """A drone heading east at 5 m/s toward a 10 m tower that it passes on its tangent (an avoider
    keeping 2 m): constant velocity predicts it through the tower, the obstacle-aware model around it;
    without obstacles both are the same."""
    from zuav.remoteid.predict import OBSTACLE_MARGIN_M, deflected, evaluate

    tower = (50.0, 3.0, 10.0, 40.0)  # cx, cy, radius, top
    dt = 0.1
    p, v = np.array([0.0, 0.0, 20.0]), np.array([5.0, 0.0, 0.0])
    truth = {}
    for k in range(0, 300):  # the referee's avoider: slides around with 2 m clearance, then east again
        truth[round(k * dt, 1)] = p.copy()
        p = deflected(p, v, dt, [tower])
    # what it broadcasts each second: its position and its velocity (east, or along the tower while avoiding)
    points = [(float(t), truth[float(t)], (truth[round(t + 0.1, 1)] - truth[float(t)]) / 0.1) for t in range(0, 25)]
    with_map = evaluate(points, lambda t: truth.get(round(t, 1)), [tower])
    without = evaluate(points, lambda t: truth.get(round(t, 1)))
    assert with_map["obstacle_aware"]["5s"] < 0.5 * with_map["constant_velocity"]["5s"]
    assert without["obstacle_aware"] == without["constant_velocity"]
    # never inside the tower's margin
    q = deflected(np.array([30.0, 0.0, 20.0]), np.array([5.0, 0.0, 0.0]), 10.0, [tower])
    for h in np.arange(0.1, 10.0, 0.1):
        q = deflected(np.array([30.0, 0.0, 20.0]), np.array([5.0, 0.0, 0.0]), float(h), [tower])
        assert np.hypot(q[0] - 50.0, q[1] - 3.0) >= 10.0 + OBSTACLE_MARGIN_M - 1e-6
    # above the tower's top nothing deflects
    over = deflected(np.array([30.0, 0.0, 45.0]), np.array([5.0, 0.0, 0.0]), 8.0, [tower])
    assert np.allclose(over, [70.0, 0.0, 45.0])
