"""MAVLink against a running zuav world (`zuav up`), over real sockets on 127.0.0.1: MAVSDK-Python
(mavsdk 4.1.0, its bundled library) flies a whole sortie; a scripted pymavlink ground station does
what QGroundControl does on connect (reference §A.3), changes the mode by SET_MODE, and talks over the
TCP port too; the positions MAVSDK reports are checked against the simulated truth on the bus."""

import asyncio
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest

from conftest import stop_orchestrator
from procs import ProcessTree, unique_world
from zuav.bus import codec, keys
from zuav.bus import messages as m
from zuav.bus.session import free_tcp_port, wait_for_tcp

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

import mavsdk  # noqa: E402,F401  (a dev dependency: mavsdk==4.1.0 bundles its library)

pytestmark = pytest.mark.exclusive  # a real-time world (zuav up) that MAVSDK and ground stations talk to


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("mavlive")
    name = unique_world("mav")
    api, gcs, tcp, router = free_udp_port(), free_udp_port(), free_tcp_port(), free_tcp_port()
    scn = tmp / "live.toml"
    # [mavlink] not enabled in the file: `zuav up` exposes every vehicle unless told --no-mavlink
    scn.write_text(f'name = "{name}"\nduration_s = 9999.0\nseed = 4\n[mavlink]\n'
                   f'api_port = {api}\ngcs_port = {gcs}\ntcp_port = {tcp}\n'
                   '[[vehicles]]\nid = 1\nstart = [0.0, 0.0, 0.0]\ntakeoff_time_s = 1e12\n'
                   # drone 2, 500 m out, has a man in the middle 5 m from it (test_a_man_in_the_middle...)
                   '[[vehicles]]\nid = 2\nstart = [500.0, 0.0, 0.0]\ntakeoff_time_s = 1e12\n'
                   '[[attackers]]\nid = "mitm"\nkind = "mavlink"\nmavlink_attack = "mitm"\ntargets = [2]\n'
                   'pos = [505.0, 0.0, 2.0]\neirp_dbm = 0.0\nmitm_offset_enu = [30.0, 0.0, 0.0]\n'
                   'activation = { windows = [[0.0, 9999.0]] }\n')
    ep = f"tcp/127.0.0.1:{router}"
    p = subprocess.Popen([sys.executable, "-m", "zuav.cli", "up", str(scn), "--listen", ep, "--out", str(tmp / "o")],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         env=os.environ | {"PYTHONUNBUFFERED": "1"})
    p.tree = ProcessTree(p.pid)
    lines: list[str] = []
    threading.Thread(target=lambda: [lines.append(x) for x in p.stdout], daemon=True).start()
    try:
        assert wait_for_tcp("127.0.0.1", router, 30), "".join(lines)
        assert wait_for_tcp("127.0.0.1", tcp, 60), "the ground link's TCP port never opened:\n" + "".join(lines)
        yield dict(name=name, api=api, gcs=gcs, tcp=tcp, ep=ep, lines=lines, scenario=str(scn))
    finally:
        p.send_signal(signal.SIGINT)
        try:
            p.wait(60)
        finally:
            stop_orchestrator(p, str(scn))
    assert p.survivors == []


def _gcs(url: str, sysid: int = 1):
    c = mavutil.mavlink_connection(url, source_system=255, source_component=190, dialect="common")
    _recv(c, "HEARTBEAT", 30, src=sysid)
    c.target_system, c.target_component = sysid, 1
    return c


def _recv(c, kind: str, timeout: float = 5.0, cond=lambda x: True, src: int = 1):
    """The next message of kind from vehicle src's autopilot that meets cond (the GCS port hears every
    vehicle of the world, as QGroundControl's 14550 does)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        x = c.recv_match(type=kind, blocking=True, timeout=max(deadline - time.monotonic(), 0.01))
        if x is not None and x.get_srcSystem() == src and x.get_srcComponent() == 1 and cond(x):
            return x
    raise AssertionError(f"no {kind} from {src}/1 within {timeout} s")


def test_a_pymavlink_ground_station_connects_as_qgroundcontrol_does_and_sets_the_mode(world):
    c = _gcs(f"udpin:127.0.0.1:{world['gcs']}")
    try:
        assert c.mavlink20()
        c.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)
        ack = _recv(c, "COMMAND_ACK", cond=lambda a: a.command == mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE)
        assert ack.result == 0 and (ack.target_system, ack.target_component) == (255, 190)
        assert _recv(c, "AUTOPILOT_VERSION").capabilities == 57823
        for msg_id in (397, 435):
            c.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE, 0, msg_id, 0, 0, 0, 0, 0, 0)
            assert _recv(c, "COMMAND_ACK").result == mavutil.mavlink.MAV_RESULT_UNSUPPORTED
        c.mav.param_request_list_send(1, 1)
        first = _recv(c, "PARAM_VALUE")
        seen = {first.param_index}
        while len(seen) < first.param_count:
            seen.add(_recv(c, "PARAM_VALUE").param_index)
        assert seen == set(range(first.param_count))
        for mt in (0, 1, 2):
            c.mav.mission_request_list_send(1, 1, mt)
            assert _recv(c, "MISSION_COUNT", cond=lambda x: x.mission_type == mt).count == 0
        c.mav.request_data_stream_send(1, 1, mavutil.mavlink.MAV_DATA_STREAM_ALL, 4, 1)  # MAVProxy's 4 Hz
        # the mode, QGC's way (SET_MODE, no ACK: the heartbeat shows it): Mission on the ground
        c.mav.set_mode_send(1, mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0x04040000)
        hb = _recv(c, "HEARTBEAT", 5, cond=lambda h: h.custom_mode == 0x04040000)
        assert mavutil.interpret_px4_mode(hb.base_mode, hb.custom_mode) == "MISSION"
        c.mav.set_mode_send(1, mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0x03040000)
        _recv(c, "HEARTBEAT", 5, cond=lambda h: h.custom_mode == 0x03040000)
    finally:
        c.close()


def test_the_tcp_port_speaks_mavlink_too_and_garbage_does_not_break_the_link(world):
    c = _gcs(f"tcp:127.0.0.1:{world['tcp']}")
    try:
        for _ in range(3):  # three rounds of noise, each answered at once (HOME_POSITION also streams: the ACK
            # is what shows the command got through; a start marker in the noise used to hold it back)
            c.write(os.urandom(300) + b"\xfd\x09\x00\x00\x07\xff\xbe\x4c\x00")  # random bytes, a truncated frame
            c.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 242, 0, 0, 0, 0, 0, 0)
            ack = _recv(c, "COMMAND_ACK", 5, cond=lambda a: a.command == mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE)
            assert ack.result == 0
        assert _recv(c, "HOME_POSITION", 5).latitude != 0
    finally:
        c.close()


def test_a_command_sent_byte_by_byte_over_tcp_is_answered(world):
    """TCP is a stream: each read used to be parsed as one datagram, so a frame split over several sends
    (as QGroundControl's TCP link can send it) got no answer."""
    import socket

    from zuav.mavlink.wire import StreamFramer, Wire

    gcs = Wire(255, 190)
    frame = gcs.encode(mavutil.mavlink.MAVLink_command_long_message(
        1, 1, mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 242, 0, 0, 0, 0, 0, 0))
    with socket.create_connection(("127.0.0.1", world["tcp"]), timeout=5) as sock:
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        for b in frame:  # one byte per send, a little apart: several reads on the other side
            sock.sendall(bytes([b]))
            time.sleep(0.002)
        framer, deadline = StreamFramer(), time.monotonic() + 10
        got = []
        acked = lambda: any(m.get_type() == "COMMAND_ACK" and m.command == mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE  # noqa: E731
                            for m in got)
        while time.monotonic() < deadline and not (acked() and any(m.get_type() == "HOME_POSITION" for m in got)):
            try:
                data = sock.recv(4096)
            except socket.timeout:
                continue
            for f in framer.feed(data):
                got += [m for m in gcs.parse(f) if m.get_srcSystem() == 1]
    acks = [m for m in got if m.get_type() == "COMMAND_ACK" and m.command == mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE]
    assert acks and acks[0].result == 0, [m.get_type() for m in got][:40]
    assert any(m.get_type() == "HOME_POSITION" for m in got)


def test_a_man_in_the_middle_moves_a_mission_a_ground_station_uploads_over_the_real_link(world):
    """Drone 2's relay captures its receiver and passes the ground station's frames on with every
    mission item 30 m east: the upload succeeds, and the mission read back from the drone is the
    attacker's."""
    c = _gcs(f"udpin:127.0.0.1:{world['api'] + 1}", sysid=2)
    try:
        c.mav.command_long_send(2, 1, mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 242, 0, 0, 0, 0, 0, 0)
        home = _recv(c, "HOME_POSITION", 10, src=2)
        sent = [(home.latitude + 100 * k, home.longitude) for k in (1, 2)]  # ~1.1 and 2.2 m north
        c.mav.mission_count_send(2, 1, len(sent), 0)
        ack = None
        deadline = time.monotonic() + 30
        while ack is None and time.monotonic() < deadline:
            x = c.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], blocking=True, timeout=2)
            if x is None or x.get_srcSystem() != 2:
                continue
            if x.get_type() == "MISSION_ACK":
                ack = x
            else:
                lat, lon = sent[x.seq]
                c.mav.mission_item_int_send(2, 1, x.seq, mavutil.mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                            mavutil.mavlink.MAV_CMD_NAV_WAYPOINT, int(x.seq == 0), 1, 0, 2.0, 0,
                                            float("nan"), lat, lon, 10.0, 0)
        assert ack is not None and ack.type == mavutil.mavlink.MAV_MISSION_ACCEPTED
        c.mav.mission_request_list_send(2, 1, 0)
        assert _recv(c, "MISSION_COUNT", 10, src=2).count == 2
        for k, (lat, lon) in enumerate(sent):
            c.mav.mission_request_int_send(2, 1, k, 0)
            item = _recv(c, "MISSION_ITEM_INT", 10, cond=lambda x, k=k: x.seq == k, src=2)
            east = (item.y - lon) * 1e-7 * 111_320.0 * math.cos(math.radians(lat * 1e-7))
            assert item.x == lat and abs(east - 30.0) < 0.1, (item, lat, lon)
    finally:
        c.close()


class _Truth:
    """The vehicle's simulated truth, from the bus."""

    def __init__(self, ep: str, world: str) -> None:
        import zenoh

        from zuav.bus.session import open_session

        self.session = open_session([ep])
        self.latest = None
        self.sub = self.session.declare_subscriber(keys.truth(world, 1), self._on)

    def _on(self, sample) -> None:
        self.latest = codec.decode(sample.payload.to_bytes(), m.UavTruth)

    def close(self) -> None:
        self.sub.undeclare()
        self.session.close()


def _horizontal_m(lat1, lon1, lat2, lon2) -> float:
    dn = (lat1 - lat2) * 111_320.0
    de = (lon1 - lon2) * 111_320.0 * math.cos(math.radians(lat1))
    return math.hypot(dn, de)


def test_mavsdk_flies_a_whole_sortie_and_reports_the_positions_the_simulation_has(world):
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.mission import MissionAsync, MissionItem, MissionPlan
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    truth = _Truth(world["ep"], world["name"])
    checks: list[float] = []

    async def until(gen, pred, timeout, what):
        async def inner():
            async for x in gen:
                if pred(x):
                    return x
        try:
            return await asyncio.wait_for(inner(), timeout)
        except asyncio.TimeoutError:
            raise AssertionError(f"MAVSDK: timed out waiting for {what}") from None

    async def agrees_with_truth(tel):
        """MAVSDK's position against the truth, at rest (the estimate's error, plus a tick of latency)."""
        p = await until(tel.subscribe_position(), lambda p: True, 5, "a position")
        tr = truth.latest
        h = _horizontal_m(p.latitude_deg, p.longitude_deg, tr.lat_deg, tr.lon_deg)
        checks.append(h)
        assert h < 1.5 and abs(p.absolute_altitude_m - tr.alt_m) < 1.5, (p, tr)

    async def sortie():
        sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        try:
            await fly(sdk)
        finally:  # destroyed here, pass or fail: left to the garbage collector it aborts the interpreter later
            sdk.destroy()

    async def fly(sdk):
        await sdk.add_any_connection(f"udpin://127.0.0.1:{world['api']}")
        system = await sdk.first_autopilot(30)
        assert system is not None, "MAVSDK found no autopilot"
        tel, act, mis = TelemetryAsync(system), ActionAsync(system), MissionAsync(system)
        await until(tel.subscribe_health(), lambda h: h.is_gyrometer_calibration_ok and h.is_accelerometer_calibration_ok
                    and h.is_magnetometer_calibration_ok and h.is_local_position_ok and h.is_global_position_ok
                    and h.is_home_position_ok, 30, "health all OK")
        await agrees_with_truth(tel)
        await act.set_takeoff_altitude(6.0)
        assert abs(await act.get_takeoff_altitude() - 6.0) < 1e-6
        await act.set_return_to_launch_altitude(8.0)
        await act.arm()
        await until(tel.subscribe_armed(), lambda a: a, 5, "armed")
        await act.takeoff()
        await until(tel.subscribe_position(), lambda p: p.relative_altitude_m > 5.5, 30, "the take-off altitude")
        home = await until(tel.subscribe_home(), lambda h: True, 5, "home")
        lat = home.latitude_deg + 10.0 / 111_320.0
        await act.goto_location(lat, home.longitude_deg, home.absolute_altitude_m + 6.0, 0.0)
        await until(tel.subscribe_position(), lambda p: _horizontal_m(p.latitude_deg, p.longitude_deg, lat,
                                                                      home.longitude_deg) < 1.0, 40, "the go-to target")
        await asyncio.sleep(1.5)
        await agrees_with_truth(tel)
        east = 1.0 / (111_320.0 * math.cos(math.radians(home.latitude_deg)))
        items = [MissionItem(latitude_deg=home.latitude_deg + dn / 111_320.0, longitude_deg=home.longitude_deg + de * east,
                             relative_altitude_m=8.0, speed_m_s=5.0, is_fly_through=False, acceptance_radius_m=2.0)
                 for dn, de in ((10.0, 10.0), (0.0, 10.0))]
        await mis.upload_mission(MissionPlan(items))
        await mis.start_mission()

        async def finished():
            while not await mis.is_mission_finished():
                await asyncio.sleep(0.3)
        await asyncio.wait_for(finished(), 60)
        await asyncio.sleep(1.5)
        await agrees_with_truth(tel)
        p = await until(tel.subscribe_position(), lambda p: True, 5, "a position")
        assert _horizontal_m(p.latitude_deg, p.longitude_deg, home.latitude_deg, home.longitude_deg + 10 * east) < 2.5
        await act.return_to_launch()
        await until(tel.subscribe_landed_state(), lambda s: int(s) == 4, 60, "landing (RTL)")  # LANDING
        await act.land()
        await until(tel.subscribe_armed(), lambda a: not a, 60, "disarmed after landing")
        await act.disarm()  # already disarmed: accepted
        p = await until(tel.subscribe_position(), lambda p: True, 5, "a position")
        assert _horizontal_m(p.latitude_deg, p.longitude_deg, home.latitude_deg, home.longitude_deg) < 2.5
        assert truth.latest.landed

    try:
        asyncio.run(asyncio.wait_for(sortie(), 300))
    finally:
        truth.close()
    assert len(checks) == 3


def test_a_forged_in_flight_disarm_crashes_the_unsigned_and_misconfigured_drones_but_not_the_strict_one(tmp_path):
    """scenarios/mavlink-signing.toml, distributed in lockstep: the attacker's frames travel the bus as
    raw MAVLink on each drone's uplink, the endpoints apply each link's signing policy."""
    import json

    from conftest import zuav_run

    r = zuav_run("scenarios/mavlink-signing.toml", "--out", str(tmp_path), timeout=300)
    assert r.returncode == 1, r.stdout + r.stderr  # 1: two missions were cut short (by the crashes)
    by_id = {v["id"]: v for v in json.loads((tmp_path / "summary.json").read_text())["vehicles"]}
    off, strict, misconfigured = by_id[1], by_id[2], by_id[3]
    assert off["crashed"] and misconfigured["crashed"]
    assert not strict["crashed"] and strict["waypoints_reached"] >= 2
    assert strict["mavlink"]["signing"] == "strict"
    assert strict["mavlink"]["rejected_by_signing"] >= 15 and strict["mavlink"]["commands"] == 0
    for v in (off, misconfigured):
        assert v["mavlink"]["rejected_by_signing"] == 0
        assert any("ARM_DISARM from 255/190: MAV_RESULT_ACCEPTED" in line for line in v["mavlink"]["log"])
        assert any("action: terminate" in line for line in v["mavlink"]["log"])
        # a link attack reports through the same fields as every other (issue #16): it reached the vehicle,
        # and the twin, which hears only the ground station, flew on: the crash is a deviation
        assert [(a["attacker"], a["kind"]) for a in v["attacks"]] == [("forger", "mavlink")]
        assert abs(v["attacks"][0]["start_s"] - 20.0) < 1.0
        assert v["max_deviation_m"] > 5.0 and v["mavlink"]["commands_from_other_transmitters"] >= 1
    assert [(a["attacker"], a["kind"]) for a in strict["attacks"]] == [("forger", "mavlink")]
    assert strict["max_deviation_m"] < 0.5  # it refused every forged frame
    # zuav report's MAVLink figure, from the recording: the forger's frames reached all three, only the
    # unsigned and the misconfigured drone answered them (ARM_DISARM accepted), the strict one answered none
    from zuav.cli import main
    from zuav.report import link_data

    assert main(["report", str(tmp_path)]) == 0 and (tmp_path / "report-mavlink.png").stat().st_size > 20_000
    link = link_data(tmp_path / "run.mcap")
    assert all(len(link["frames"][(vid, "forger")]) >= 15 for vid in (1, 2, 3))
    for vid in (1, 3):
        acks = [(c, r) for t, c, r in link["commands"][vid] if t >= 20.0]
        assert len(acks) >= 15 and set(acks) == {("COMPONENT_ARM_DISARM", 0)}
    assert link["commands"].get(2, []) == []


def test_a_jammed_telemetry_link_triggers_the_data_link_failsafe_and_an_eavesdropper_reads_the_downlink(tmp_path):
    """scenarios/mavlink-link-jamming.toml, distributed in lockstep through the ground link's radio model."""
    import json

    from mcap.reader import make_reader

    from conftest import zuav_run

    r = zuav_run("scenarios/mavlink-link-jamming.toml", "--out", str(tmp_path), timeout=300)
    assert r.returncode == 1, r.stdout + r.stderr  # the mission is cut short by the failsafe
    vehicles = json.loads((tmp_path / "summary.json").read_text())["vehicles"]
    v, flooded = vehicles[0], vehicles[1]
    # drone 2: its channel flooded from 20 s, the ground station's beats drop, the failsafe follows
    lost2 = [f for f in flooded["failsafe"] if "data link lost" in f["detail"]]
    assert len(lost2) == 1 and 30.0 <= lost2[0]["t_s"] < 40.0, flooded["failsafe"]
    assert flooded["waypoints_reached"] == 0 and not flooded["crashed"]
    assert flooded["mavlink"]["frames_received"] > 20_000  # the flood itself reached it
    lost = [f for f in v["failsafe"] if "data link lost" in f["detail"]]
    assert len(lost) == 1 and lost[0]["detail"].endswith("rtl")
    assert 35.0 < lost[0]["t_s"] < 70.0  # 10 s after the jammer (on from 25 s) drowns the uplink near it
    assert v["waypoints_reached"] == 0 and not v["crashed"]
    events = []
    with open(tmp_path / "run.mcap", "rb") as f:
        for _, ch, msg in make_reader(f).iter_messages():
            if "/event/" in ch.topic:
                events.append(json.loads(msg.data))
    ears = [e for e in events if e["kind"] == "link_attack" and e["source"] == "attacker/ears"]
    assert len(ears) == 1 and "home within 0.0 m" in ears[0]["detail"]
    heard = int(ears[0]["detail"].split("uav 1: ")[1].split(" positions")[0])
    assert heard > 300  # GLOBAL_POSITION_INT at 5 Hz for most of 80 s
    with open(tmp_path / "run.mcap", "rb") as f:
        truth = {round(d["t"], 2): d for d in (json.loads(msg.data) for _, ch, msg in make_reader(f).iter_messages()
                                               if ch.topic.endswith("/uav/1/truth"))}
    at_loss = math.hypot(*truth[round(lost[0]["t_s"], 2)]["pos_enu"][0:2])
    end = math.hypot(*truth[max(truth)]["pos_enu"][0:2])
    assert end < at_loss - 20.0  # on its way home
