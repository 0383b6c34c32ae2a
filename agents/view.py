"""The live view as an agent process: ``zuav view`` / ``python -m zuav.agents.view`` (zuav.live). It only
listens (and forwards what a Foxglove client may send): no lockstep queryable, so it never holds a step up."""

from __future__ import annotations


def run(args) -> int:
    from zuav.runtime.agentproc import serve

    def make(session, world, scn):
        from zuav.live import LiveView

        text = None
        if getattr(args, "scenario", None):
            try:
                with open(args.scenario, encoding="utf-8") as f:
                    text = f.read()
            except OSError:
                text = None
        view = LiveView(session, world, host=args.host, port=args.port, scenario_text=text,
                        control=not args.no_control)
        if view.note:
            print(f"live view: {view.note}", flush=True)
        print(f"live view of world {world} on {view.url} (Foxglove: Open connection > Foxglove WebSocket)",
              flush=True)
        return view

    return serve(args, make)


if __name__ == "__main__":
    import sys

    from zuav.runtime.agentproc import agent_main

    sys.exit(agent_main("view"))
