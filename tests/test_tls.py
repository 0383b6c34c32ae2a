"""deploy/: mutual TLS keeps outsiders off the bus; the access policy lets an observer watch, not command."""

import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from procs import unique_world
from zuav.bus.session import free_tcp_port, wait_for_tcp
from zuav.scenario import Timing

DEPLOY = Path(__file__).resolve().parent.parent / "deploy"


def cli(*args, timeout=40):
    return subprocess.run([sys.executable, "-m", "zuav.cli", *args], capture_output=True, text=True, timeout=timeout)


@pytest.fixture
def mtls(tmp_path, procs):
    if shutil.which("openssl") is None:
        pytest.skip("openssl is needed to make test certificates")
    certs = tmp_path / "certs"
    subprocess.run(["bash", str(DEPLOY / "make-certs.sh"), str(certs), "agents", "observer", "stranger"],
                   check=True, capture_output=True)
    # the stranger's certificate comes from another CA
    other = tmp_path / "other"
    subprocess.run(["bash", str(DEPLOY / "make-certs.sh"), str(other), "agents"], check=True, capture_output=True)
    port = free_tcp_port()

    def local(text: str) -> str:
        text = text.replace('"certs/', f'"{certs}/').replace("tls/localhost:7470", f"tls/localhost:{port}")
        return re.sub(r"//.*", "", text)

    (tmp_path / "router.json5").write_text(local((DEPLOY / "router-mtls.json5").read_text()))
    client = local((DEPLOY / "client-mtls.json5").read_text())
    configs = {}
    for name, cert_dir, cn in (("agents", certs, "agents"), ("observer", certs, "observer"),
                               ("foreign", other, "agents")):
        text = client.replace(f"{certs}/agents.", f"{cert_dir}/{cn}.").replace(f"{certs}/ca.pem", f"{cert_dir}/ca.pem")
        if name == "foreign":
            text = text.replace(f"{other}/ca.pem", f"{certs}/ca.pem")  # trusts the router, but is not trusted
        (tmp_path / f"{name}.json5").write_text(text)
        configs[name] = str(tmp_path / f"{name}.json5")
    procs.start("router", "router", "--config", str(tmp_path / "router.json5"))
    assert wait_for_tcp("127.0.0.1", port, 20)
    return configs


def test_mtls_admits_project_certificates_and_refuses_others(procs, mtls):
    world = unique_world("tls")
    uav = procs.start("uav", "uav", "--id", "1", "--world", world, "--config", mtls["agents"])
    assert uav.wait_for_line("uav/1 joined world", 30), uav.output
    res = cli("status", "--world", world, "--config", mtls["agents"])
    assert [line.split()[0] for line in res.stdout.splitlines()] == ["uav/1"], res.stderr
    res = cli("status", "--world", world, "--config", mtls["foreign"])
    assert res.returncode == 2 and "cannot join the Zenoh bus" in res.stderr


def test_an_observer_sees_the_world_but_its_commands_are_dropped(procs, mtls, tmp_path):
    world = unique_world("acl")
    scn = tmp_path / "s.toml"
    parked = "start = [{x}, 0.0, 0.0]\ntakeoff_time_s = 1e9\n"
    scn.write_text(f'name = "{world}"\nduration_s = 6.0\n[[vehicles]]\nid = 1\n' + parked.format(x=0.0)
                   + "[[vehicles]]\nid = 2\n" + parked.format(x=5.0))
    uavs = [procs.start(f"uav/{i}", "uav", "--id", str(i), "--scenario", str(scn), "--config", mtls["agents"])
            for i in (1, 2)]
    for u in uavs:
        assert u.wait_for_line("joined world", 30), u.output
    listed = cli("status", "--world", world, "--config", mtls["observer"]).stdout.splitlines()
    assert [line.split()[0] for line in listed] == ["uav/1", "uav/2"]
    takeoff = '{"kind": "takeoff", "altitude": 3.0}'
    put = ("import sys, zenoh; from zuav.bus.session import open_session; s = open_session(None, sys.argv[1]); "
           "s.put(sys.argv[2], sys.argv[3], encoding=zenoh.Encoding('application/json;zuav.Command')); "
           "import time; time.sleep(0.5); s.close()")
    # the observer tells drone 1 to take off; an agent certificate tells drone 2 the same
    subprocess.run([sys.executable, "-c", put, mtls["observer"], f"zuav/{world}/uav/1/cmd", takeoff], check=True)
    subprocess.run([sys.executable, "-c", put, mtls["agents"], f"zuav/{world}/uav/2/cmd", takeoff], check=True)
    echo = procs.start("echo", "echo", f"zuav/{world}/uav/*/setpoint", "--config", mtls["observer"])
    assert echo.wait_for_line("zuav echo: subscribed to", 30), echo.output
    clock = procs.start("clock", "clock", "--scenario", str(scn), "--config", mtls["agents"])
    assert clock.wait(60) == 0, clock.output
    deadline = time.monotonic() + 5.0  # wait for the last setpoints to be printed, not a guess
    steps = round(6.0 * Timing().autopilot_hz)  # the scenario's 6 s, one setpoint per lockstep step
    while sum("/setpoint" in line for line in echo.lines) < 2 * steps and time.monotonic() < deadline:
        time.sleep(0.05)
    one = [line for line in echo.lines if "/uav/1/setpoint" in line]
    two = [line for line in echo.lines if "/uav/2/setpoint" in line]
    assert len(one) == len(two) == steps  # the observer watched both ...
    assert all('"armed":false' in r for r in one)  # ... its command to drone 1 never arrived ...
    assert '"armed":true' in two[-1]  # ... while the agent's command flew drone 2


def test_a_second_clock_on_a_running_world_is_refused(procs, tmp_path):
    from procs import small_scenario, wait_for_sim_time

    world = unique_world("twoclocks")
    # long enough to be still running when the second clock has started (one drone steps at ~30x real time
    # on a fast machine: a 60 s world could end before the second clock asks)
    scn = small_scenario(tmp_path / "s.toml", world, vehicles=1, duration=600.0)
    _, ep = procs.router()
    uav = procs.start("uav/1", "uav", "--id", "1", "--scenario", scn, "--connect", ep)
    assert uav.wait_for_line("joined world", 30)
    first = procs.start("clock", "clock", "--scenario", scn, "--connect", ep)
    wait_for_sim_time(ep, world, 2.0)
    again = procs.start("clock2", "clock", "--scenario", scn, "--connect", ep)
    assert again.wait(60) == 4, again.output
    assert "uav/1 failed: refused step" in again.output and "follows clock" in again.output, again.output
    # the world's own clock goes on stepping (20 s of simulated time more; a hand-started agent leaving with
    # its world's end is test_trust_exits' test)
    t_refused = wait_for_sim_time(ep, world, 0.0)
    wait_for_sim_time(ep, world, t_refused + 20.0)
    assert first.p.poll() is None and uav.p.poll() is None, first.output + uav.output
    assert "Traceback" not in first.output + uav.output
