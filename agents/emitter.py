"""The emitter agent: one scheduled emitter of a scenario (``[[emitters]]``) on the air.

In every step it publishes what it emits during that step on ``air/<medium>/<id>``; vehicles feel it
in the next step (zuav.runtime.world). The strategy is zuav.attacks.emitters.ScheduledEmitter, the
same object the batch runtime steps in-process.
"""

from __future__ import annotations

from zuav.bus import keys
from zuav.bus.agent import BusAgent
from zuav.bus.messages import StepRequest
from zuav.runtime.world import message_from_emission, scenario_emitters
from zuav.scenario import Scenario, ScenarioError


class EmitterAgent(BusAgent):
    def __init__(self, session, world: str, emitter_id: str, scenario: Scenario, **kw) -> None:
        mine = [e for e in scenario_emitters(scenario) if e.name == emitter_id]
        if not mine:
            ids = ", ".join(e.id for e in scenario.emitters) or "none"
            raise ScenarioError(f"{scenario.source or scenario.name}: emitters: no emitter with id {emitter_id!r} "
                                f"(ids: {ids})")
        super().__init__(session, world, "emitter", emitter_id, **kw)
        self.step_dt = 1.0 / scenario.timing.autopilot_hz
        self.emitter = mine[0]
        self.key = keys.air(world, self.emitter.template.medium, emitter_id)
        self.start()

    def on_step(self, req: StepRequest) -> None:
        if req.phase != "step":
            return
        self.publish(self.key, message_from_emission(self.emitter.emission(req.t), req.t), req.t)


def run(args) -> int:
    """``zuav emitter`` / ``python -m zuav.agents.emitter``."""
    from zuav.runtime.agentproc import serve

    def make(session, world, scn):
        if scn is None:
            raise ScenarioError("zuav emitter needs --scenario: the emitter is one of its [[emitters]]")
        agent = EmitterAgent(session, world, args.id, scn)
        print(f"{agent.name} joined world {world}", flush=True)
        return agent

    return serve(args, make)


if __name__ == "__main__":
    import sys

    from zuav.runtime.agentproc import agent_main

    sys.exit(agent_main("emitter"))
