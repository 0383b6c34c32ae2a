"""Agent processes: what every agent kind's entry point shares, and the one place that turns an agent
description into a process.

Each agent kind is a module with a ``run(args) -> int`` (``zuav.agents.uav``, ``.emitter``,
``.recorder``, ``.clock``, ``.router``), started as ``python -m zuav.agents.<kind> ...``. Its options
are declared once, here (``AGENT_KINDS``), so ``zuav <kind> ...`` on the command line and a process
an orchestrator starts from an :class:`AgentSpec` parse the same arguments. The orchestrator
(``zuav run``/``zuav up``) takes any list of ``AgentSpec`` and never goes through the CLI.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
import threading
from dataclasses import dataclass, field

from zuav.bus.session import DEFAULT_ENDPOINT, BusError
from zuav.scenario import ScenarioError, load_scenario

# -- exit codes, named once for every zuav process ----------------------------------------------------
EXIT_OK = 0
EXIT_INCOMPLETE = 1  # `zuav run`: the run finished but not every vehicle completed its mission
EXIT_USAGE = 2  # bad input: scenario, file, arguments, a bus that cannot be joined
EXIT_FAILED = 3  # `zuav run`: an agent crashed or the run could not start
EXIT_ABORTED = 4  # the clock ended a run because an agent was lost (policy abort)
EXIT_SHUTDOWN_HUNG = 5  # told to stop, but could not close cleanly within SHUTDOWN_GRACE_S
EXIT_INTERRUPTED = 130  # SIGINT / SIGTERM
EXIT_BROKEN_PIPE = 141

ORCHESTRATOR_ENV = "ZUAV_ORCHESTRATOR_PID"
SHUTDOWN_GRACE_S = 8.0  # [D] time to close the bus and finalise files once told to stop


# -- the process shell ------------------------------------------------------------------------------
def load(path: str, args: argparse.Namespace):
    """The scenario file, with --ideal, --seed and --mavlink applied."""
    scn = load_scenario(path)
    if getattr(args, "mavlink", False) and not scn.mavlink.enabled:
        from zuav.scenario import enable_mavlink

        enable_mavlink(scn)
    if getattr(args, "ideal", False):
        scn.sensors.ideal = True
    if getattr(args, "seed", None) is not None:
        from zuav.scenario import check_seed

        def fail(field, msg):
            raise ScenarioError(f"--seed: {msg}")

        check_seed(args.seed, fail)
        scn.seed = args.seed
    return scn


def world_of(args: argparse.Namespace, scn=None) -> str:
    w = getattr(args, "world", None) or (scn.name if scn is not None else None)
    if not w:
        raise ScenarioError("--world is required when no --scenario is given")
    return w


def session_of(args: argparse.Namespace):
    from zuav.bus.session import open_session

    return open_session(args.connect, args.config)


def _exit_deadline() -> None:
    """Leave by force if a clean shutdown hangs (a publisher blocked on a router that died with the
    orchestrator, say): a process told to stop is gone within SHUTDOWN_GRACE_S."""

    def force() -> None:
        try:
            print(f"zuav: shutdown took longer than {SHUTDOWN_GRACE_S:.0f} s; exiting. Where each thread was:",
                  file=sys.stderr, flush=True)
            import faulthandler

            faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
        except (OSError, ValueError):  # no stderr left (its reader is gone)
            pass
        os._exit(EXIT_SHUTDOWN_HUNG)

    t = threading.Timer(SHUTDOWN_GRACE_S, force)
    t.daemon = True
    t.start()


def stop_event() -> threading.Event:
    """Set on SIGINT/SIGTERM, or when the orchestrator that started this process is gone; from then on
    the process has SHUTDOWN_GRACE_S to finish."""
    stop = threading.Event()

    def request_stop() -> None:
        if not stop.is_set():
            _exit_deadline()
        stop.set()

    signal.signal(signal.SIGINT, lambda signum, frame: request_stop())
    signal.signal(signal.SIGTERM, lambda signum, frame: request_stop())
    parent = os.environ.get(ORCHESTRATOR_ENV)
    if parent and parent.isdigit():
        def watch_parent() -> None:
            while not stop.wait(0.5):
                if os.getppid() != int(parent):  # re-parented: the orchestrator died, even by SIGKILL
                    request_stop()
                    try:
                        print("zuav: the orchestrator is gone; stopping", file=sys.stderr, flush=True)
                    except OSError:  # its end of our output pipe is gone with it
                        pass

        threading.Thread(target=watch_parent, daemon=True).start()
    return stop


def serve(args: argparse.Namespace, make_agent, on_close=None) -> int:
    """Join the bus, start one agent, serve until told to stop, then leave cleanly: the process ends here
    (os._exit) once the agent and its session are closed."""
    scn = load(args.scenario, args) if getattr(args, "scenario", None) else None
    world = world_of(args, scn)
    stop = stop_event()
    session = session_of(args)
    try:
        agent = make_agent(session, world, scn)
    except BaseException:
        session.close()
        raise
    leaving = False
    try:
        # an agent started by hand leaves when its lockstep world ends; one an orchestrator started is
        # stopped by it, in its order (clock, vehicles, recorder, router)
        ended = None if os.environ.get(ORCHESTRATOR_ENV) else getattr(agent, "world_ended", None)
        while not stop.wait(0.2):
            if ended is not None and ended.is_set():  # its world's lockstep run is over
                # a stop request racing with this exit must not turn a clean one into death by signal
                signal.signal(signal.SIGINT, signal.SIG_IGN)
                signal.signal(signal.SIGTERM, signal.SIG_IGN)
                print(f"{agent.name}: the world's run has ended; leaving", flush=True)
                leaving = True
                break
    finally:
        final = getattr(agent, "final", None)
        if final is not None and not leaving:
            try:
                final()
            except Exception as e:  # noqa: BLE001 - leaving must not fail on it
                print(f"zuav {agent.name}: could not publish its final summary: {type(e).__name__}: {e}",
                      file=sys.stderr, flush=True)
        try:
            agent.close()
        except Exception as e:  # noqa: BLE001 - the session must close all the same
            print(f"zuav {agent.name}: closing failed: {type(e).__name__}: {e}", file=sys.stderr, flush=True)
        finally:
            # an open session keeps Zenoh's callback threads, which the interpreter would wait for at exit
            session.close()
        if on_close is not None:
            on_close(agent)
    # Everything this process owns is closed (files finalised, the session gone): leave now. Python's
    # finalisation would only tear down numba and Zenoh's runtime (a tenth of a second or two per process,
    # [measured] on the 2-core machine, and one more place to hang until the grace ends it), and it would
    # restore SIGTERM's default action for an agent that left on its own.
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except OSError:
            pass
    os._exit(EXIT_OK)


# -- options, declared once per agent kind ----------------------------------------------------------
def bus_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--connect", action="append", metavar="ENDPOINT",
                   help=f"Zenoh router to join (repeatable; default {DEFAULT_ENDPOINT})")
    p.add_argument("--config", metavar="ZENOH_CONFIG_FILE", help="Zenoh config file (JSON5)")


def scenario_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", metavar="FILE", help="scenario TOML file")
    p.add_argument("--world", metavar="W", help="world name (default: the scenario's name)")
    p.add_argument("--ideal", action="store_true", help="turn every sensor noise and bias off")
    p.add_argument("--seed", type=int, help="override the scenario's seed")
    p.add_argument("--mavlink", action="store_true", help="expose every vehicle over MAVLink ([mavlink] enabled)")


def _uav_options(p):
    p.add_argument("--id", type=int, required=True)
    scenario_options(p)
    bus_options(p)


def _emitter_options(p):
    p.add_argument("--id", required=True, help="the emitter's id in the scenario's [[emitters]]")
    scenario_options(p)
    bus_options(p)


def _attacker_options(p):
    p.add_argument("--id", required=True, help="the attacker's id in the scenario's [[attackers]]")
    p.add_argument("--kind", choices=("jammer", "gnss-spoof", "acoustic", "optical-pattern", "laser", "rid-spoof", "mavlink",
                                         "net-inject", "mag-spoof", "lidar-spoof", "range-spoof"),
                   help="the kind the scenario's entry must have (a check)")
    scenario_options(p)
    bus_options(p)


def _observer_options(p):
    p.add_argument("--id", required=True, help="the observer's id in the scenario's [[observers]]")
    scenario_options(p)
    bus_options(p)


def _ground_link_options(p):
    scenario_options(p)
    bus_options(p)


def _recorder_options(p):
    p.add_argument("--out", required=True, metavar="FILE.mcap")
    scenario_options(p)
    bus_options(p)


def _clock_options(p):
    scenario_options(p)
    p.add_argument("--expect", action="append", metavar="KIND/ID", help="another agent to wait for (repeatable)")
    p.add_argument("--policy", choices=("abort", "drop"), default="abort")
    p.add_argument("--step-timeout", type=float, default=10.0, metavar="S")
    p.add_argument("--start-timeout", type=float, default=60.0, metavar="S", help="how long to wait for the agents")
    p.add_argument("--dt", type=float, metavar="S", help="step length (default 1/autopilot_hz)")
    p.add_argument("--duration", type=float, metavar="S")
    p.add_argument("--realtime", action="store_true", help="publish ticks at wall-clock rate")
    p.add_argument("--forever", action="store_true", help="with --realtime: run until stopped")
    p.add_argument("--speed", type=float, default=1.0, help="with --realtime: sim seconds per wall second")
    p.add_argument("--result", metavar="FILE.json", help="write the run's result (steps, times, dropped agents) here")
    bus_options(p)


def _view_options(p):
    scenario_options(p)
    p.add_argument("--host", default="127.0.0.1", help="where the Foxglove WebSocket server listens")
    p.add_argument("--port", type=int, default=8765, help="its port (0: any free one)")
    p.add_argument("--no-control", action="store_true",
                   help="clients may only watch (no commands or attack switches through the view)")
    bus_options(p)


def _router_options(p):
    p.add_argument("--listen", action="append", metavar="ENDPOINT", help=f"(repeatable; default {DEFAULT_ENDPOINT})")
    bus_options(p)


@dataclass(frozen=True)
class AgentKind:
    help: str
    add_arguments: object
    module: str


AGENT_KINDS: dict[str, AgentKind] = {
    "router": AgentKind("an embedded Zenoh router", _router_options, "zuav.agents.router"),
    "uav": AgentKind("one UAV process", _uav_options, "zuav.agents.uav"),
    "emitter": AgentKind("one emitter of a scenario (jammer, spoofer, sound source, laser)", _emitter_options,
                         "zuav.agents.emitter"),
    "attacker": AgentKind("one attacker of a scenario's [[attackers]]: an emitter plus a strategy", _attacker_options,
                          "zuav.agents.attacker"),
    "jammer": AgentKind("one jammer of a scenario's [[attackers]] (an attacker of kind jammer)", _attacker_options,
                        "zuav.agents.jammer"),
    "rid-observer": AgentKind("one Remote ID observer of a scenario's [[observers]]: receivers that decode and track",
                              _observer_options, "zuav.agents.rid_observer"),
    "ground-link": AgentKind("the ground end of every vehicle's MAVLink radio link, on PX4 SITL's UDP/TCP ports",
                             _ground_link_options, "zuav.agents.ground_link"),
    "record": AgentKind("record every key of a world to MCAP", _recorder_options, "zuav.agents.recorder"),
    "view": AgentKind("a live view of a world for Foxglove (its WebSocket protocol)", _view_options, "zuav.agents.view"),
    "clock": AgentKind("the lockstep (or real-time) clock of a world", _clock_options, "zuav.agents.clock"),
}


def run_kind(kind: str, args: argparse.Namespace) -> int:
    """Import the agent kind's module only now (the CLI stays quick for `zuav status`) and run it."""
    return importlib.import_module(AGENT_KINDS[kind].module).run(args)


def parser_for(kind: str, prog: str | None = None) -> argparse.ArgumentParser:
    k = AGENT_KINDS[kind]
    p = argparse.ArgumentParser(prog=prog or f"zuav {kind}", description=k.help)
    k.add_arguments(p)
    return p


def guarded(fn, *args) -> int:
    """Run a command with the errors a user can act on turned into messages and exit codes."""
    try:
        return fn(*args)
    except (ScenarioError, BusError) as e:
        print(f"zuav: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("zuav: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # output piped into `head` and the like
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_BROKEN_PIPE


def agent_main(kind: str, argv: list[str] | None = None) -> int:
    """``python -m zuav.agents.<kind>``: the agent's own entry point."""
    args = parser_for(kind).parse_args(argv)
    return guarded(run_kind, kind, args)


# -- the one place an agent description becomes a process command -----------------------------------
@dataclass(frozen=True)
class AgentSpec:
    """One agent of a world: its kind and id, the world, the routers it joins and its options
    (``{"scenario": "s.toml", "ideal": True, "expect": ["recorder/0"]}``: flags, values, lists)."""

    kind: str
    ident: str
    world: str
    endpoints: tuple[str, ...] = ()
    options: dict = field(default_factory=dict)

    @property
    def name(self) -> str:
        return "recorder/0" if self.kind == "record" else f"{self.kind}/{self.ident}"

    def argv(self) -> list[str]:
        if self.kind not in AGENT_KINDS:
            raise ValueError(f"unknown agent kind {self.kind!r}; expected one of {', '.join(AGENT_KINDS)}")
        out: list[str] = []
        if self.kind in ("uav", "emitter", "attacker", "jammer", "rid-observer"):
            out += ["--id", str(self.ident)]
        if self.kind != "router":
            out += ["--world", self.world]
        for key, value in self.options.items():
            flag = "--" + key.replace("_", "-")
            if value is True:
                out.append(flag)
            elif value is False or value is None:
                continue
            elif isinstance(value, (list, tuple)):
                for v in value:
                    out += [flag, str(v)]
            else:
                out += [flag, str(value)]
        for ep in self.endpoints:
            out += ["--listen" if self.kind == "router" else "--connect", ep]
        try:  # refuse a description its entry point would not take
            parser_for(self.kind).parse_args(out)
        except SystemExit:
            raise ValueError(f"{self.name}: its entry point refuses the arguments {out}") from None
        return out

    def command(self) -> list[str]:
        # -P: the working directory is not put on sys.path, so a zuav/ folder where the user stands (the
        # repository root, with a regular install) cannot take over the installed package's imports
        return [sys.executable, "-P", "-m", AGENT_KINDS[self.kind].module, *self.argv()]
