"""The zuav command line."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from zuav import __version__
from zuav.scenario import ScenarioError, demo_scenario_path, load_scenario


def _load(path: str, args: argparse.Namespace):
    scn = load_scenario(path)
    if getattr(args, "ideal", False):
        scn.sensors.ideal = True
    if getattr(args, "seed", None) is not None:
        scn.seed = args.seed
    return scn


def cmd_run(args: argparse.Namespace) -> int:
    scn = _load(args.scenario, args)
    out = Path(args.out) if args.out else Path("runs") / scn.name
    if not args.batch:
        raise ScenarioError("the distributed runtime is not available in this build; run with --batch")
    from zuav.runtime.batch import run_batch

    summary = run_batch(scn, out, progress=None if not args.no_progress else False)
    print(f"summary: {out / 'summary.json'}\ntime series: {out / 'timeseries.npz'}")
    return 0 if all(v["mission_complete"] for v in summary["vehicles"] if v["waypoints"]) else 1


def cmd_demo(args: argparse.Namespace) -> int:
    args.scenario = str(demo_scenario_path())
    args.batch = True
    return cmd_run(args)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="zuav", description="UAV cyber-physical security simulator on Eclipse Zenoh")
    ap.add_argument("--version", action="version", version=f"zuav {__version__}")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def run_options(p: argparse.ArgumentParser) -> None:
        p.add_argument("--out", metavar="DIR", help="output directory (default runs/<scenario name>)")
        p.add_argument("--ideal", action="store_true", help="turn every sensor noise and bias off")
        p.add_argument("--seed", type=int, help="override the scenario's seed")
        p.add_argument("--no-progress", action="store_true", help="no progress line even on a terminal")

    p = sub.add_parser("run", help="run a scenario to its end and write summary.json")
    p.add_argument("scenario", metavar="SCENARIO", help="scenario TOML file")
    p.add_argument("--batch", action="store_true", help="step every vehicle in this process (no bus)")
    run_options(p)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("demo", help="run the packaged four-drone demo scenario")
    run_options(p)
    p.set_defaults(func=cmd_demo)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ScenarioError as e:
        print(f"zuav: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("zuav: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
