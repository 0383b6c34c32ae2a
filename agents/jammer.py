"""``zuav jammer``: an attacker agent whose scenario entry must be of kind ``jammer``."""

from __future__ import annotations


def run(args) -> int:
    from zuav.agents.attacker import run as run_attacker

    return run_attacker(args, role="jammer")


if __name__ == "__main__":
    import sys

    from zuav.runtime.agentproc import agent_main

    sys.exit(agent_main("jammer"))
