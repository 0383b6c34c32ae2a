"""The clock agent: steps a world in lockstep, or ticks it in real time (``zuav clock`` /
``python -m zuav.agents.clock``). Its result goes to ``--result FILE.json`` (what ``zuav run`` reads)
and, for people, to its last output line."""

from __future__ import annotations

import json
import sys
import threading
import time
from pathlib import Path

from zuav.runtime.agentproc import (EXIT_ABORTED, EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, agent_main, load,
                                    session_of, stop_event, world_of)
from zuav.runtime.clock import Clock, ClockError, ClockStartError, result_line
from zuav.scenario import ScenarioError


def scenario_agents(scn) -> list[str]:
    """The agents a scenario consists of (besides the recorder): its vehicles, emitters and attackers."""
    return ([f"uav/{v.id}" for v in scn.vehicles] + [f"emitter/{e.id}" for e in scn.emitters]
            + [f"{'jammer' if a.kind == 'jammer' else 'attacker'}/{a.id}" for a in scn.attackers]
            + [f"rid-observer/{o.id}" for o in scn.observers]
            + (["ground-link/0"] if scn.mavlink.enabled else []))


def _write_result(path: str | None, result: dict) -> None:
    if path:
        tmp = Path(path).with_suffix(".tmp")
        tmp.write_text(json.dumps(result) + "\n")
        tmp.replace(path)


def run(args) -> int:
    scn = load(args.scenario, args) if args.scenario else None
    world = world_of(args, scn)
    expected = scenario_agents(scn) if scn else []
    expected += args.expect or []
    dt = args.dt or (1.0 / scn.timing.autopilot_hz if scn else 0.04)
    duration = args.duration if args.duration is not None else (scn.duration_s if scn else None)
    stop = stop_event()
    session = session_of(args)
    clock = Clock(session, world, dt, expected, policy=args.policy, step_timeout_s=args.step_timeout,
                  start_timeout_s=args.start_timeout)
    try:
        if args.realtime:
            try:
                clock.wait_for_agents()
            except ClockStartError as e:
                print(f"zuav clock: {e}", file=sys.stderr, flush=True)
                _write_result(args.result, {"clock": "not started", "reason": str(e)})
                return EXIT_FAILED
            w0 = time.perf_counter()
            clock.run_realtime(None if args.forever else duration, args.speed, stop)
            ticks = clock.k + 1 - clock.k0
            _write_result(args.result, {"clock": "stopped", "realtime": True, "steps": ticks,
                                        "sim_time_s": round((clock.k + 1) * dt, 6),
                                        "step_wall_s": round(time.perf_counter() - w0, 6)})
            return EXIT_OK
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
            if isinstance(worker_error[0], ClockStartError):
                print(f"zuav clock: {worker_error[0]}", file=sys.stderr, flush=True)
                _write_result(args.result, {"clock": "not started", "reason": str(worker_error[0])})
                return EXIT_FAILED
            if isinstance(worker_error[0], ClockError):
                print(f"zuav clock: {worker_error[0]}", file=sys.stderr, flush=True)
                _write_result(args.result, {"clock": "aborted", "reason": str(worker_error[0])})
                return EXIT_ABORTED
            raise worker_error[0]
        if not result:
            print("zuav clock: stopped before the end of the run", file=sys.stderr, flush=True)
            _write_result(args.result, {"clock": "interrupted"})
            return EXIT_INTERRUPTED
        line = result_line(result[0])
        _write_result(args.result, json.loads(line))
        print(line, flush=True)
        return EXIT_OK
    finally:
        clock.close()
        session.close()


if __name__ == "__main__":
    sys.exit(agent_main("clock"))
