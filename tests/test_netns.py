"""Two hosts: two network namespaces made by the test, joined by a veth pair, a router on each,
the demo's agents split between them. The recording must equal a one-router run's."""

import os
import shutil
import subprocess
import uuid

import pytest

from conftest import assert_same_recording
from zuav.bus.session import wait_for_tcp


def sh(*cmd):
    return subprocess.run(list(cmd), capture_output=True, text=True)


@pytest.fixture
def two_hosts():
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.skip("needs root and iproute2 to create network namespaces")
    tag = uuid.uuid4().hex[:6]
    a, b = f"zuavA{tag}", f"zuavB{tag}"
    if sh("ip", "netns", "add", a).returncode != 0:
        pytest.skip("cannot create network namespaces here")
    sh("ip", "netns", "add", b)
    try:
        # the project's own test hosts: addresses exist only inside these two namespaces
        va, vb = f"va{tag}", f"vb{tag}"
        for cmd in (["ip", "link", "add", va, "type", "veth", "peer", "name", vb],
                    ["ip", "link", "set", va, "netns", a], ["ip", "link", "set", vb, "netns", b],
                    ["ip", "-n", a, "addr", "add", "10.213.7.1/30", "dev", va],
                    ["ip", "-n", b, "addr", "add", "10.213.7.2/30", "dev", vb],
                    ["ip", "-n", a, "link", "set", va, "up"], ["ip", "-n", b, "link", "set", vb, "up"],
                    ["ip", "-n", a, "link", "set", "lo", "up"], ["ip", "-n", b, "link", "set", "lo", "up"]):
            r = sh(*cmd)
            if r.returncode != 0:
                pytest.skip(f"cannot set up the veth pair: {' '.join(cmd)}: {r.stderr.strip()}")
        yield a, b, "10.213.7.1", "10.213.7.2"
    finally:
        sh("ip", "netns", "del", a)
        sh("ip", "netns", "del", b)


def test_demo_across_two_network_namespaces_is_still_deterministic(procs, tmp_path, two_hosts, demo_runs):
    ns_a, ns_b, ip_a, ip_b = two_hosts
    ep_a, ep_b = f"tcp/{ip_a}:7447", f"tcp/{ip_b}:7447"
    procs.start("router-a", "router", "--listen", ep_a, netns=ns_a)
    assert subprocess.run(["ip", "netns", "exec", ns_a, "true"]).returncode == 0
    procs.start("router-b", "router", "--listen", ep_b, "--connect", ep_a, netns=ns_b)
    scn = "scenarios/demo.toml"
    rec = procs.start("recorder", "record", "--scenario", scn, "--out", str(tmp_path / "r.mcap"), "--connect", ep_b,
                      netns=ns_b)
    uavs = [procs.start(f"uav/{i}", "uav", "--id", str(i), "--scenario", scn,
                        "--connect", ep_a if i % 2 else ep_b, netns=ns_a if i % 2 else ns_b) for i in (1, 2, 3, 4)]
    clock = procs.start("clock", "clock", "--scenario", scn, "--expect", "recorder/0", "--connect", ep_a,
                        "--start-timeout", "90", netns=ns_a)
    assert clock.wait(300) == 0, clock.output + "\n".join(p.output for p in uavs)
    for p in [*uavs, rec]:
        assert p.stop() == 0, p.output
    assert_same_recording(demo_runs[0][1] / "run.mcap", tmp_path / "r.mcap")
