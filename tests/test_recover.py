"""`zuav recover`: a killed recorder's file becomes a standard MCAP file that mcap's own reader opens."""

import json
import os
import signal
import subprocess
import sys
import threading
import time

from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from conftest import stop_orchestrator
from procs import ProcessTree, small_scenario, unique_world
from zuav.recording.repair import readable, repair
from zuav.recording.writer import McapBusWriter, recover


def cli(*args):
    return subprocess.run([sys.executable, "-m", "zuav.cli", *args], capture_output=True, text=True, timeout=120)


def small_recording(path, n=3000):
    from zuav.bus import codec
    from zuav.bus import messages as m

    w = McapBusWriter(path, chunk_size=4096, scenario_text="name = 'x'\n")
    for i in range(n):
        msg = m.Event(t=i * 0.01, source="uav/1", kind="mode", detail=str(i))
        w.add("zuav/x/event/uav/1", codec.encoding_of(m.Event), codec.encode(msg), codec.Stamp(i, i * 10_000_000, "uav/1"))
    w.close()
    return path


def count(path):
    with open(path, "rb") as f:
        r = make_reader(f)
        return r.get_summary().statistics.message_count, sum(1 for _ in r.iter_messages())


def test_a_killed_recorders_file_is_recovered_into_a_standard_file(procs, tmp_path):
    from test_lockstep import start_world

    world, scn, ep, agents = start_world(procs, tmp_path, vehicles=1, duration=600.0)
    clock = procs.start("clock", "clock", "--scenario", scn, "--expect", "recorder/0", "--connect", ep)
    rec = tmp_path / "r.mcap"
    deadline = time.monotonic() + 60
    while not (rec.exists() and rec.stat().st_size > 200_000) and time.monotonic() < deadline:
        time.sleep(0.1)
    agents["recorder"].signal(signal.SIGKILL)
    assert clock.wait(30) == 4
    assert not readable(rec)  # mcap's make_reader cannot open it as it is
    linear = len(recover(rec))
    res = cli("recover", str(rec), str(tmp_path / "fixed.mcap"))
    assert res.returncode == 0, res.stderr
    assert f"{linear} messages" in res.stdout and "was unfinished" in res.stdout
    assert count(tmp_path / "fixed.mcap") == (linear, linear)
    with open(tmp_path / "fixed.mcap", "rb") as f:
        r = make_reader(f)
        assert {c.topic for c in r.get_summary().channels.values()} >= {f"zuav/{world}/uav/1/truth"}
        assert any(a.name == "scenario.toml" for a in r.iter_attachments())
    # in place: the repaired file takes the name, the damaged one is kept beside it
    res = cli("recover", str(rec))
    assert res.returncode == 0 and readable(rec) and (tmp_path / "r.mcap.damaged").exists()


def test_recover_refuses_what_is_not_a_recording(tmp_path):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    res = cli("recover", str(junk), str(tmp_path / "out.mcap"))
    assert res.returncode == 2 and "not an MCAP file" in res.stderr
    res = cli("recover", str(tmp_path / "missing.mcap"))
    assert res.returncode == 2 and "no such file" in res.stderr


@settings(max_examples=60, deadline=None)
@given(cut=st.floats(0.05, 0.999))
def test_any_truncation_recovers_to_a_readable_file_with_every_complete_message(tmp_path_factory, cut):
    d = tmp_path_factory.mktemp("cut")
    full = small_recording(d / "full.mcap")
    data = full.read_bytes()
    damaged = d / "damaged.mcap"
    damaged.write_bytes(data[: max(8, int(len(data) * cut))])
    rep = repair(damaged, d / "fixed.mcap")
    assert readable(d / "fixed.mcap")
    assert count(d / "fixed.mcap") == (rep.messages, rep.messages) == (len(recover(damaged)),) * 2


def test_zuav_run_recovers_the_recording_by_itself_when_its_recorder_dies(tmp_path):
    world = unique_world("recdie")
    scn = small_scenario(tmp_path / "r.toml", world, vehicles=1, duration=600.0)
    out = tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-m", "zuav.cli", "run", scn, "--out", str(out), "--no-progress"],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         env=os.environ | {"PYTHONUNBUFFERED": "1"})
    p.tree = ProcessTree(p.pid)
    lines = []
    threading.Thread(target=lambda: [lines.append(x) for x in p.stdout], daemon=True).start()
    try:
        rec = out / "run.mcap"
        deadline = time.monotonic() + 60
        while not (rec.exists() and rec.stat().st_size > 100_000) and time.monotonic() < deadline:
            time.sleep(0.1)
        recorder = p.tree.find("zuav.agents.recorder")
        assert recorder, "".join(lines)
        os.kill(recorder[0], signal.SIGKILL)
        assert p.wait(60) == 3
    finally:
        stop_orchestrator(p)
    text = "".join(lines)
    assert "recording was unfinished; recovered" in text
    summary = json.loads((out / "summary.json").read_text())
    assert summary["recording_recovered"]["messages"] > 100 and readable(out / "run.mcap")
    assert p.survivors == []
