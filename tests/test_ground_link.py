"""The ground link's sockets (agents/ground_link.py) against real TCP clients on 127.0.0.1 and a real Zenoh
session: clients that vanish, and what they leave for the next one."""

import socket
import struct
import time

import pytest

from zuav.agents.ground_link import GroundLinkAgent
from zuav.bus.session import free_tcp_port, open_session
from zuav.mavlink.wire import Wire
from zuav.mavlink.wire import mavlink as M
from zuav.scenario import parse_scenario


def _until(cond, timeout: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.005)
    return cond()


@pytest.mark.parametrize("how", ["reset", "stalled"])
def test_a_tcp_client_that_goes_away_mid_telemetry_leaves_the_uplink_working_for_the_next(how):
    """A client gone while the downlink writes to it: the writer used to close its socket while the
    reader's selector still held it; the next client got the same descriptor, its registration raised,
    and the reader thread ended: every uplink of the world went dead while telemetry still flowed (the
    full suite's test_mavlink_live failures on 637ddc2). "reset": the client resets its connection (the
    writer and the reader race to notice; twenty clients in a row). "stalled": the client never reads,
    the writer's buffer fills, only the writer notices (the old code failed this every time)."""
    tcp = free_tcp_port()
    scn = parse_scenario(f'name = "gl"\nduration_s = 10.0\n[mavlink]\nenabled = true\napi_port = {free_tcp_port()}\n'
                         f'gcs_port = {free_tcp_port()}\ntcp_port = {tcp}\n'
                         '[[vehicles]]\nid = 1\nstart = [0.0, 0.0, 0.0]\n')
    session = open_session(mode="router", listen=[f"tcp/127.0.0.1:{free_tcp_port()}"])
    agent = GroundLinkAgent(session, "gl-test", scn)
    port = agent.ports[1]
    command = Wire(255, 190).encode(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 242,
                                                                   0, 0, 0, 0, 0, 0))
    telemetry = Wire(1, 1).encode(M.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3))
    if how == "stalled":
        telemetry *= 2000  # ~40 kB a write: a client that reads nothing fills its buffers within a few
    try:
        for k in range(20 if how == "reset" else 3):
            gone = socket.create_connection(("127.0.0.1", tcp), timeout=5)
            assert _until(lambda: len(port.tcp_clients) == 1), f"client {k} was never accepted"
            if how == "reset":
                gone.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
                gone.close()
            gone.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096) if how == "stalled" else None
            assert _until(lambda: (port.send(telemetry), not port.tcp_clients)[1], 20), "the gone client is still served"
            with socket.create_connection(("127.0.0.1", tcp), timeout=5) as nxt:
                nxt.sendall(command)
                assert _until(lambda: any(command in data for _vid, data in list(agent._up_in))), (
                    f"after client {k} went away ({how}), the next client's command never reached the uplink")
                agent._up_in.clear()
            assert _until(lambda: not port.tcp_clients)
            if how == "stalled":
                gone.close()
        assert agent._reader.is_alive()
    finally:
        agent.stopped.set()
        agent.close()
        session.close()
