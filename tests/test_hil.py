"""External autopilots on zuav physics (zuav.mavlink.hil), each against a scripted peer: PX4 SITL and
ArduPilot SITL cannot be built here (no toolchain, no network), so a peer that follows the reference's
protocol description (../shared/reference/mavlink.md §B.1-B.5) exactly stands in for each. The world is
a real distributed lockstep run (`zuav run`), the bridges real sockets on 127.0.0.1."""

import json
import math
import os
import socket
import struct
import subprocess
import sys
import threading
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as M  # noqa: E402

from zuav.bus.session import free_tcp_port, wait_for_tcp  # noqa: E402
from zuav.mavlink.hil import ACCEL, BARO, GYRO, MAG  # noqa: E402
from zuav.mavlink.wire import Wire  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
HOVER_U = 9.80665 * 1.0 / (4 * 5.0)  # m g / (4 SIH_T_MAX)


def _run(scn_path, out):
    return subprocess.Popen([sys.executable, "-m", "zuav.cli", "run", str(scn_path), "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT,
                            env=os.environ | {"PYTHONUNBUFFERED": "1"}, start_new_session=True)


class Px4Peer(threading.Thread):
    """PX4's simulator_mavlink side: connect as the TCP client, send one HEARTBEAT and
    SET_MESSAGE_INTERVAL(HIL_STATE_QUATERNION, 5000 µs), then answer every HIL_SENSOR with one
    HIL_ACTUATOR_CONTROLS (all zero while disarmed; armed after 1 s, climbing to 3 m on ground truth)."""

    def __init__(self, port: int) -> None:
        super().__init__(daemon=True)
        self.port = port
        self.sensors, self.gps, self.states, self.acks = [], [], [], []
        self.actuators = 0
        self.error = None

    def run(self) -> None:
        try:
            self._run()
        except Exception as e:  # noqa: BLE001 - reported by the test
            self.error = e

    def _run(self) -> None:
        deadline = time.monotonic() + 60
        while True:
            try:
                s = socket.create_connection(("127.0.0.1", self.port), timeout=1)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.05)  # PX4 retries every 500 µs; this is gentler
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        w = Wire(1, 1)
        s.sendall(w.encode(M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 0, 0, 0, 3)))
        s.sendall(w.encode(M.MAVLink_command_long_message(0, 0, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                          M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 5000, 0, 0, 0, 0, 0)))
        parser = M.MAVLink(None)
        parser.robust_parsing = True
        alt0 = None
        while True:
            data = s.recv(65536)
            if not data:
                return
            for msg in parser.parse_buffer(data) or []:
                kind = msg.get_type()
                if kind == "HIL_GPS":
                    self.gps.append(msg)
                elif kind == "HIL_STATE_QUATERNION":
                    self.states.append(msg)
                elif kind == "COMMAND_ACK":
                    self.acks.append(msg)
                elif kind == "HIL_SENSOR":
                    self.sensors.append(msg)
                    armed = len(self.sensors) > 250
                    u = 0.0
                    if armed and self.states:
                        st = self.states[-1]
                        alt0 = st.alt if alt0 is None else alt0
                        h, vz = (st.alt - alt0) / 1000.0, -st.vz / 100.0
                        u = min(max(HOVER_U + 0.06 * (3.0 - h) - 0.12 * vz, 0.0), 1.0)
                    controls = [u] * 4 + [0.0] * 12
                    mode = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (M.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
                    s.sendall(w.encode(M.MAVLink_hil_actuator_controls_message(msg.time_usec, controls, mode, 1)))
                    self.actuators += 1


def test_px4_sitl_flies_on_zuav_physics_over_hil_lockstep_and_sees_a_spoofed_gnss(tmp_path):
    port = free_tcp_port()
    scn = tmp_path / "hil.toml"
    scn.write_text(f'''name = "hil-{port}"
duration_s = 12.0
seed = 2
[mavlink]
hil_port = {port}
[[vehicles]]
id = 1
start = [0.0, 0.0, 0.0]
autopilot = "px4-hil"
[[attackers]]
id = "spoofer"
kind = "gnss-spoof"
pos = [30.0, 0.0, 2.0]
eirp_dbm = -40.0
strategy = "step"
offset_enu = [0.0, 50.0, 0.0]
multi = "per-victim"
activation = {{ windows = [[7.0, 100.0]] }}
''')
    peer = Px4Peer(port)
    p = _run(scn, tmp_path / "o")
    peer.start()
    try:
        out, _ = p.communicate(timeout=300)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, 15)
    peer.join(10)
    assert peer.error is None, peer.error
    assert p.returncode in (0, 1), out
    sensors = peer.sensors
    assert len(sensors) > 2000  # 250 Hz for most of 12 s
    # time advances 4000 µs per HIL_SENSOR, sensor id 0, and once per actuator message in lockstep
    dts = {b.time_usec - a.time_usec for a, b in zip(sensors, sensors[1:])}
    assert dts == {4000} and {m.id for m in sensors} == {0}
    assert abs(len(sensors) - peer.actuators) <= 1
    # fields_updated names what was sampled: accel and gyro every step, mag and baro when they sample
    fields = [m.fields_updated for m in sensors]
    assert all(f & (ACCEL | GYRO) == ACCEL | GYRO for f in fields)
    assert any(f == 0x1BFF for f in fields) and any(f & MAG == 0 for f in fields)
    assert 0.05 < sum(f & BARO == BARO for f in fields) / len(fields) < 1.0
    rest = sensors[100]
    assert abs(rest.zacc + 9.81) < 0.6 and abs(rest.xacc) < 0.6  # FRD specific force at rest
    field = [m for m in sensors[:250] if m.fields_updated & MAG][-1]
    assert 0.2 < math.sqrt(field.xmag ** 2 + field.ymag ** 2 + field.zmag ** 2) < 0.7  # gauss, Earth's field
    baro = [m for m in sensors[:250] if m.fields_updated & BARO][-1]
    assert 940 < baro.abs_pressure < 970 and 0 < baro.temperature < 40  # hPa and °C at 489 m (ISA)
    # the climb PX4 commanded happened in zuav's dynamics
    assert peer.acks and peer.acks[0].result == M.MAV_RESULT_ACCEPTED
    states = peer.states
    assert len(states) > 1000  # 200 Hz asked for
    climb = (states[-1].alt - states[0].alt) / 1000.0
    assert abs(climb - 3.0) < 0.5, climb
    # HIL_GPS from zuav's receiver: cm accuracies, and the spoofer's 50 m north offset reaches PX4
    assert 4 <= len(peer.gps) / 12.0 <= 11
    assert all(0 < g.eph < 1000 for g in peer.gps[5:])
    truth_lat = {s.time_usec // 10000: s.lat for s in states}

    def north_error(g):
        t = (g.time_usec - 1767225600 * 10**6) // 10000
        ref = truth_lat.get(t) or truth_lat.get(t - 1) or truth_lat.get(t + 1)
        return None if ref is None else (g.lat - ref) * 1e-7 * 111_320.0

    before = [e for g in peer.gps if 2e6 < g.time_usec - 1767225600 * 10**6 < 6.5e6 and (e := north_error(g)) is not None]
    after = [e for g in peer.gps if g.time_usec - 1767225600 * 10**6 > 8e6 and (e := north_error(g)) is not None]
    assert before and after
    assert max(abs(e) for e in before) < 5.0
    assert all(abs(e - 50.0) < 6.0 for e in after)
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["vehicles"][0]["attacks"]


def test_ardupilot_sitl_flies_on_zuav_physics_over_the_json_backend(tmp_path):
    port = free_tcp_port()  # a number unlikely to be in use; the bridge binds UDP on it
    scn = tmp_path / "json.toml"
    scn.write_text(f'''name = "json-{port}"
duration_s = 14.0  # the bridge free-runs until the peer connects (a few s under load): time to climb after
seed = 2
[mavlink]
json_port = {port}
[[vehicles]]
id = 1
start = [0.0, 0.0, 0.0]
autopilot = "ardupilot-json"
''')
    p = _run(scn, tmp_path / "o")
    replies, resends = [], 0
    try:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.settimeout(0.2)
        frame, last, got_first, send = 0, None, False, True
        deadline = time.monotonic() + 120
        pwm_hover = int(1000 + 1000 * HOVER_U)
        while time.monotonic() < deadline and p.poll() is None:
            h = 0.0 if not replies else -replies[-1]["position"][2]
            vz = 0.0 if not replies else -replies[-1]["velocity"][2]
            pwm = int(min(max(pwm_hover + 60 * (2.0 - h) - 120 * vz, 1000), 2000)) if frame > 200 else 1000
            pkt = struct.pack("<HHI16H", 18458, 250, frame, *([pwm] * 4 + [0] * 12))
            if send:
                sock.sendto(pkt, ("127.0.0.1", port))
            send = True
            try:
                data, _ = sock.recvfrom(4096)
            except socket.timeout:
                continue  # not up yet, or lost: ArduPilot re-sends the same frame
            text = data.decode()
            assert text.startswith("\n") and text.endswith("\n")
            reply = json.loads(text)
            if last is not None and reply == last:
                # the second answer to a frame sent twice (its first answer came after the timeout, under
                # load): the same state, not a second step; the answer to the frame just sent follows
                send = False
                continue
            if frame == 300 and last is not None and resends == 0:  # resend one frame: no second step
                sock.sendto(pkt, ("127.0.0.1", port))
                again = json.loads(sock.recvfrom(4096)[0].decode())
                assert again == reply
                resends += 1
            replies.append(reply)
            last = reply
            got_first = True
            frame += 1
        assert got_first
        out, _ = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, 15)
    assert p.returncode in (0, 1), out
    assert resends == 1
    ts = [r["timestamp"] for r in replies]
    assert all(b - a == 0.004 or abs(b - a - 0.004) < 1e-6 for a, b in zip(ts, ts[1:]))  # one step per frame
    first = replies[5]
    assert set(first) >= {"timestamp", "imu", "position", "velocity", "quaternion"}
    assert abs(first["imu"]["accel_body"][2] + 9.81) < 0.6  # FRD specific force at rest
    assert abs(-replies[-1]["position"][2] - 2.0) < 0.4  # the climb it commanded, on zuav's dynamics
    q = replies[-1]["quaternion"]
    assert abs(math.sqrt(sum(x * x for x in q)) - 1.0) < 1e-6
