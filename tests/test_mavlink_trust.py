"""Issue #16, commands, fences and MAVLink: nothing the vehicle would not fly is acknowledged, a mission is
checked when it is uploaded, the geofence stays where the vehicle started, texts arrive whole, and TCP is
read as a stream. Offline (tests/mavsim.py: pymavlink frames straight into the endpoint), except the TCP
test, which uses real sockets against `zuav up`."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mavsim import Sim
from zuav.bus.messages import Command
from zuav.mavlink.wire import StreamFramer, Wire
from zuav.mavlink.wire import mavlink as M

NAN = float("nan")


def _upload(sim, items, mission_type=0):
    return sim.upload(items, mission_type)


def _item(sim, seq, north, east, rel_alt, cmd=M.MAV_CMD_NAV_WAYPOINT):
    lat, lon = sim.global_point(north, east)
    return M.MAVLink_mission_item_int_message(1, 1, seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, cmd, 0, 1, 0, 2.0, 0,
                                              NAN, int(round(lat * 1e7)), int(round(lon * 1e7)), rel_alt, 0)


def _texts(msgs) -> list[str]:
    """STATUSTEXTs joined from their chunks (id, chunk_seq), as QGroundControl shows them."""
    out, parts = [], {}
    for x in msgs:
        if x.get_type() != "STATUSTEXT":
            continue
        if x.id == 0:
            out.append(x.text)
            continue
        parts.setdefault(x.id, []).append(x.text)
        if len(x.text) < 50:
            out.append("".join(parts.pop(x.id)))
    return out


def test_takeoff_beyond_the_fence_is_denied_armed_or_not_and_never_acked():
    """NAV_TAKEOFF to 1e9 m used to be ACKed ACCEPTED (the QGroundControl path: take-off while disarmed)."""
    sim = Sim()
    sim.ready()
    home = sim.view.state().home_alt_amsl_m
    for alt in (1e9, home + 200.0, home + 130.0):
        ack = sim.command(M.MAV_CMD_NAV_TAKEOFF, -1, 0, 0, NAN, NAN, NAN, alt)
        assert ack.result == M.MAV_RESULT_DENIED, alt
    assert not sim.ep.modes.pending_takeoff_alt  # nothing is waiting to be flown on arming
    assert any("above the geofence" in t or "must be within" in t for t in _texts(sim.got))
    assert sim.command(M.MAV_CMD_NAV_TAKEOFF, -1, 0, 0, NAN, NAN, NAN, home + 6.0).result == M.MAV_RESULT_ACCEPTED


def test_a_mission_the_vehicle_would_not_fly_is_refused_at_upload_naming_the_item():
    """A NAV_TAKEOFF item to 200 m climbed to 131 m; 5000 m was accepted and then sat armed at 0.4 m."""
    sim = Sim()
    sim.ready()
    assert _upload(sim, [_item(sim, 0, 10, 0, 5)]).type == M.MAV_MISSION_ACCEPTED
    for alt in (200.0, 5000.0):
        items = [_item(sim, 0, 0, 0, alt, M.MAV_CMD_NAV_TAKEOFF), _item(sim, 1, 10, 0, 10)]
        ack = _upload(sim, items)
        assert ack.type == M.MAV_MISSION_INVALID_PARAM7, alt
    far = [_item(sim, 0, 10, 0, 10), _item(sim, 1, 3000, 0, 10)]
    assert _upload(sim, far).type == M.MAV_MISSION_INVALID_PARAM5_X
    texts = _texts(sim.got)
    assert any(t.startswith("mission item 0 (take-off)") for t in texts), texts
    assert any(t.startswith("mission item 1: ") and "beyond the geofence" in t for t in texts), texts
    # the old plan stays
    assert sim.ask(M.MAVLink_mission_request_list_message(1, 1, 0), "MISSION_COUNT").count == 1


def test_a_float_mission_item_with_nan_coordinates_gets_a_mission_ack():
    sim = Sim()
    sim.ready()
    bad = M.MAVLink_mission_item_message(1, 1, 0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_CMD_NAV_WAYPOINT, 0, 1,
                                         0, 2.0, 0, NAN, NAN, 8.5, 10.0, 0)
    ack = _upload(sim, [bad])
    assert ack is not None and ack.type == M.MAV_MISSION_INVALID_PARAM5_X


def test_a_qgroundcontrol_plan_with_its_home_item_is_accepted_and_flown():
    """A standard plan with a home item first used to be accepted at upload, then refused at start."""
    sim = Sim()
    sim.ready()
    s = sim.view.state()
    home = M.MAVLink_mission_item_int_message(1, 1, 0, M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0,
                                              0, 0, int(round(s.home_lat_deg * 1e7)), int(round(s.home_lon_deg * 1e7)),
                                              s.home_alt_amsl_m, 0)
    items = [home, _item(sim, 1, 0, 0, 8, M.MAV_CMD_NAV_TAKEOFF), _item(sim, 2, 12, 0, 8)]
    assert _upload(sim, items).type == M.MAV_MISSION_ACCEPTED
    assert sim.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    assert sim.command(M.MAV_CMD_MISSION_START, 0, 0).result == M.MAV_RESULT_ACCEPTED
    end = np.asarray(sim.view.to_enu(*sim.global_point(12, 0), s.home_alt_amsl_m + 8))
    for _ in range(25 * 40):
        sim.tick()
        if np.linalg.norm(sim.stack.state[0, 0:3] - end) < 1.5:
            break
    assert np.linalg.norm(sim.stack.state[0, 0:3] - end) < 1.5


def test_set_home_cannot_move_the_geofence_and_far_homes_are_denied():
    """DO_SET_HOME 900 m away used to move the fence with it (flown to 1195 m from the start)."""
    sim = Sim()
    sim.ready()
    s = sim.view.state()
    for north in (5000.0, 1500.0):
        lat, lon = sim.global_point(north, 0)
        ack = sim.command(M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, lat, lon, s.home_alt_amsl_m)
        assert ack.result == M.MAV_RESULT_DENIED, north
    lat, lon = sim.global_point(900, 0)
    assert sim.command(M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, lat, lon, s.home_alt_amsl_m).result == M.MAV_RESULT_ACCEPTED
    # the fence is still around the start: a point 1195 m from the start (295 m from the new home) is out
    assert sim.view.check(Command(kind="goto", target_enu=[0.0, 1195.0, 10.0])) is not None
    assert any("beyond the geofence" in t for t in _texts(sim.got))


def test_a_text_longer_than_fifty_bytes_arrives_whole_in_chunks():
    sim = Sim()
    sim.ready()
    text = "x" * 37 + " a reason longer than one STATUSTEXT can carry: " + "y" * 60
    sim.ep.statustext(text)
    out = sim.tick()
    chunks = [x for x in out if x.get_type() == "STATUSTEXT"]
    assert len(chunks) == math.ceil(len(text) / 50) and len({c.id for c in chunks}) == 1 and chunks[0].id != 0
    assert [c.chunk_seq for c in chunks] == list(range(len(chunks)))
    assert _texts(out) == [text]
    sim.ep.statustext("z" * 100)  # a text that fills its chunks ends with an empty one
    out = sim.tick()
    assert [len(x.text) for x in out if x.get_type() == "STATUSTEXT"] == [50, 50, 0] and _texts(out) == ["z" * 100]


def test_do_land_start_lands_a_flying_vehicle_as_mavproxys_land_does():
    sim = Sim()
    sim.ready()
    sim.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    sim.command(M.MAV_CMD_NAV_TAKEOFF, -1, 0, 0, NAN, NAN, NAN, sim.view.state().home_alt_amsl_m + 6.0)
    sim.run(8)
    assert sim.stack.state[0, 2] > 4.0
    ack = sim.command(M.MAV_CMD_DO_LAND_START, 0, 0, 0, 0, 0, 0, 0)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    sim.run(15)
    assert sim.stack.state[0, 2] < 0.3 and not sim.stack.autopilot.armed[0]


@pytest.mark.parametrize("split", ["bytewise", "halves", "joined"])
def test_a_stream_framer_cuts_whole_frames_however_the_bytes_arrive(split):
    w = Wire(255, 190)
    frames = [w.encode(M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)),
              w.encode(M.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))]
    stream = b"\x00junk" + b"".join(frames)
    f = StreamFramer()
    if split == "bytewise":
        got = [x for b in stream for x in f.feed(bytes([b]))]
    elif split == "halves":
        got = f.feed(stream[:9]) + f.feed(stream[9:])
    else:
        got = f.feed(stream)
    assert got == frames and f.skipped == 5 and not f.buf


@settings(max_examples=300, deadline=None)
@given(junk=st.binary(max_size=400), cuts=st.lists(st.integers(1, 60), max_size=20))
def test_a_valid_frame_after_any_noise_is_cut_out_as_soon_as_its_last_byte_arrives(junk, cuts):
    """Noise may hold a start marker claiming up to 280 bytes: the framer used to wait for them all, so a
    command sent after noise went unanswered until more traffic came (about half of the live test's
    300-byte noise draws did so). Now a whole frame that checks is taken at once, however the bytes split."""
    from zuav.mavlink.wire import frame_is_valid

    frame = Wire(255, 190).encode(M.MAVLink_command_long_message(1, 1, 512, 0, 242, 0, 0, 0, 0, 0, 0))
    stream = junk + frame
    f = StreamFramer(frame_is_valid)
    got, i = [], 0
    for n in cuts + [len(stream)]:
        got += f.feed(stream[i:i + n])
        i += n
        if i >= len(stream):
            break
    assert frame in got


@pytest.mark.parametrize("policy, accepted", [("off", True), ("strict", False)])
def test_mavlink_1_frames_are_read_as_px4_reads_them_and_strict_signing_refuses_them(policy, accepted):
    """Docs and code agree: zuav sends MAVLink 2 and reads MAVLink 1 too, as PX4 does; a strict link
    refuses it (MAVLink 1 cannot be signed)."""
    from pymavlink.dialects.v10 import common as M1

    from zuav.mavlink.signing import Signing

    sim = Sim(signing=Signing(policy, b"k" * 32))
    sim.ready()
    v1 = M1.MAVLink(None, srcSystem=255, srcComponent=190)
    frame = M1.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 242, 0, 0, 0, 0, 0, 0).pack(v1)
    assert frame[0] == 0xFE
    out = sim.tick(frame) + sim.tick()
    acks = [x for x in out if x.get_type() == "COMMAND_ACK" and x.command == M.MAV_CMD_REQUEST_MESSAGE]
    assert bool(acks) == accepted
    assert (sim.ep.counters.unsigned_rejected > 0) == (not accepted)
