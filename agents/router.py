"""The router agent: an embedded Zenoh router (``zuav router`` / ``python -m zuav.agents.router``)."""

from __future__ import annotations

import sys

from zuav.bus.session import DEFAULT_ENDPOINT
from zuav.bus.tools import run_router
from zuav.runtime.agentproc import EXIT_OK, agent_main, stop_event


def run(args) -> int:
    listen = args.listen or (None if args.config else [DEFAULT_ENDPOINT])  # a config file's own endpoints stand
    run_router(listen, args.connect, args.config, stop_event())
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(agent_main("router"))
