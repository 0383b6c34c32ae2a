"""The live view (zuav.live): `zuav up` serves a running world to Foxglove over its WebSocket protocol.

A real client (the `websockets` package speaking Foxglove's protocol, subprotocol foxglove.sdk.v1, as the
foxglove-sdk server offers it) connects to a real `zuav up` on 127.0.0.1: it gets the server's info, the
advertised channels, subscribes, and every message it receives is checked: zuav's against the JSON
Schema the channel advertised, Foxglove's by building the official message from it (foxglove-sdk's
classes, generated from Foxglove's schemas: an unknown field, a wrong type or a bad enum value fails).
It then publishes a command through the same connection and the vehicle flies it."""

import asyncio
import json
import os
import signal
import struct
import subprocess
import sys
import threading
import time

import pytest

websockets = pytest.importorskip("websockets")
pytest.importorskip("foxglove.messages")

from conftest import stop_orchestrator  # noqa: E402
from foxglove_check import check_foxglove  # noqa: E402
from procs import ProcessTree, unique_world  # noqa: E402
from zuav.bus.session import free_tcp_port  # noqa: E402

# -- the test ---------------------------------------------------------------------------------------------
def _up(tmp_path, scenario_text: str):
    port, router = free_tcp_port(), free_tcp_port()
    scn = tmp_path / "live.toml"
    scn.write_text(scenario_text)
    p = subprocess.Popen([sys.executable, "-m", "zuav.cli", "up", str(scn), "--listen", f"tcp/127.0.0.1:{router}",
                          "--no-mavlink", "--no-record", "--view-port", str(port), "--out", str(tmp_path / "o")],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         env=os.environ | {"PYTHONUNBUFFERED": "1"})
    p.tree = ProcessTree(p.pid)
    lines: list[str] = []
    threading.Thread(target=lambda: [lines.append(x) for x in p.stdout], daemon=True).start()
    return p, port, lines, str(scn)


async def _session(port: int, world: str, lines: list[str]):
    deadline = time.monotonic() + 90
    while True:
        try:
            ws = await websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"], max_size=None)
            break
        except OSError:
            assert time.monotonic() < deadline, "the live view never listened:\n" + "".join(lines)
            await asyncio.sleep(0.3)
    out = {"channels": {}, "messages": {}, "info": None}
    try:
        info = json.loads(await asyncio.wait_for(ws.recv(), 10))
        out["info"] = info
        channels = out["channels"]
        base = f"zuav/{world}"
        wanted = {f"{base}/uav/1/truth", f"{base}/uav/1/estimate", f"{base}/uav/1/foxglove/location",
                  f"{base}/uav/1/foxglove/scene", f"{base}/uav/1/foxglove/pose", f"{base}/uav/1/foxglove/estimate_pose",
                  f"{base}/uav/1/foxglove/gnss_location", f"{base}/uav/1/foxglove/path", f"{base}/uav/1/foxglove/plan",
                  f"{base}/foxglove/log/uav/1", f"{base}/air/rf/jam/foxglove/scene", f"{base}/uav/1/setpoint"}
        subscribed: dict[int, str] = {}
        ids = iter(range(1, 10_000))
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            frame = await asyncio.wait_for(ws.recv(), 30)
            if isinstance(frame, str):
                d = json.loads(frame)
                refused = d["op"] == "status" and d.get("message", "").startswith("Unknown channel ID: ")
                if refused:  # the SDK's server can refuse a subscription to a channel it advertised a moment
                    # before, while this client was connecting: ask again, as a client would
                    cid = int(d["message"].rsplit(":", 1)[1])
                    sid = next(ids)
                    topic = next(t for t, c in channels.items() if c["id"] == cid)
                    for old_sid in [s for s, t in subscribed.items() if t == topic]:
                        del subscribed[old_sid]
                    subscribed[sid] = topic
                    await asyncio.sleep(0.2)
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": sid, "channelId": cid}]}))
                if d["op"] == "advertise":
                    new = []
                    for c in d["channels"]:
                        channels[c["topic"]] = c
                        # a channel created while this client connected may be advertised twice: subscribe once
                        # (a subscribe naming a channel twice is refused whole)
                        if c["topic"] in wanted and c["topic"] not in subscribed.values():
                            sid = next(ids)
                            subscribed[sid] = c["topic"]
                            new.append({"id": sid, "channelId": c["id"]})
                    if new:
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                continue
            assert frame[0] == 0x01  # message data: opcode, subscription id, log time, payload
            sid, log_time = struct.unpack_from("<IQ", frame, 1)
            topic = subscribed[sid]
            out["messages"].setdefault(topic, []).append((log_time, frame[13:]))
            once = {f"{base}/foxglove/log/uav/1", f"{base}/uav/1/foxglove/path", f"{base}/uav/1/foxglove/plan",
                    f"{base}/air/rf/jam/foxglove/scene"}  # drawn when something changes
            if all(len(out["messages"].get(t, [])) >= (1 if t in once else 3) for t in wanted):
                break
        out["missing"] = sorted(t for t in wanted if t not in out["messages"])
        # a command through the same connection (client publish): hold, and the vehicle holds
        await ws.send(json.dumps({"op": "advertise", "channels": [
            {"id": 7, "topic": f"{base}/uav/1/cmd", "encoding": "json", "schemaName": "zuav.Command"},
            {"id": 8, "topic": f"{base}/uav/1/truth", "encoding": "json", "schemaName": "zuav.UavTruth"}]}))
        await asyncio.sleep(0.5)
        await ws.send(b"\x01" + struct.pack("<I", 8) + b'{"t": 0.0}')  # not a topic a client may publish on
        await ws.send(b"\x01" + struct.pack("<I", 7) + json.dumps({"kind": "hold"}).encode())
        sp_topic = f"{base}/uav/1/setpoint"
        sp_sid = next(s for s, t in subscribed.items() if t == sp_topic)
        deadline = time.monotonic() + 20
        out["held"] = False
        while time.monotonic() < deadline and not out["held"]:
            frame = await asyncio.wait_for(ws.recv(), 10)
            if isinstance(frame, bytes) and struct.unpack_from("<I", frame, 1)[0] == sp_sid:
                out["held"] = json.loads(frame[13:])["mode"] == "hold"
    finally:
        await ws.close()
    return out


@pytest.mark.exclusive  # real time: zuav up, a client waiting on what it sends
def test_zuav_up_serves_the_world_to_a_foxglove_client_and_takes_a_command_back(tmp_path):
    import jsonschema

    world = unique_world("live")
    text = (f'name = "{world}"\nduration_s = 9999.0\nseed = 3\n'
            '[[vehicles]]\nid = 1\nstart = [0.0, 0.0, 0.0]\ntakeoff_time_s = 1.0\n'
            'mission = [[40.0, 0.0, 10.0], [40.0, 40.0, 10.0], [0.0, 40.0, 10.0], [0.0, 0.0, 10.0]]\n'
            '[[attackers]]\nid = "jam"\nkind = "jammer"\npos = [300.0, 0.0, 2.0]\neirp_dbm = -30.0\n')
    p, port, lines, scn = _up(tmp_path, text)
    try:
        got = asyncio.run(asyncio.wait_for(_session(port, world, lines), 180))
    finally:
        p.send_signal(signal.SIGINT)
        try:
            p.wait(60)
        finally:
            stop_orchestrator(p, scn)
    assert p.survivors == []
    assert any(f"live view on ws://127.0.0.1:{port}" in line for line in lines), "".join(lines[:10])
    assert got["missing"] == [], "".join(lines[-30:])
    info = got["info"]
    assert info["op"] == "serverInfo" and "clientPublish" in info["capabilities"] and "json" in info["supportedEncodings"]
    schemas = {c["schemaName"] for c in got["channels"].values()}
    assert {"foxglove.LocationFix", "foxglove.SceneUpdate", "foxglove.PoseInFrame", "foxglove.Log",
            "zuav.UavTruth", "zuav.UavEstimate"} <= schemas
    checked = 0
    for topic, msgs in got["messages"].items():
        ch = got["channels"][topic]
        assert ch["encoding"] == "json" and ch["schemaEncoding"] == "jsonschema"
        for log_time, payload in msgs:
            assert log_time > 0
            if ch["schemaName"].startswith("foxglove."):
                check_foxglove(ch["schemaName"], payload)
            else:
                jsonschema.validate(json.loads(payload), json.loads(ch["schema"]))
            checked += 1
    assert checked >= 30
    assert got["held"], "the vehicle did not hold after a hold command through the view:\n" + "".join(lines[-30:])
    assert any("refused a client's message" in line and "/uav/1/truth" in line for line in lines), "".join(lines[-30:])


def test_a_second_view_on_a_taken_port_serves_on_another_and_says_so():
    """Two worlds' views on one machine: the second does not fail (a live view is for people; zuav up's
    world goes on without one), it takes a free port and says which."""
    from zuav.bus.session import open_session
    from zuav.live import LiveView

    session = open_session(mode="router", listen=[f"tcp/127.0.0.1:{free_tcp_port()}"])
    first = LiveView(session, "w-a", port=0)
    try:
        second = LiveView(session, "w-b", port=first.port)
        try:
            assert second.port != first.port and f"port {first.port} is taken" in second.note
        finally:
            second.close()
    finally:
        first.close()
        session.close()
