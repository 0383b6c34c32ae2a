"""External autopilots on zuav physics: PX4 SITL over its simulator_mavlink HIL protocol, ArduPilot SITL
over its JSON backend (reference §B). The vehicle keeps its own dynamics, sensors and attack effects;
zuav's controller and mode logic step aside: the bridge is the stack's external controller, called once
per physics step with that step's sensor readings, returning the rotor thrusts the autopilot asked for.

**PX4** (§B.1-B.4) connects as a TCP client to 4560 + instance. Every physics step the bridge sends
HIL_SENSOR (id 0, time_usec + 4000 µs at 250 Hz, FRD specific force and rates, gauss, hPa, °C, with
``fields_updated`` naming the groups sampled in that step: accel and gyro every step, mag and baro when
they sample), HIL_GPS when the receiver delivers (eph/epv as cm accuracies, as PX4 reads them), and
HIL_STATE_QUATERNION at the rate PX4 asks for with SET_MESSAGE_INTERVAL(115). It free-runs until the
first HIL_ACTUATOR_CONTROLS arrives, then steps once per actuator message (the PX4-Autopilot#13442
contract), waiting at most ``wait_armed_s`` while PX4 is armed and ``wait_disarmed_s`` while it is not
(as Gazebo classic PR #1091, so neither side dead-locks), otherwise keeping the last controls. Motor
outputs 0..3 in [0, 1] are PX4's quad-X order, which is zuav's rotor order; thrust = u * SIH_T_MAX.

**ArduPilot** (§B.5) sends 40-byte servo packets ``<HHI16H`` (magic 18458; 29569 with 32 channels) to
UDP 9002 + instance; each new ``frame_count`` is one physics step, answered with one JSON object
(``\\n``-framed): ``timestamp``, ``imu.gyro`` and ``imu.accel_body`` (FRD), ``position`` and
``velocity`` (NED from home) and ``quaternion`` (w, x, y, z, FRD to NED). A resent frame (the same
``frame_count``) gets the last answer again without a second step; a ``frame_count`` that goes back
means ArduPilot restarted (an event says so). PWM 1000..2000 µs maps to [0, 1] on motors 1..4
(ArduCopter's quad X: front-right, rear-left, front-left, rear-right, zuav's order).
"""

from __future__ import annotations

import json
import math
import select
import socket
import struct
import time

import numpy as np

from zuav.mavlink.signing import SIM_EPOCH_UNIX
from zuav.mavlink.stackview import flu_euler_to_frd
from zuav.mavlink.wire import Wire
from zuav.mavlink.wire import mavlink as M

# HIL_SENSOR_UPDATED_FLAGS groups as PX4 consumes them (SimulatorMavlink.hpp SensorSource)
ACCEL, GYRO, MAG, BARO = 0b111, 0b111000, 0b111000000, 0b1101000000000
TESLA_TO_GAUSS = 1e4
SIM_SYSID, SIM_COMPID = 1, 200  # what Gazebo classic's mavlink_interface sends from


def _frd(v) -> tuple[float, float, float]:
    return (float(v[0]), -float(v[1]), -float(v[2]))


def _quat_frd_ned(rpy_flu_enu) -> list[float]:
    r, p, y = flu_euler_to_frd(rpy_flu_enu)
    cr, sr, cp, sp, cy, sy = math.cos(r / 2), math.sin(r / 2), math.cos(p / 2), math.sin(p / 2), math.cos(y / 2), math.sin(y / 2)
    return [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]


def _ned(v) -> tuple[float, float, float]:
    return (float(v[1]), float(v[0]), -float(v[2]))


class Px4HilBridge:
    def __init__(self, stack, host: str, port: int, row: int = 0, wait_armed_s: float = 1.0,
                 wait_disarmed_s: float = 0.01) -> None:
        self.stack, self.row = stack, row
        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.server.bind((host, port))
        self.server.listen(1)
        self.server.setblocking(False)
        self.port = port
        self.conn: socket.socket | None = None
        self.wire = Wire(SIM_SYSID, SIM_COMPID)
        self.rx = Wire(SIM_SYSID, SIM_COMPID)
        self._buf = bytearray()
        self.wait_armed_s, self.wait_disarmed_s = wait_armed_s, wait_disarmed_s
        self.controls = np.zeros(4)
        self.armed = False
        self.lockstep = False  # true from the first actuator message on
        self.state_interval_us = 0
        self._next_state_us = 0
        self.steps = 0
        self.actuator_messages = 0
        self.late = 0  # steps that went on with the last controls (PX4 did not answer in time)
        self.events: list[tuple[str, str]] = []
        self.time_usec = 0

    # -- the connection ---------------------------------------------------------------------------------
    def _accept(self) -> None:
        try:
            conn, addr = self.server.accept()
        except (BlockingIOError, OSError):
            return
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.conn = conn
        self.lockstep = False
        self.events.append(("hil_connected", f"PX4 connected from {addr[0]}:{addr[1]} on TCP {self.port}"))

    def _drop(self, why: str) -> None:
        if self.conn is not None:
            self.conn.close()
        self.conn = None
        self.lockstep = False
        self.controls[:] = 0.0
        self.events.append(("hil_disconnected", why))

    def _read(self, timeout: float) -> list:
        """Messages that arrive within timeout (0: whatever is there now)."""
        if self.conn is None:
            return []
        ready, _, _ = select.select([self.conn], [], [], max(timeout, 0.0))
        if not ready:
            return []
        try:
            data = self.conn.recv(65536)
        except OSError as e:
            self._drop(f"PX4 connection failed: {e}")
            return []
        if not data:
            self._drop("PX4 closed the connection")
            return []
        self._buf += data
        msgs = []
        d = self.rx.dec
        for b in bytes(self._buf):  # a TCP stream: frames may span reads, so the parser keeps state here
            try:
                msg = d.parse_char(bytes([b]))
            except Exception:  # noqa: BLE001 - a broken frame from the peer is skipped
                msg = None
            if msg is not None and msg.get_type() not in ("BAD_DATA", "UNKNOWN"):
                msgs.append(msg)
        self._buf.clear()
        return msgs

    def _handle(self, msgs) -> bool:
        """True if an actuator message was among them."""
        got = False
        for msg in msgs:
            kind = msg.get_type()
            if kind == "HIL_ACTUATOR_CONTROLS":
                c = np.clip(np.nan_to_num(np.asarray(msg.controls[0:4], float)), 0.0, 1.0)
                self.armed = bool(msg.mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
                self.controls[:] = c if self.armed else 0.0  # all zero while disarmed anyway
                self.actuator_messages += 1
                if not self.lockstep:
                    self.events.append(("hil_lockstep", "first actuator message: stepping once per message"))
                self.lockstep = True
                got = True
            elif kind == "COMMAND_LONG" and msg.command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
                if int(msg.param1) == M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION:
                    self.state_interval_us = max(int(msg.param2), 0) if math.isfinite(msg.param2) else 0
                self._send([M.MAVLink_command_ack_message(msg.command, M.MAV_RESULT_ACCEPTED)])
        return got

    def _send(self, msgs) -> None:
        if self.conn is None:
            return
        try:
            self.conn.sendall(b"".join(self.wire.encode(m) for m in msgs))
        except OSError as e:
            self._drop(f"PX4 connection failed: {e}")

    # -- one physics step -----------------------------------------------------------------------------
    def sensor_messages(self, stack) -> list:
        i, r = self.row, stack.readings
        self.time_usec = int(round(stack.t * 1e6))
        out = []
        imu, mag, baro = r.get("imu"), r.get("mag"), r.get("baro")
        fields = 0
        acc = gyr = (0.0, 0.0, 0.0)
        if imu is not None and imu.present[i]:
            acc, gyr = _frd(imu.accel[i]), _frd(imu.gyro[i])
            fields |= ACCEL | GYRO
        field = (0.0, 0.0, 0.0)
        if mag is not None and mag.present[i]:
            field = tuple(x * TESLA_TO_GAUSS for x in _frd(mag.field_flu[i]))
            fields |= MAG
        press, palt, temp = 0.0, 0.0, 0.0
        if baro is not None and baro.present[i]:
            press, palt, temp = float(baro.pressure_pa[i]) / 100.0, float(baro.pressure_alt_m[i]), \
                float(baro.temperature_k[i]) - 273.15
            fields |= BARO
        out.append(M.MAVLink_hil_sensor_message(self.time_usec, *acc, *gyr, *field, press, 0.0, palt, temp, fields, 0))
        g = r.get("gnss")
        if g is not None and g.present[i]:
            vn, ve, vd = (float(x) for x in g.vel_ned[i])
            cog = int(round(math.degrees(math.atan2(ve, vn)) % 360 * 100)) % 36000 if math.hypot(vn, ve) > 0.2 else 65535

            def cm(x):
                return 65535 if not math.isfinite(x) or x * 100 >= 65535 else int(round(x * 100))
            out.append(M.MAVLink_hil_gps_message(
                int((SIM_EPOCH_UNIX + stack.t) * 1e6), int(g.fix_type[i]), int(round(g.lat_deg[i] * 1e7)),
                int(round(g.lon_deg[i] * 1e7)), int(round(g.alt_m[i] * 1000)), cm(float(g.eph_m[i])),
                cm(float(g.epv_m[i])), int(round(math.hypot(vn, ve) * 100)), int(round(vn * 100)), int(round(ve * 100)),
                int(round(vd * 100)), cog, int(g.satellites_used[i]), 0, 0))
        if self.state_interval_us > 0 and self.time_usec >= self._next_state_us:
            self._next_state_us = self.time_usec + self.state_interval_us
            s = stack.state[i]
            lat, lon, alt = (float(x[0]) for x in stack.origin.enu_to_geodetic(s[None, 0:3]))
            v = [max(-32767, min(32767, int(round(x * 100)))) for x in _ned(s[6:9])]
            acc_mg = [int(round(x / 9.80665 * 1000)) for x in acc]
            out.append(M.MAVLink_hil_state_quaternion_message(
                self.time_usec, _quat_frd_ned(s[3:6]), *_frd(s[9:12]), int(round(lat * 1e7)), int(round(lon * 1e7)),
                int(round(alt * 1000)), *v, 0, 0, *acc_mg))
        return out

    def __call__(self, stack) -> np.ndarray:
        """The stack's external controller: sensors out, actuators in, rotor thrusts back."""
        if self.conn is None:
            self._accept()
        self.steps += 1
        if self.conn is not None:
            self._send(self.sensor_messages(stack))
            if self.lockstep:
                deadline = time.monotonic() + (self.wait_armed_s if self.armed else self.wait_disarmed_s)
                while self.conn is not None:
                    if self._handle(self._read(deadline - time.monotonic())):
                        break
                    if time.monotonic() >= deadline:
                        self.late += 1
                        break
            else:
                self._handle(self._read(0.0))
        thrust = np.zeros((stack.n, 4))
        thrust[self.row] = self.controls * stack.params.rotor_thrust_max
        return thrust

    def close(self) -> None:
        if self.conn is not None:
            self.conn.close()
        self.server.close()


SERVO_16 = struct.Struct("<HHI16H")
SERVO_32 = struct.Struct("<HHI32H")
MAGIC_16, MAGIC_32 = 18458, 29569


class ArduPilotJsonBridge:
    def __init__(self, stack, host: str, port: int, row: int = 0, wait_s: float = 1.0) -> None:
        self.stack, self.row = stack, row
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, port))
        self.port = port
        self.peer = None
        self.wait_s = wait_s
        self.controls = np.zeros(4)
        self.frame_count: int | None = None
        self.last_reply: bytes | None = None
        self.pending = False  # a servo frame was applied and its answer is due after the physics step
        self.steps = 0
        self.frames = 0
        self.resent = 0
        self.bad = 0
        self.events: list[tuple[str, str]] = []
        self.home = np.asarray(stack.state[row, 0:3], float).copy()

    def reply(self, stack) -> bytes:
        i = self.row
        imu = stack.readings.get("imu")
        s = stack.state[i]
        gyro = _frd(imu.gyro[i]) if imu is not None else _frd(s[9:12])
        accel = _frd(imu.accel[i]) if imu is not None else (0.0, 0.0, -stack.params.gravity)
        body = {"timestamp": round(stack.t, 9), "imu": {"gyro": gyro, "accel_body": accel},
                "position": _ned(s[0:3] - self.home), "velocity": _ned(s[6:9]), "quaternion": _quat_frd_ned(s[3:6])}
        return ("\n" + json.dumps(body) + "\n").encode()

    def _recv(self, timeout: float):
        ready, _, _ = select.select([self.sock], [], [], max(timeout, 0.0))
        if not ready:
            return None
        data, addr = self.sock.recvfrom(2048)
        return data, addr

    def _parse(self, data: bytes):
        if len(data) >= SERVO_32.size and struct.unpack_from("<H", data)[0] == MAGIC_32:
            return SERVO_32.unpack_from(data)
        if len(data) >= SERVO_16.size and struct.unpack_from("<H", data)[0] == MAGIC_16:
            return SERVO_16.unpack_from(data)
        return None

    def __call__(self, stack) -> np.ndarray:
        self.steps += 1
        if self.pending and self.peer is not None:  # the answer to the last frame: the state it led to
            self.last_reply = self.reply(stack)
            self.sock.sendto(self.last_reply, self.peer)
            self.pending = False
        deadline = time.monotonic() + (self.wait_s if self.peer is not None else 0.0)
        while True:
            got = self._recv(deadline - time.monotonic())
            if got is None:
                break
            data, addr = got
            pkt = self._parse(data)
            if pkt is None:
                self.bad += 1
                continue
            _, _rate, count, *pwm = pkt
            if self.peer is None:
                self.events.append(("json_connected", f"ArduPilot connected from {addr[0]}:{addr[1]} on UDP {self.port}"))
            self.peer = addr
            if self.frame_count is not None and count == self.frame_count:
                self.resent += 1  # a resend: the same answer, no second step
                if self.last_reply is not None:
                    self.sock.sendto(self.last_reply, addr)
                continue
            if self.frame_count is not None and count < self.frame_count:
                self.events.append(("json_reset", f"frame_count went back from {self.frame_count} to {count}: "
                                                  "ArduPilot restarted"))
            self.frame_count = count
            self.frames += 1
            u = np.array([(p - 1000.0) / 1000.0 if 1000 <= p <= 2000 else 0.0 for p in pwm[0:4]])
            self.controls[:] = np.clip(u, 0.0, 1.0)
            self.pending = True
            break
        thrust = np.zeros((stack.n, 4))
        thrust[self.row] = self.controls * stack.params.rotor_thrust_max
        return thrust

    def close(self) -> None:
        self.sock.close()
