"""Access control per role on a real mutual-TLS router (deploy/make_router_acl.py, issue #7): every
role may do what it needs and nothing else, and each rule is tried both ways."""

import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from procs import unique_world
from zuav.bus.session import free_tcp_port, wait_for_tcp

DEPLOY = Path(__file__).resolve().parent.parent / "deploy"
ROLES = ["clock", "operator", "observer", "recorder", "uav-1", "uav-2", "attacker-j1", "attacker-j2", "ground-link"]

# one process per identity performs a list of bus operations, then reports what it got back
ACT = r"""
import json, sys, time, zenoh
from zuav.bus.session import open_session
s = open_session(None, sys.argv[1])
out = []
for op in json.loads(sys.argv[2]):
    if op[0] == "put":
        s.put(op[1], op[2], encoding=zenoh.Encoding(op[3]))
    elif op[0] == "get":
        replies = [r for r in s.get(op[1], payload=op[2], timeout=3.0) if r.ok is not None]
        out.append(len(replies))
time.sleep(0.5)
s.close()
print(json.dumps(out))
"""


def client_config(tmp: Path, certs: Path, port: int, cn: str) -> str:
    conf = {"mode": "client", "connect": {"endpoints": [f"tls/localhost:{port}"]},
            "scouting": {"multicast": {"enabled": False}},
            "transport": {"link": {"tls": {"root_ca_certificate": str(certs / "ca.pem"),
                                           "connect_certificate": str(certs / f"{cn}.pem"),
                                           "connect_private_key": str(certs / f"{cn}.key"), "enable_mtls": True}}}}
    path = tmp / f"{cn}.json5"
    path.write_text(json.dumps(conf))
    return str(path)


@pytest.fixture
def roles(tmp_path, procs):
    if shutil.which("openssl") is None:
        pytest.skip("openssl is needed to make test certificates")
    certs = tmp_path / "certs"
    subprocess.run(["bash", str(DEPLOY / "make-certs.sh"), str(certs), *ROLES], check=True, capture_output=True)
    port = free_tcp_port()
    router_conf = tmp_path / "router.json5"
    subprocess.run([sys.executable, str(DEPLOY / "make_router_acl.py"), str(router_conf), "--certs", str(certs),
                    "--listen", f"tls/localhost:{port}", "--uavs", "1", "2", "--attackers", "j1:jammer", "j2:jammer"],
                   check=True)
    procs.start("router", "router", "--config", str(router_conf))
    assert wait_for_tcp("127.0.0.1", port, 20)
    return {cn: client_config(tmp_path, certs, port, cn) for cn in ROLES}


def act(config: str, ops: list) -> list:
    res = subprocess.run([sys.executable, "-c", ACT, config, json.dumps(ops)], capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout.strip().splitlines()[-1])


def test_every_role_may_do_what_it_needs_and_nothing_else(procs, roles, tmp_path):
    world = unique_world("roles")
    scn = tmp_path / "s.toml"
    parked = "start = [{x}, 0.0, 0.0]\ntakeoff_time_s = 1e9\n"
    switched = '[[attackers]]\nid = "{j}"\nkind = "jammer"\neirp_dbm = -90.0\n[attackers.activation]\nuser = true\n'
    scn.write_text(f'name = "{world}"\nduration_s = 6.0\n[[vehicles]]\nid = 1\n' + parked.format(x=0.0)
                   + "[[vehicles]]\nid = 2\n" + parked.format(x=5.0) + switched.format(j="j1") + switched.format(j="j2"))
    uavs = [procs.start(f"uav/{i}", "uav", "--id", str(i), "--scenario", str(scn), "--config", roles[f"uav-{i}"])
            for i in (1, 2)]
    rec = procs.start("recorder", "record", "--scenario", str(scn), "--out", str(tmp_path / "r.mcap"),
                      "--config", roles["recorder"])
    jammers = [procs.start(f"jammer/{j}", "jammer", "--id", j, "--scenario", str(scn), "--config", roles[f"attacker-{j}"])
               for j in ("j1", "j2")]
    for a in (*uavs, *jammers, rec):
        assert a.wait_for_line("joined world" if a is not rec else "recording world", 30), a.output
    echo = procs.start("echo", "echo", f"zuav/{world}/**", "--config", roles["observer"])
    # observer: sees who is there, and what state they are in
    status = subprocess.run([sys.executable, "-m", "zuav.cli", "status", "--world", world, "--config",
                             roles["observer"]], capture_output=True, text=True, timeout=30).stdout
    assert "uav/1  joining" in status and "uav/2  joining" in status and "recorder/0" in status, status
    cmd = "application/json;zuav.Command"
    takeoff = json.dumps({"kind": "takeoff", "altitude": 3.0})
    step = json.dumps({"k": 0, "t": 0.0, "dt": 0.04})
    k = f"zuav/{world}"
    # observer: may not command, may not step anyone
    assert act(roles["observer"], [["put", f"{k}/uav/1/cmd", takeoff, cmd], ["get", f"{k}/step/uav/1", step]]) == [0]
    # the clock identity may step, but not command; a UAV may not command itself nor forge another's keys
    act(roles["clock"], [["put", f"{k}/uav/1/cmd", takeoff, cmd]])
    rf = json.dumps({"t": 0.0, "emitter": "from-uav-1", "kind": "noise_jammer", "active": False,
                     "pos_enu": [0.0, 0.0, 0.0], "eirp_dbm": -100.0, "center_hz": 1575.42e6, "bandwidth_hz": 2.046e6})
    act(roles["uav-1"], [["put", f"{k}/uav/1/cmd", takeoff, cmd], ["put", f"{k}/uav/2/truth", "forged", "text/plain"],
                         ["put", f"{k}/air/rf/from-uav-1", rf, "application/json;zuav.RfEmission"]])
    # operator: may command and switch attackers; an observer may not switch them
    on = json.dumps({"enabled": True})
    act(roles["operator"], [["put", f"{k}/uav/2/cmd", takeoff, cmd],
                            ["put", f"{k}/attack/j1/control", on, "application/json;zuav.AttackControl"]])
    act(roles["observer"], [["put", f"{k}/attack/j2/control", on, "application/json;zuav.AttackControl"]])
    deadline = time.monotonic() + 10
    while not any("air/rf/from-uav-1" in x for x in echo.lines) and time.monotonic() < deadline:
        time.sleep(0.1)
    clock = procs.start("clock", "clock", "--scenario", str(scn), "--expect", "recorder/0", "--step-timeout", "40", "--config", roles["clock"])
    assert clock.wait(60) == 0, clock.output + rec.output + uavs[0].output
    deadline = time.monotonic() + 10
    while sum(f"{k}/uav/2/setpoint" in x for x in echo.lines) < 150 and time.monotonic() < deadline:
        time.sleep(0.1)
    one = [x for x in echo.lines if f"{k}/uav/1/setpoint" in x]
    two = [x for x in echo.lines if f"{k}/uav/2/setpoint" in x]
    assert len(one) == len(two) == 150  # the observer watched both vehicles being stepped by the clock
    assert all('"armed":false' in r for r in one)  # nobody allowed to command uav/1 did
    assert '"armed":true' in two[-1]  # the operator's command flew uav/2
    assert any(f"{k}/air/rf/from-uav-1" in x for x in echo.lines)  # a UAV may use the open air
    assert not any(f"{k}/uav/2/truth" in x and "INVALID" in x for x in echo.lines)  # ... not another's keys
    j1 = [x for x in echo.lines if f"{k}/air/rf/j1" in x]
    j2 = [x for x in echo.lines if f"{k}/air/rf/j2" in x]
    assert len(j1) == len(j2) == 150  # both jammers took part in lockstep under their identities
    assert all('"active":true' in x for x in j1)  # the operator switched j1 on
    assert all('"active":false' in x for x in j2)  # the observer could not switch j2
    assert rec.stop() == 0
    from mcap.reader import make_reader

    with open(tmp_path / "r.mcap", "rb") as f:
        topics = {c.topic for c in make_reader(f).get_summary().channels.values()}
    assert {f"{k}/uav/1/truth", f"{k}/uav/2/truth"} <= topics  # the recorder took part and recorded


def test_the_ground_link_reaches_its_vehicle_and_the_recorder_publishes_its_events(procs, roles):
    """Issue #16: the generated ACL had no ground-link role, so no drone received its MAVLink uplink under
    mTLS, and the recorder could not publish its own events. A UAV may still not forge its own uplink."""
    world = unique_world("gl")
    k = f"zuav/{world}"
    up = procs.start("echo-up", "echo", f"{k}/uav/1/mavlink/up", "--config", roles["uav-1"])
    ev = procs.start("echo-ev", "echo", f"{k}/event/**", "--config", roles["observer"])
    for e in (up, ev):
        assert e.wait_for_line("subscribed to", 30), e.output
    event = json.dumps({"t": 0.0, "source": "recorder/0", "kind": "recording_started", "detail": "x"})

    def until_seen(echo, text: str, op) -> bool:  # put until the watcher has it (routes take a moment)
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            act(*op)
            if any(text in x for x in echo.lines):
                return True
        return False

    ground = [roles["ground-link"], [["put", f"{k}/uav/1/mavlink/up", "ground", "application/mavlink2"]]]
    assert until_seen(up, "67726f756e64", ground), up.output  # "ground" in hex
    act(roles["uav-1"], [["put", f"{k}/uav/1/mavlink/up", "forged", "application/mavlink2"]])
    ground2 = [roles["ground-link"], [["put", f"{k}/uav/1/mavlink/up", "again", "application/mavlink2"]]]
    assert until_seen(up, "616761696e", ground2), up.output  # "again"
    assert not any("666f72676564" in x for x in up.lines), up.output  # "forged": a UAV may not forge its uplink
    rec = [roles["recorder"], [["put", f"{k}/event/recorder/0", event, "application/json;zuav.Event"]]]
    assert until_seen(ev, "recording_started", rec), ev.output
