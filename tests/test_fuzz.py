"""Fuzzing a running UAV (issue #7): schema-valid but adversarial messages generated from `schemas/`
(hypothesis-jsonschema), and mutated or random payloads, on every key it subscribes to. It must keep
stepping, stay inside its geofence and count what it rejected. Bounded for CI: a few hundred messages
in real time; `python -m benchmarks.fuzz` runs longer."""

import json
import os
import signal
import subprocess
import sys
import threading
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import stop_orchestrator
from procs import ProcessTree, small_scenario, unique_world
from zuav.bus.session import free_tcp_port, wait_for_tcp

hypothesis_jsonschema = pytest.importorskip("hypothesis_jsonschema")

from zuav.bus import codec, keys  # noqa: E402
from zuav.bus import messages as m  # noqa: E402

pytestmark = pytest.mark.exclusive  # a live UAV in a real-time world (zuav up, default MAVLink ports)

FUZZED = {"cmd": m.Command, "air/rf/fuzz": m.RfEmission, "air/acoustic/fuzz": m.AcousticEmission,
          "air/optical/fuzz": m.OpticalEmission}


class World:
    def __init__(self, tmp):
        import zenoh

        from zuav.bus.session import open_session

        self.world = unique_world("fuzz")
        scn = small_scenario(tmp / "f.toml", self.world, vehicles=1, duration=9999.0)
        port = free_tcp_port()
        self.ep = f"tcp/127.0.0.1:{port}"
        self.p = subprocess.Popen([sys.executable, "-m", "zuav.cli", "up", scn, "--listen", self.ep, "--no-record"],
                                  stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                  env=os.environ | {"PYTHONUNBUFFERED": "1"})
        self.p.tree = ProcessTree(self.p.pid)
        self.lines = []
        threading.Thread(target=lambda: [self.lines.append(x) for x in self.p.stdout], daemon=True).start()
        assert wait_for_tcp("127.0.0.1", port, 30)
        self.session = open_session([self.ep])
        self.truth = []
        self.session.declare_subscriber(keys.truth(self.world, 1),
                                        lambda s: self.truth.append(json.loads(s.payload.to_bytes())))
        deadline = time.monotonic() + 60
        while not self.truth and time.monotonic() < deadline:
            time.sleep(0.1)
        assert self.truth, "".join(self.lines)
        self.sent = 0
        self.zenoh = zenoh

    def put(self, leaf: str, payload: bytes, encoding: str) -> None:
        key = f"{keys.world(self.world)}/{leaf}" if leaf.startswith("air/") else f"{keys.uav(self.world, 1, leaf)}"
        self.session.put(key, payload, encoding=self.zenoh.Encoding(encoding))
        self.sent += 1

    def close(self):
        self.session.close()
        self.p.send_signal(signal.SIGINT)
        try:
            self.p.wait(60)
        finally:
            stop_orchestrator(self.p)


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    w = World(tmp_path_factory.mktemp("fuzz"))
    yield w
    w.close()


def schema_strategy(cls):
    return hypothesis_jsonschema.from_schema(codec.json_schema(cls))


@settings(max_examples=150, deadline=None, suppress_health_check=list(HealthCheck))
@given(data=st.data())
def test_schema_valid_adversarial_messages_on_every_subscribed_key(world, data):
    leaf = data.draw(st.sampled_from(sorted(FUZZED)))
    cls = FUZZED[leaf]
    doc = data.draw(schema_strategy(cls))
    world.put(leaf, json.dumps(doc).encode(), codec.encoding_of(cls))


@settings(max_examples=100, deadline=None, suppress_health_check=list(HealthCheck))
@given(leaf=st.sampled_from(sorted(FUZZED)), payload=st.binary(max_size=200), enc=st.sampled_from([
    "application/json;zuav.Command", "application/json;zuav.RfEmission", "text/plain", "application/octet-stream"]))
def test_random_and_mutated_payloads_on_every_subscribed_key(world, leaf, payload, enc):
    world.put(leaf, payload, enc)


def test_the_uav_survived_stayed_in_its_geofence_and_counted_what_it_rejected(world):
    from zuav.bus.tools import agent_states
    from zuav.scenario import GeofenceSpec

    n_truth = len(world.truth)
    deadline = time.monotonic() + 10
    while len(world.truth) < n_truth + 25 and time.monotonic() < deadline:
        time.sleep(0.1)
    assert len(world.truth) >= n_truth + 25, "the UAV stopped stepping"
    fence = GeofenceSpec()
    for row in world.truth:
        x, y, z = row["pos_enu"]
        assert (x - 5.0) ** 2 + y ** 2 <= (fence.max_horizontal_m + 5.0) ** 2 and z <= fence.max_altitude_m + 2.0
    state = agent_states(world.session, world.world)["uav/1"]
    assert state.state in ("stepping", "lagging"), state
    assert 0 < state.rejected_messages <= world.sent
    print(f"\nfuzzing: {world.sent} messages sent, {state.rejected_messages} rejected, UAV {state.state} at t={state.t:.1f} s")
