"""A longer fuzzing run against a live UAV than the test suite's (issue #7).

    python -m benchmarks.fuzz [N]          # default 3000 messages

Starts `zuav up` on a free loopback port with one vehicle, sends N generated messages (schema-valid
ones from hypothesis-jsonschema over `schemas/`, and random bytes) to every key the UAV subscribes to,
then prints one JSON line: messages tried, rejected by the UAV, and failures (the UAV stopped stepping,
left its geofence or failed a step) - which must be zero.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import zenoh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis_jsonschema import from_schema

from zuav.bus import codec, keys
from zuav.bus import messages as m
from zuav.bus.session import free_tcp_port, open_session, wait_for_tcp
from zuav.bus.tools import agent_states
from zuav.scenario import GeofenceSpec

KEYS = {"cmd": m.Command, "air/rf/fuzz": m.RfEmission, "air/acoustic/fuzz": m.AcousticEmission,
        "air/optical/fuzz": m.OpticalEmission}
SCENARIO = """name = "{w}"
duration_s = 80000.0
[[vehicles]]
id = 1
start = [0.0, 0.0, 0.0]
takeoff_time_s = 1.0
takeoff_alt_m = 5.0
mission_end = "hold"
"""


def main(argv: list[str]) -> int:
    n = int(argv[0]) if argv else 3000
    world = f"fuzzbench-{os.getpid()}"
    with tempfile.TemporaryDirectory() as d:
        scn = Path(d) / "f.toml"
        scn.write_text(SCENARIO.format(w=world))
        port = free_tcp_port()
        ep = f"tcp/127.0.0.1:{port}"
        p = subprocess.Popen([sys.executable, "-m", "zuav.cli", "up", str(scn), "--listen", ep, "--no-record"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        failures, sent = [], [0]
        try:
            if not wait_for_tcp("127.0.0.1", port, 30):
                raise RuntimeError("zuav up did not start")
            session = open_session([ep])
            truth = []
            session.declare_subscriber(keys.truth(world, 1), lambda s: truth.append(json.loads(s.payload.to_bytes())))
            deadline = time.monotonic() + 60
            while not truth and time.monotonic() < deadline:
                time.sleep(0.1)

            def put(leaf, payload, enc):
                key = f"{keys.world(world)}/{leaf}" if leaf.startswith("air/") else keys.uav(world, 1, leaf)
                session.put(key, payload, encoding=zenoh.Encoding(enc))
                sent[0] += 1
                time.sleep(0.002)  # a bounded rate: ~500 messages/s at most

            @settings(max_examples=n, deadline=None, suppress_health_check=list(HealthCheck), database=None)
            @given(data=st.data())
            def fuzz(data):
                leaf = data.draw(st.sampled_from(sorted(KEYS)))
                if data.draw(st.booleans()):
                    doc = data.draw(from_schema(codec.json_schema(KEYS[leaf])))
                    put(leaf, json.dumps(doc).encode(), codec.encoding_of(KEYS[leaf]))
                else:
                    put(leaf, data.draw(st.binary(max_size=300)), codec.encoding_of(KEYS[leaf]))

            t0 = time.monotonic()
            fuzz()
            wall = time.monotonic() - t0
            seen = len(truth)
            time.sleep(2.0)
            if len(truth) <= seen:
                failures.append("the UAV stopped stepping")
            fence = GeofenceSpec()
            if any(r["pos_enu"][0] ** 2 + r["pos_enu"][1] ** 2 > fence.max_horizontal_m ** 2
                   or r["pos_enu"][2] > fence.max_altitude_m + 2.0 for r in truth):
                failures.append("the UAV left its geofence")
            state = agent_states(session, world).get("uav/1")
            if state is None or state.state == "failed":
                failures.append(f"the UAV's state is {state.state if state else 'unknown'}")
            print(json.dumps({"name": "fuzz_live_uav", "tried": sent[0], "rejected": state.rejected_messages if state else None,
                              "failures": len(failures), "failure_reasons": failures, "wall_s": round(wall, 1)}))
            session.close()
        finally:
            p.send_signal(signal.SIGINT)
            try:
                p.wait(60)
            except subprocess.TimeoutExpired:
                p.kill()
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
