"""`zuav run` (distributed) and `zuav up`: router, clock, one process per UAV and a recorder.

The run is stepped in lockstep to the scenario's end; then every process is stopped in order (clock,
UAVs, recorder, router) so the recording is finalised, and summary.json is built from the vehicles'
own end-of-run summaries in the recording. Any agent that crashes fails the run with its name; Ctrl-C
stops everything cleanly and keeps the recording; no process is left behind.
"""

from __future__ import annotations

import msgspec

import json
import sys
import time
from pathlib import Path

from mcap.reader import make_reader

from zuav.bus import codec, keys
from zuav.bus import messages as m
from zuav.bus.session import free_tcp_port, open_session, wait_for_tcp
from zuav.recording.repair import readable, repair
from zuav.runtime.agentproc import (AGENT_KINDS, EXIT_ABORTED, EXIT_FAILED, EXIT_INCOMPLETE, EXIT_INTERRUPTED,  # noqa: F401
                                    EXIT_OK, EXIT_SHUTDOWN_HUNG, SHUTDOWN_GRACE_S, AgentSpec)
from zuav.runtime.metrics import format_table, summary_text
from zuav.runtime.supervisor import Supervisor, describe_exit
from zuav.scenario import Scenario


class RunFailed(RuntimeError):
    pass





def warm_up_compiled_kernels(scn: Scenario | None = None) -> None:
    """Compile every kernel once here, before several processes would need them at once."""
    from zuav.runtime.warmup import warm_up

    warm_up(announce=lambda text: print(text, flush=True))


def start_zygote():
    """The zygote every agent of a run is forked from, or None where agents start from their commands."""
    from zuav.runtime import zygote

    if not zygote.available():
        return None
    try:
        return zygote.Zygote(tuple(dict.fromkeys(k.module for k in AGENT_KINDS.values())))
    except OSError as e:
        print(f"[zuav] agents start from their commands: {e}", flush=True)
        return None


def _messages_on(path: Path, wanted):
    """(parsed key, message) of a recording's channels whose key ``wanted`` takes, in log order: only
    the chunks that hold them are read (the summary's chunk and message indexes), not the whole file."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        try:
            summary = reader.get_summary()
        except Exception:  # noqa: BLE001 - no readable summary: every message is looked at
            summary = None
        if summary is None:
            topics = None
        else:
            topics = [c.topic for c in summary.channels.values() if (i := keys.parse(c.topic)) and wanted(i)]
            if not topics:
                return
        for _s, channel, message in reader.iter_messages(topics=topics):
            info = keys.parse(channel.topic)
            if info and wanted(info):
                yield info, message


def summaries_from_recording(path: Path) -> list[dict]:
    out = {}
    for info, message in _messages_on(path, lambda i: i.section == "uav" and len(i.rest) == 2
                                      and i.rest[1] == "summary"):
        s = codec.decode(message.data, m.UavSummary)
        out[s.id] = msgspec.to_builtins(s)
    return [out[k] for k in sorted(out)]


def attacker_reports(path: Path) -> list[dict]:
    """What attackers report of their own at the end of a run (a link attacker's frames sent and what it
    eavesdropped: its ``link_attack`` event), for summary.json's ``attackers``."""
    out = []
    for _info, message in _messages_on(path, lambda i: i.section == "event" and i.rest[:1] in (("attacker",), ("jammer",))):
        try:
            ev = codec.decode(message.data, m.Event)
        except codec.DecodeError:
            continue
        if ev.kind == "link_attack":
            out.append({"attacker": ev.source, "t_s": round(ev.t, 6), "report": ev.detail})
    return out


def observer_summaries(path: Path) -> list[dict]:
    """The Remote ID observers' end-of-run reconstructions in a recording."""
    out = {}
    for _info, message in _messages_on(path, lambda i: i.section == "rid" and len(i.rest) == 2 and i.rest[1] == "summary"):
        s = codec.decode(message.data, m.RidObserverSummary)
        out[s.observer] = msgspec.to_builtins(s)
    return [out[k] for k in sorted(out)]


def world_agents(scn: Scenario, scn_path: str, ep: str, *, ideal: bool = False, seed: int | None = None,
                 policy: str = "abort", step_timeout_s: float = 10.0, record: bool = True, realtime: bool = False,
                 mcap_path: Path | None = None, result_path: Path | None = None,
                 mavlink: bool = False, view_port: int | None = None) -> list[AgentSpec]:
    """Every agent of a scenario's world, in start order: router, recorder, the scenario's own agents
    (a UAV per vehicle, an emitter per [[emitters]] entry), the clock last."""
    common = {"scenario": scn_path, "ideal": ideal, "seed": seed, "mavlink": mavlink}
    w = scn.name
    specs = [AgentSpec("router", "0", w, (ep,))]
    if record:
        specs.append(AgentSpec("record", "0", w, (ep,), {"out": mcap_path, **common}))
    specs += [AgentSpec("uav", str(v.id), w, (ep,), common) for v in scn.vehicles]
    specs += [AgentSpec("emitter", e.id, w, (ep,), common) for e in scn.emitters]
    specs += [AgentSpec("jammer" if a.kind == "jammer" else "attacker", a.id, w, (ep,), common) for a in scn.attackers]
    specs += [AgentSpec("rid-observer", o.id, w, (ep,), common) for o in scn.observers]
    if scn.mavlink.enabled or mavlink:
        specs.append(AgentSpec("ground-link", "0", w, (ep,), common))
    if view_port is not None:  # the live view (zuav.live): it only listens, the clock never waits for it
        specs.append(AgentSpec("view", "0", w, (ep,), {"scenario": scn_path, "port": view_port}))
    clock = {**common, "policy": policy, "step_timeout": step_timeout_s, "result": result_path,
             "expect": ["recorder/0"] if record else None, "realtime": realtime, "forever": realtime}
    specs.append(AgentSpec("clock", "0", w, (ep,), clock))
    return specs


def _label(spec: AgentSpec) -> str:
    """How the orchestrator names an agent in its output."""
    return {"router": "router", "record": "recorder", "clock": "clock"}.get(spec.kind, spec.name)


def run_distributed(scn: Scenario, scn_path: str, out_dir: Path, *, ideal: bool = False, seed: int | None = None,
                    policy: str = "abort", realtime: bool = False, listen: str | None = None,
                    record: bool = True, step_timeout_s: float = 10.0, out=None,
                    progress: bool = True, mavlink: bool = False, view_port: int | None = None) -> tuple[int, dict]:
    """Run a scenario as separate processes. Returns (exit code, summary)."""
    out = out or sys.stdout
    t_wall0 = time.perf_counter()
    world = scn.name
    out_dir.mkdir(parents=True, exist_ok=True)
    mcap_path = out_dir / "run.mcap"
    result_path = out_dir / ".clock-result.json"  # the clock's result (its own file, not its output)
    result_path.unlink(missing_ok=True)
    clock_result: dict = {}

    def on_line(name: str, line: str) -> bool:  # the clock's machine-readable last line is not for people
        return name == "clock" and line.startswith('{"clock": ')

    def read_clock_result() -> dict:
        try:
            return json.loads(result_path.read_text())
        except (OSError, ValueError):
            return {}

    sup = Supervisor(out, on_line)
    sup.tty = sup.tty and progress
    warm_up_compiled_kernels(scn)
    if listen:
        ep = listen
    else:
        ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    host, port = ep.split("/", 1)[1].rsplit(":", 1)
    failure = ""
    aborted = False  # the clock ended the run because an agent was lost (policy abort)
    interrupted = False
    specs = world_agents(scn, scn_path, ep, ideal=ideal, seed=seed, policy=policy, step_timeout_s=step_timeout_s,
                         record=record, realtime=realtime, mcap_path=mcap_path, result_path=result_path,
                         mavlink=mavlink, view_port=view_port)
    # stopped in reverse: the clock first, the router last (so the recorder gets everything)
    # (every agent between the clock and the recorder at once: vehicles, emitters and observers do not wait on
    # each other to close)
    labels = [_label(s) for s in reversed(specs)]
    last = [n for n in ("recorder", "router") if n in labels]
    order = [n for n in labels if n == "clock"] + [[n for n in labels if n not in ("clock", *last)]] + last
    session = None
    lost: set[str] = set()  # agents that died under --policy drop
    zygote = sup.zygote = start_zygote()  # now, while this process is one thread (zuav.runtime.zygote)
    try:
        for spec in specs:
            sup.start(_label(spec), spec.command(), spec)
            if spec.kind == "router" and not wait_for_tcp(host.strip("[]"), int(port), 15.0):
                raise RunFailed(f"router: not listening on {ep} after 15 s")
        session = open_session([ep])
        status = {}

        def on_status(sample):
            try:
                status["s"] = codec.decode(sample.payload.to_bytes(), m.ClockStatus)
            except codec.DecodeError:
                pass

        sub = session.declare_subscriber(keys.clock_status(world), on_status)
        while True:
            done = sup.exited()
            if "clock" in done:
                if done["clock"] != 0:
                    time.sleep(0.5)  # let a crashed agent's exit and the clock's last words arrive
                    crashed = [f"{n} {describe_exit(c)}" for n, c in sup.exited().items() if n != "clock"]
                    aborted = done["clock"] == EXIT_ABORTED and not crashed  # lost, not crashed: exit 4
                    reason = read_clock_result().get("reason") or f"clock {describe_exit(done['clock'])}"
                    failure = "; ".join([*crashed, reason])
                break
            crashed = [n for n in done if n != "clock"]
            if "view/0" in crashed:  # the live view is for people: the world goes on without it
                if "view/0" not in lost:
                    lost.add("view/0")
                    sup.say(f"[zuav] the live view {describe_exit(done['view/0'])}; the world goes on without it")
                crashed.remove("view/0")
            if policy == "drop":  # a vehicle or emitter that dies is the clock's to drop; the run goes on
                for n in crashed:
                    if n not in lost and n.startswith(("uav/", "emitter/", "attacker/", "jammer/")):
                        lost.add(n)
                        sup.say(f"[zuav] {n} {describe_exit(done[n])}; --policy drop: the run goes on without it")
                crashed = [n for n in crashed if n not in lost]
            if crashed:
                failure = "; ".join(f"{n} {describe_exit(done[n])}" for n in crashed)
                break
            s = status.get("s")
            if s is not None:
                total = f" / {s.duration:.1f}" if s.duration else ""
                sup.status(f"[zuav] sim {s.t:7.1f}{total} s   {s.realtime_factor:6.1f}x real time   "
                           f"agents alive {len(s.alive)}   ")
            time.sleep(0.1)
        sub.undeclare()
    except KeyboardInterrupt:
        interrupted = True
    except RunFailed as e:
        failure = str(e)
    finally:
        sup.clear_status()
        if session is not None:
            session.close()
        codes = sup.stop_all(order)
        if zygote is not None:
            zygote.close()
        clock_result = read_clock_result()
        result_path.unlink(missing_ok=True)
    summary: dict = {"scenario": scn.name, "source": scn_path, "runtime": "distributed", "seed": seed if seed is not None else scn.seed,
                     "ideal_sensors": ideal or scn.sensors.ideal, "vehicles": []}
    if record and mcap_path.exists():
        if not readable(mcap_path):  # the recorder died: make its file a standard one, then read it
            damaged = mcap_path.with_name(mcap_path.name + ".damaged")
            mcap_path.replace(damaged)
            rep = repair(damaged, mcap_path)
            summary["recording_recovered"] = {"messages": rep.messages, "damaged_copy": str(damaged)}
            sup.say(f"[zuav] the recording was unfinished; recovered {rep.messages} messages into {mcap_path}")
        try:
            summary["vehicles"] = summaries_from_recording(mcap_path)
            if scn.observers:
                summary["observers"] = observer_summaries(mcap_path)
            if any(a.kind == "mavlink" for a in scn.attackers):
                summary["attackers"] = attacker_reports(mcap_path)
        except Exception as e:
            sup.say(f"[zuav] the recording {mcap_path} has no readable summary ({type(e).__name__}: {e})")
    sim = clock_result.get("sim_time_s", 0.0)
    step_wall = clock_result.get("step_wall_s", 0.0)
    summary.update({
        "sim_time_s": sim, "wall_time_s": round(time.perf_counter() - t_wall0, 3),
        "realtime_factor": round(sim / step_wall, 2) if step_wall else 0.0,
        "processes": {n: c for n, c in codes.items()},
        # how the agents were started: forked from the warm zygote, or each from its command
        "agents_started": "forked" if zygote is not None else "from commands",
    })
    if lost or clock_result.get("dropped"):
        summary["dropped"] = {a: clock_result.get("dropped_at", {}).get(a) for a in
                              sorted(lost | set(clock_result.get("dropped", [])))}
    if failure:
        summary["failure"] = failure
    if interrupted:
        summary["failure"] = "interrupted"
    (out_dir / "summary.json").write_text(summary_text(summary))
    if summary["vehicles"]:
        sup.say(format_table(summary["vehicles"]))
    if interrupted:
        sup.say(f"[zuav] interrupted; recording kept at {mcap_path}")
        return EXIT_INTERRUPTED, summary
    if failure:
        sup.say(f"[zuav] run failed: {failure}")
        return (EXIT_ABORTED if aborted else EXIT_FAILED), summary
    bad = [n for n, c in codes.items() if c not in (0, None) and n not in lost]
    # an agent that did its work but could not close within its grace once told to stop (exit 5): what it
    # produced is on the bus and in the recording (the recorder and the router stop after it), so the run
    # keeps its result; a recorder or router that hangs is a failure (the recording may be short)
    slow = [n for n in bad if codes[n] == EXIT_SHUTDOWN_HUNG and n not in ("recorder", "router", "clock")]
    if slow:
        bad = [n for n in bad if n not in slow]
        summary["slow_to_stop"] = {n: codes[n] for n in slow}
        (out_dir / "summary.json").write_text(summary_text(summary))
        for n in slow:
            sup.say(f"[zuav] warning: {n} did not close within {SHUTDOWN_GRACE_S:.0f} s once its run was over "
                    "(exit 5; its stack dump is above); what it published is recorded")
    if bad:
        summary["failure"] = "; ".join(f"{n} {describe_exit(codes[n])}" for n in bad)
        (out_dir / "summary.json").write_text(summary_text(summary))
        sup.say(f"[zuav] run failed: {summary['failure']}")
        return EXIT_FAILED, summary
    for agent, t in summary.get("dropped", {}).items():
        sup.say(f"[zuav] {agent} was dropped at t = {t} s")
    sup.say(f"[zuav] sim {sim:.1f} s, stepping {step_wall:.2f} s ({summary['realtime_factor']:.1f}x real time), "
            f"{summary['wall_time_s']:.1f} s in all")
    complete = all(v["mission_complete"] for v in summary["vehicles"] if v["waypoints"])
    # every vehicle of the scenario that was not dropped reported (one admitted late may come on top)
    dropped = {a for a in summary.get("dropped", {}) if a.startswith("uav/")}
    reported = {v["id"] for v in summary["vehicles"]}
    missing = [v.id for v in scn.vehicles if f"uav/{v.id}" not in dropped and v.id not in reported]
    return (EXIT_OK if complete and not missing else EXIT_INCOMPLETE), summary
