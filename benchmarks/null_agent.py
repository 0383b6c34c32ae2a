"""A lockstep agent that does nothing, plus a plain queryable, for the clock-overhead benchmark."""

import sys
import threading

import zenoh

from zuav.bus.agent import BusAgent, run_until_signalled
from zuav.bus.session import open_session


class NullAgent(BusAgent):
    def on_step(self, req) -> None:
        pass


def main(ep: str, world: str) -> None:
    session = open_session([ep])
    raw = session.declare_queryable("bench/raw", lambda q: (q.reply("bench/raw", b"ok"), q.drop()))
    agent = NullAgent(session, world, "null", 0)
    agent.start()
    print("ready", flush=True)
    run_until_signalled(agent)
    agent.close()
    raw.undeclare()
    session.close()


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
