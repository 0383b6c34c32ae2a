"""The recorder agent: everything on ``zuav/<w>/**`` into an MCAP file (zuav.recording.writer).

It takes part in lockstep so the clock does not move on (or end the run) before it holds every message
of the previous step. SIGINT/SIGTERM finalise the file.
"""

from __future__ import annotations

from zuav.bus import keys
from zuav.bus.agent import BusAgent
from zuav.bus.messages import StepRequest
from zuav.recording.writer import McapBusWriter

# wall-clock driven keys, not part of a deterministic recording
SKIP_SECTIONS = {("clock", "status"), ("clock", "tick")}


class RecorderAgent(BusAgent):
    def __init__(self, session, world: str, out: str, ident: str = "0", scenario_text: str | None = None,
                 **kw) -> None:
        super().__init__(session, world, "recorder", ident, **kw)
        self.writer = McapBusWriter(out, scenario_text=scenario_text)
        self.flushed = False
        self.subscribe(keys.everything(world), self._on_sample)
        self.start()

    def _on_sample(self, rx) -> None:
        info = keys.parse(rx.key)
        if info is not None and info.rest and (info.section, info.rest[0]) in SKIP_SECTIONS:
            return
        self.writer.add(rx.key, rx.encoding, rx.payload, rx.stamp, rx.msg)

    def on_step(self, req: StepRequest) -> None:
        if req.phase == "flush":
            self.flushed = True

    def close(self) -> None:
        super().close()
        self.writer.close()


def run(args) -> int:
    """``zuav record`` / ``python -m zuav.agents.recorder``."""
    from pathlib import Path

    from zuav.runtime.agentproc import serve

    def make(session, world, scn):
        text = Path(args.scenario).read_text() if args.scenario else None
        agent = RecorderAgent(session, world, args.out, scenario_text=text)
        print(f"recording world {world} to {args.out}", flush=True)
        return agent

    def done(agent):
        w = agent.writer
        print(f"recorded {w.count} messages on {len(w.by_key)} keys to {args.out}"
              + (f"; dropped {agent.rejections.total} malformed" if agent.rejections.total else ""), flush=True)

    return serve(args, make, done)


if __name__ == "__main__":
    import sys

    from zuav.runtime.agentproc import agent_main

    sys.exit(agent_main("record"))
