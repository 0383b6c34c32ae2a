"""The zuav command line."""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
from pathlib import Path

from zuav import __version__
from zuav.bus.session import DEFAULT_ENDPOINT, BusError
from zuav.scenario import ScenarioError, demo_scenario_path, load_scenario


def _load(path: str, args: argparse.Namespace):
    scn = load_scenario(path)
    if getattr(args, "ideal", False):
        scn.sensors.ideal = True
    if getattr(args, "seed", None) is not None:
        scn.seed = args.seed
    return scn


def _stop_event() -> threading.Event:
    """Set on SIGINT/SIGTERM, or when the orchestrator that started this process is gone; from then on
    the process has SHUTDOWN_GRACE_S to finish."""
    stop = threading.Event()

    def handler(signum, frame):
        if not stop.is_set():
            _exit_deadline()
        stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    parent = os.environ.get("ZUAV_ORCHESTRATOR_PID")
    if parent and parent.isdigit():
        def watch_parent() -> None:
            while not stop.wait(0.5):
                if os.getppid() != int(parent):  # re-parented: the orchestrator died, even by SIGKILL
                    if not stop.is_set():
                        _exit_deadline()
                    stop.set()
                    try:
                        print("zuav: the orchestrator is gone; stopping", file=sys.stderr, flush=True)
                    except OSError:  # its end of our output pipe is gone with it
                        pass

        threading.Thread(target=watch_parent, daemon=True).start()
    return stop


def _session(args):
    from zuav.bus.session import open_session

    return open_session(args.connect, args.config)


def _world(args, scn=None) -> str:
    w = args.world or (scn.name if scn is not None else None)
    if not w:
        raise ScenarioError("--world is required when no --scenario is given")
    return w


# -- run / demo / up ------------------------------------------------------------------------------
def _interruptible() -> None:
    """Ctrl-C and SIGTERM stop an orchestrating command cleanly (its children are in their own sessions,
    so this process must live to stop them). Installed explicitly: a process started in the background
    by a non-interactive shell inherits SIGINT as ignored, and Python then never raises KeyboardInterrupt."""

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGINT, interrupt)
    signal.signal(signal.SIGTERM, interrupt)


def cmd_run(args: argparse.Namespace) -> int:
    scn = _load(args.scenario, args)
    out = Path(args.out) if args.out else Path("runs") / scn.name
    if args.batch:
        from zuav.runtime.batch import run_batch

        summary = run_batch(scn, out, progress=None if not args.no_progress else False)
        print(f"summary: {out / 'summary.json'}\ntime series: {out / 'timeseries.npz'}")
        return 0 if all(v["mission_complete"] for v in summary["vehicles"] if v["waypoints"]) else 1
    from zuav.runtime.distributed import run_distributed

    _interruptible()
    code, _ = run_distributed(scn, args.scenario, out, ideal=args.ideal, seed=args.seed, policy=args.policy,
                              step_timeout_s=args.step_timeout, progress=not args.no_progress)
    print(f"summary: {out / 'summary.json'}\nrecording: {out / 'run.mcap'}")
    return code


def cmd_demo(args: argparse.Namespace) -> int:
    args.scenario = str(demo_scenario_path())
    return cmd_run(args)


def cmd_up(args: argparse.Namespace) -> int:
    scn = _load(args.scenario, args)
    from zuav.runtime.distributed import run_distributed

    out = Path(args.out) if args.out else Path("runs") / f"{scn.name}-live"
    _interruptible()
    print(f"zuav up: world {scn.name!r} in real time on {args.listen}; Ctrl-C stops it", flush=True)
    code, _ = run_distributed(scn, args.scenario, out, ideal=args.ideal, seed=args.seed, realtime=True,
                              listen=args.listen, record=not args.no_record)
    return 0 if code in (0, 1, 130) else code


# -- single agents ---------------------------------------------------------------------------------
def cmd_router(args: argparse.Namespace) -> int:
    from zuav.bus.tools import run_router

    listen = args.listen or (None if args.config else [DEFAULT_ENDPOINT])  # a config file's own endpoints stand
    run_router(listen, args.connect, args.config, _stop_event())
    return 0


def _run_agent(args: argparse.Namespace, make_agent, on_close=None) -> int:
    """Join the bus, start one agent, serve until SIGINT/SIGTERM, then leave cleanly."""
    scn = _load(args.scenario, args) if args.scenario else None
    world = _world(args, scn)
    stop = _stop_event()
    session = _session(args)
    try:
        agent = make_agent(session, world, scn)
    except BaseException:
        session.close()
        raise
    try:
        stop.wait()
    finally:
        agent.close()
        session.close()
        if on_close is not None:
            on_close(agent)
    return 0


SHUTDOWN_GRACE_S = 8.0  # [D] time to close the bus and finalise files once told to stop


def _exit_deadline() -> None:
    """Leave by force if a clean shutdown hangs (a publisher blocked on a router that died with the
    orchestrator, say): a process told to stop is gone within SHUTDOWN_GRACE_S."""
    def force() -> None:
        try:
            print(f"zuav: shutdown took longer than {SHUTDOWN_GRACE_S:.0f} s; exiting", file=sys.stderr, flush=True)
        except OSError:
            pass
        os._exit(EXIT_SHUTDOWN_HUNG)

    t = threading.Timer(SHUTDOWN_GRACE_S, force)
    t.daemon = True
    t.start()


EXIT_SHUTDOWN_HUNG = 4


def cmd_uav(args: argparse.Namespace) -> int:
    from zuav.agents.uav import UavAgent

    def make(session, world, scn):
        agent = UavAgent(session, world, args.id, scn)
        print(f"{agent.name} joined world {world}", flush=True)
        return agent

    return _run_agent(args, make)


def cmd_emitter(args: argparse.Namespace) -> int:
    from zuav.agents.emitter import EmitterAgent

    def make(session, world, scn):
        if scn is None:
            raise ScenarioError("zuav emitter needs --scenario: the emitter is one of its [[emitters]]")
        agent = EmitterAgent(session, world, args.id, scn)
        print(f"{agent.name} joined world {world}", flush=True)
        return agent

    return _run_agent(args, make)


def cmd_record(args: argparse.Namespace) -> int:
    from zuav.agents.recorder import RecorderAgent

    def make(session, world, scn):
        text = Path(args.scenario).read_text() if args.scenario else None
        agent = RecorderAgent(session, world, args.out, scenario_text=text)
        print(f"recording world {world} to {args.out}", flush=True)
        return agent

    def done(agent):
        w = agent.writer
        print(f"recorded {w.count} messages on {len(w.by_key)} keys to {args.out}"
              + (f"; dropped {agent.rejections.total} malformed" if agent.rejections.total else ""), flush=True)

    return _run_agent(args, make, done)


def scenario_agents(scn) -> list[str]:
    """The agents a scenario consists of (besides the recorder): its vehicles and its emitters."""
    return [f"uav/{v.id}" for v in scn.vehicles] + [f"emitter/{e.id}" for e in scn.emitters]


def cmd_clock(args: argparse.Namespace) -> int:
    from zuav.runtime.clock import Clock, ClockError, result_line

    scn = _load(args.scenario, args) if args.scenario else None
    world = _world(args, scn)
    expected = scenario_agents(scn) if scn else []
    expected += args.expect or []
    dt = args.dt or (1.0 / scn.timing.autopilot_hz if scn else 0.04)
    duration = args.duration if args.duration is not None else (scn.duration_s if scn else None)
    stop = _stop_event()
    session = _session(args)
    clock = Clock(session, world, dt, expected, policy=args.policy, step_timeout_s=args.step_timeout,
                  start_timeout_s=args.start_timeout)
    try:
        if args.realtime:
            clock.wait_for_agents()
            clock.run_realtime(None if args.forever else duration, args.speed, stop)
            return 0
        if duration is None:
            raise ScenarioError("lockstep needs --duration or a --scenario")
        worker_error: list[BaseException] = []
        result = []

        def work():
            try:
                result.append(clock.run_lockstep(duration))
            except BaseException as e:  # reported by the main thread
                worker_error.append(e)
            finally:
                stop.set()

        threading.Thread(target=work, daemon=True).start()
        stop.wait()
        if worker_error:
            if isinstance(worker_error[0], ClockError):
                print(f"zuav clock: {worker_error[0]}", file=sys.stderr, flush=True)
                return 4
            raise worker_error[0]
        if not result:
            print("zuav clock: stopped before the end of the run", file=sys.stderr, flush=True)
            return 130
        print(result_line(result[0]), flush=True)
        return 0
    finally:
        clock.close()
        session.close()


def cmd_recover(args: argparse.Namespace) -> int:
    from zuav.recording.repair import RepairError, readable, repair

    src = Path(args.input)
    if not src.is_file():
        print(f"zuav recover: {src}: no such file", file=sys.stderr)
        return 2
    in_place = args.output is None
    dst = src.with_name(src.name + ".recovering") if in_place else Path(args.output)
    try:
        rep = repair(src, dst)
    except RepairError as e:
        print(f"zuav recover: {e}", file=sys.stderr)
        return 2
    if in_place:  # keep the damaged original next to the repaired file
        src.replace(src.with_name(src.name + ".damaged"))
        dst.replace(src)
        dst = src
    state = "was complete" if rep.complete else "was unfinished"
    print(f"{dst}: {rep.messages} messages on {rep.channels} channels, {rep.schemas} schemas, "
          f"{rep.attachments} attachments ({args.input} {state}"
          + (f"; {rep.skipped_chunks} damaged chunks skipped" if rep.skipped_chunks else "") + ")"
          + ("" if readable(dst) else "; WARNING: the result is still not readable"), flush=True)
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    from zuav.recording.replay import ReplayError, replay

    stop = _stop_event()
    session = _session(args)
    try:
        n = replay(session, args.file, args.speed, args.world, stop)
    except ReplayError as e:
        print(f"zuav: error: {e}", file=sys.stderr)
        return 2
    finally:
        session.close()
    print(f"replayed {n} messages from {args.file}", flush=True)
    return 0


def cmd_echo(args: argparse.Namespace) -> int:
    from zuav.bus.tools import echo

    stop = _stop_event()
    session = _session(args)
    try:
        echo(session, args.keyexpr, args.count, stop)
    finally:
        session.close()
    return 0


def cmd_status(args: argparse.Namespace) -> int:
    from zuav.bus.tools import status_lines

    session = _session(args)
    try:
        lines = status_lines(session, args.world, args.timeout)
    finally:
        session.close()
    if not lines:
        print(f"no live agents in world {args.world}")
        return 1
    for line in lines:
        print(line)
    return 0


# -- parser ------------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="zuav", description="UAV cyber-physical security simulator on Eclipse Zenoh")
    ap.add_argument("--version", action="version", version=f"zuav {__version__}")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def bus(p):
        p.add_argument("--connect", action="append", metavar="ENDPOINT",
                       help=f"Zenoh router to join (repeatable; default {DEFAULT_ENDPOINT})")
        p.add_argument("--config", metavar="ZENOH_CONFIG_FILE", help="Zenoh config file (JSON5)")

    def scenario_opts(p, required=False):
        p.add_argument("--scenario", metavar="FILE", required=required, help="scenario TOML file")
        p.add_argument("--world", metavar="W", help="world name (default: the scenario's name)")
        p.add_argument("--ideal", action="store_true", help="turn every sensor noise and bias off")
        p.add_argument("--seed", type=int, help="override the scenario's seed")

    def run_opts(p):
        p.add_argument("--out", metavar="DIR", help="output directory (default runs/<scenario name>)")
        p.add_argument("--ideal", action="store_true", help="turn every sensor noise and bias off")
        p.add_argument("--seed", type=int, help="override the scenario's seed")
        p.add_argument("--no-progress", action="store_true", help="no progress line even on a terminal")
        p.add_argument("--batch", action="store_true", help="step every vehicle in this process (no bus)")
        p.add_argument("--policy", choices=("abort", "drop"), default="abort",
                       help="when an agent dies or stops answering: end the run, or drop it and go on")
        p.add_argument("--step-timeout", type=float, default=10.0, metavar="S", help="seconds an agent may take per step")

    p = sub.add_parser("run", help="run a scenario to its end (distributed by default, or --batch)")
    p.add_argument("scenario", metavar="SCENARIO", help="scenario TOML file")
    run_opts(p)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("demo", help="run the packaged four-drone demo scenario")
    run_opts(p)
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("up", help="run a world in real time until Ctrl-C, for people and tools to join")
    p.add_argument("scenario", metavar="SCENARIO")
    p.add_argument("--listen", default=DEFAULT_ENDPOINT, metavar="ENDPOINT", help="where the router listens")
    p.add_argument("--out", metavar="DIR")
    p.add_argument("--no-record", action="store_true")
    p.add_argument("--ideal", action="store_true")
    p.add_argument("--seed", type=int)
    p.set_defaults(func=cmd_up)

    p = sub.add_parser("router", help="an embedded Zenoh router")
    p.add_argument("--listen", action="append", metavar="ENDPOINT", help=f"(repeatable; default {DEFAULT_ENDPOINT})")
    bus(p)
    p.set_defaults(func=cmd_router)

    p = sub.add_parser("uav", help="one UAV process")
    p.add_argument("--id", type=int, required=True)
    scenario_opts(p)
    bus(p)
    p.set_defaults(func=cmd_uav)

    p = sub.add_parser("emitter", help="one emitter of a scenario (jammer, spoofer, sound source, laser)")
    p.add_argument("--id", required=True, help="the emitter's id in the scenario's [[emitters]]")
    scenario_opts(p)
    bus(p)
    p.set_defaults(func=cmd_emitter)

    p = sub.add_parser("record", help="record every key of a world to MCAP")
    p.add_argument("--out", required=True, metavar="FILE.mcap")
    scenario_opts(p)
    bus(p)
    p.set_defaults(func=cmd_record)

    p = sub.add_parser("clock", help="the lockstep (or real-time) clock of a world")
    scenario_opts(p)
    p.add_argument("--expect", action="append", metavar="KIND/ID", help="another agent to wait for (repeatable)")
    p.add_argument("--policy", choices=("abort", "drop"), default="abort")
    p.add_argument("--step-timeout", type=float, default=10.0, metavar="S")
    p.add_argument("--start-timeout", type=float, default=60.0, metavar="S", help="how long to wait for the agents")
    p.add_argument("--dt", type=float, metavar="S", help="step length (default 1/autopilot_hz)")
    p.add_argument("--duration", type=float, metavar="S")
    p.add_argument("--realtime", action="store_true", help="publish ticks at wall-clock rate")
    p.add_argument("--forever", action="store_true", help="with --realtime: run until stopped")
    p.add_argument("--speed", type=float, default=1.0, help="with --realtime: sim seconds per wall second")
    bus(p)
    p.set_defaults(func=cmd_clock)

    p = sub.add_parser("recover", help="turn an unfinished recording (a killed recorder's) into a standard MCAP file")
    p.add_argument("input", metavar="IN.mcap")
    p.add_argument("output", metavar="OUT.mcap", nargs="?", help="default: repair IN in place (IN.damaged kept)")
    p.set_defaults(func=cmd_recover)

    p = sub.add_parser("replay", help="publish a recording back onto the bus")
    p.add_argument("file", metavar="FILE.mcap")
    p.add_argument("--speed", type=float, default=1.0)
    p.add_argument("--world", metavar="W", help="replay into another world")
    bus(p)
    p.set_defaults(func=cmd_replay)

    p = sub.add_parser("echo", help="print decoded messages on a key expression, one per line")
    p.add_argument("keyexpr", metavar="KEYEXPR")
    p.add_argument("--count", type=int, help="stop after this many")
    bus(p)
    p.set_defaults(func=cmd_echo)

    p = sub.add_parser("status", help="list the live agents of a world")
    p.add_argument("--world", required=True)
    p.add_argument("--timeout", type=float, default=2.0)
    bus(p)
    p.set_defaults(func=cmd_status)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ScenarioError, BusError) as e:
        print(f"zuav: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("zuav: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into `head` and the like
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


if __name__ == "__main__":
    sys.exit(main())
