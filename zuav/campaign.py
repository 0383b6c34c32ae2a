"""Campaigns (DESIGN.md §9): a base scenario plus what varies, run as many batch variants on Dask, with one
result row per vehicle per variant in Parquet.

A campaign file (TOML)::

    name = "covert-roc"
    scenario = "../scenarios/gnss-spoof-covert.toml"   # relative to the campaign file
    seeds = { start = 0, count = 20 }                  # or a list: seeds = [1, 2, 3]
    design = "grid"                                    # grid | random | lhs
    samples = 16                                       # random, lhs: how many points
    paired = true                                      # every seed also flown without attackers
    [[vary]]
    path = "attackers[0].accel_m_s2"                   # any scenario field by its path
    values = [0.05, 0.1, 0.2]                          # grid (a list); random/lhs: range = [lo, hi]
    [[vary]]
    path = "detectors.cusum_h"
    values = [5.0, 40.0]

A variant is one point of the design with one seed: the base scenario with the varied fields set,
checked as a scenario file is. With ``paired``, every point is also flown with its seed and no attackers
(its nominal twin: the same values but for the attackers' own, one twin for the points that agree on the
rest), the rows that false-alarm rates come from. Variants that differ only in seeds, vehicles and
attackers fly together in one vectorised vehicle stack (zuav.runtime.stacked), each giving the numbers it
gives alone; stacks run in worker processes of a Dask cluster (a local one by default, ``--scheduler tcp://HOST:PORT`` for a real
one). Each finished variant's rows land in ``parts/<variant>.parquet`` at once, so Ctrl-C or a lost worker
loses nothing and a re-run skips what is done; ``results.parquet`` is made from the parts at the end, in
variant order, so the same campaign gives the same file. A variant that fails is recorded with its error.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import re
import sys
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import msgspec
import numpy as np

from zuav.scenario import Scenario, ScenarioError, copy_scenario, load_scenario, scenario_from_dict

DESIGNS = ("grid", "random", "lhs")
MAX_VARIANTS = 1_000_000  # [D] a campaign file that expands to more is refused (a typo in a count)


class CampaignError(ValueError):
    """A campaign file with a mistake; the message names the field."""


class Vary(msgspec.Struct, forbid_unknown_fields=True):
    path: str
    values: list = []  # grid: the values to take
    range: list[float] = []  # random, lhs: [low, high]
    log: bool = False  # random, lhs: sample log-uniformly


class Seeds(msgspec.Struct, forbid_unknown_fields=True):
    start: int = 0
    count: int = 1


class CampaignSpec(msgspec.Struct, forbid_unknown_fields=True):
    name: str
    scenario: str
    seeds: Seeds | list[int] = msgspec.field(default_factory=Seeds)
    design: str = "grid"
    samples: int = 0
    sample_seed: int = 0  # the random and lhs designs' own seed
    paired: bool = False
    # more seeds flown without attackers only (each twin point once): false-alarm rates need many more
    # nominal flight-hours than detection probabilities need attacked flights
    nominal_seeds: Seeds | list[int] | None = None
    # every point flies its own seeds: variant (seed s, point j) flies seed s x points + j, so no two
    # variants share sensor draws (a calibration's flights are then independent, not 27 views of a seed)
    seed_per_point: bool = False
    vary: list[Vary] = []


@dataclass
class Variant:
    id: str  # stable: from the varied values and the seed
    seed: int
    values: dict  # path -> value
    nominal: bool  # a paired variant without attackers
    scenario: Scenario = field(repr=False, default=None)


@dataclass
class Campaign:
    spec: CampaignSpec
    source: Path
    base: Scenario
    variants: list[Variant]


_PATH = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)(\[(\d+)\])?$")


def set_path(doc: dict, path: str, value) -> None:
    """Set ``a.b[2].c`` in a nested dict/list document (the scenario as builtins)."""
    parts = path.split(".")
    node = doc
    for j, part in enumerate(parts):
        m = _PATH.match(part)
        if m is None:
            raise CampaignError(f"vary: path {path!r}: {part!r} is not a field name (with an optional [index])")
        name, _, index = m.groups()
        last = j == len(parts) - 1
        if not isinstance(node, dict):
            raise CampaignError(f"vary: path {path!r}: {'.'.join(parts[:j])!r} is not a table")
        if index is None:
            if last:
                node[name] = value
                return
            node = node.setdefault(name, {})
            continue
        seq = node.get(name)
        if not isinstance(seq, list) or int(index) >= len(seq):
            n = len(seq) if isinstance(seq, list) else 0
            raise CampaignError(f"vary: path {path!r}: the base scenario has {n} {name}, no [{index}]")
        if last:
            seq[int(index)] = value
            return
        node = seq[int(index)]


def _seeds(spec: CampaignSpec, field: str = "seeds") -> list[int]:
    given = getattr(spec, field)
    seeds = given if isinstance(given, list) else list(range(given.start, given.start + given.count))
    if not seeds or any(not 0 <= s < 2**63 for s in seeds) or len(set(seeds)) != len(seeds):
        raise CampaignError(f"{field}: give distinct non-negative seeds (a list, or {{start, count}} with count >= 1)")
    return seeds


def _points(spec: CampaignSpec) -> list[dict]:
    """The design's points: {path: value} each."""
    if spec.design not in DESIGNS:
        raise CampaignError(f"design: {spec.design!r}; expected one of {', '.join(DESIGNS)}")
    if not spec.vary:
        return [{}]
    paths = [v.path for v in spec.vary]
    if len(set(paths)) != len(paths):
        raise CampaignError("vary: a path is varied twice")
    if spec.design == "grid":
        for v in spec.vary:
            if not v.values or v.range:
                raise CampaignError(f"vary {v.path!r}: a grid takes values = [...], not range")
        return [dict(zip(paths, combo)) for combo in itertools.product(*(v.values for v in spec.vary))]
    if spec.samples < 1:
        raise CampaignError(f"samples: a {spec.design} design needs samples >= 1")
    for v in spec.vary:
        if len(v.range) != 2 or not all(math.isfinite(x) for x in v.range) or not v.range[0] < v.range[1]:
            raise CampaignError(f"vary {v.path!r}: a {spec.design} design takes range = [low, high], low < high")
        if v.log and v.range[0] <= 0:
            raise CampaignError(f"vary {v.path!r}: log = true needs a positive range")
    rng = np.random.default_rng(spec.sample_seed)
    n, d = spec.samples, len(spec.vary)
    if spec.design == "random":
        u = rng.random((n, d))
    else:  # Latin hypercube: one sample in each of n strata per dimension, strata shuffled per dimension
        u = (np.stack([rng.permutation(n) for _ in range(d)], axis=1) + rng.random((n, d))) / n
    out = []
    for row in u:
        pt = {}
        for v, x in zip(spec.vary, row):
            lo, hi = v.range
            pt[v.path] = float(math.exp(math.log(lo) + x * (math.log(hi) - math.log(lo)))) if v.log else float(lo + x * (hi - lo))
        out.append(pt)
    return out


def variant_id(seed: int, values: dict, nominal: bool) -> str:
    text = json.dumps({"seed": seed, "values": values, "nominal": nominal}, sort_keys=True)
    return hashlib.sha1(text.encode()).hexdigest()[:12]


def load_campaign(path: str | Path) -> Campaign:
    """Read, check and expand a campaign file; every variant's scenario is built and checked now, so a
    mistake is reported before anything runs, naming the field (and the variant's values)."""
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text())
    except OSError as e:
        raise CampaignError(f"{path}: cannot read: {e.strerror}") from None
    except tomllib.TOMLDecodeError as e:
        raise CampaignError(f"{path}: not valid TOML: {e}") from None
    try:
        spec = msgspec.convert(raw, CampaignSpec)
    except msgspec.ValidationError as e:
        raise CampaignError(f"{path}: {e}") from None
    if not re.match(r"^[A-Za-z0-9_-]{1,64}$", spec.name):
        raise CampaignError(f"{path}: name: {spec.name!r} must use only letters, digits, '_' and '-'")
    scn_path = (path.parent / spec.scenario).resolve()
    try:
        base = load_scenario(scn_path)
        seeds, points = _seeds(spec), _points(spec)
        extra = _seeds(spec, "nominal_seeds") if spec.nominal_seeds is not None else []
    except (ScenarioError, CampaignError) as e:
        raise CampaignError(f"{path}: {e}") from None
    if set(extra) & set(seeds):
        raise CampaignError(f"{path}: nominal_seeds: seeds {sorted(set(extra) & set(seeds))[:5]} are in seeds too")
    if extra and not spec.paired:
        raise CampaignError(f"{path}: nominal_seeds: needs paired = true (they are the points' nominal twins)")
    n = len(seeds) * len(points) * (2 if spec.paired else 1) + len(extra) * len(points)
    if n > MAX_VARIANTS:
        raise CampaignError(f"{path}: {n} variants; at most {MAX_VARIANTS}")
    if spec.paired and not base.attackers and not base.emitters:
        raise CampaignError(f"{path}: paired: the base scenario has no attackers or emitters to leave out")
    doc = msgspec.to_builtins(base)
    doc.pop("source", None)
    variants = []
    only_nominal = set(extra)
    twins = []  # each point's twin: the same seed and values, no attackers (shared where they agree)
    for pt in points:
        twin = {k: v for k, v in pt.items() if not k.startswith(("attackers", "emitters"))}
        if twin not in twins:
            twins.append(twin)
    runs = []  # (seed, point, nominal)
    for s0 in seeds + extra:
        if spec.seed_per_point:
            if s0 not in only_nominal:
                for j, pt in enumerate(points):
                    runs.append((s0 * len(points) + j, pt, False))
                    if spec.paired:
                        twin = {k: v for k, v in pt.items() if not k.startswith(("attackers", "emitters"))}
                        runs.append((s0 * len(points) + j, twin, True))
            else:
                runs += [(s0 * len(points) + j, twin, True) for j, twin in enumerate(twins)]
            continue
        runs += [(s0, pt, False) for pt in points] if s0 not in only_nominal else []
        if spec.paired:
            runs += [(s0, twin, True) for twin in twins]
    for seed, pt, nominal in runs:
        if seed >= 2**63:
            raise CampaignError(f"{path}: seed {seed} (seed_per_point) is beyond 2**63 - 1")
        d = json.loads(json.dumps(doc))
        d["seed"] = seed
        for p, value in pt.items():
            set_path(d, p, value)
        if nominal:
            d["attackers"], d["emitters"] = [], []
        where = f"{path} (seed {seed}{', nominal' if nominal else ''}{', ' if pt else ''}" \
                + ", ".join(f"{k} = {v}" for k, v in pt.items()) + ")"
        try:
            scn = scenario_from_dict(d, where)
        except ScenarioError as e:
            raise CampaignError(str(e)) from None
        scn.source = str(scn_path)
        variants.append(Variant(variant_id(seed, pt, nominal), seed, pt, nominal, scn))
    return Campaign(spec, path, base, variants)


# -- running ---------------------------------------------------------------------------------------
MAX_STACK = 512  # [D] vehicles in one stack: a task's memory (~80 kB a vehicle with its twin) and granularity


def _base_row(v: Variant) -> dict:
    base = {"variant": v.id, "seed": v.seed, "nominal": v.nominal, "error": ""}
    base.update({f"vary.{k}": val for k, val in v.values.items()})
    return base


def _rows(v: Variant, summary: dict) -> list[dict]:
    base = _base_row(v)  # no wall time in a row: rows repeat exactly
    return [dict(base, **flatten(veh), duration_s=v.scenario.duration_s) for veh in summary["vehicles"]]


def run_variant(v: Variant) -> list[dict]:
    """One variant alone in this process (a Dask worker): a row per vehicle, or one row with its error."""
    from zuav.runtime.batch import run_batch

    try:
        summary = run_batch(v.scenario, None, progress=False, quiet=True, record=False)
    except Exception as e:  # noqa: BLE001 - a failing variant is a result, and the rest go on
        return [dict(_base_row(v), error=f"{type(e).__name__}: {e}"[:2000])]
    return _rows(v, summary)


PROGRESS_TOPIC = "zuav-campaign-progress"


def _progress_reporter(variants: list[Variant]):
    """Inside a Dask worker: a callback that tells the client how far this stack has flown (a Dask event
    on PROGRESS_TOPIC); elsewhere None."""
    try:
        from distributed import get_worker

        worker = get_worker()
    except (ImportError, ValueError):
        return None
    key = variants[0].id

    def report(fraction: float) -> None:
        worker.log_event(PROGRESS_TOPIC, {"stack": key, "fraction": fraction})

    return report


def run_chunk(variants: list[Variant]) -> dict[str, list[dict]]:
    """Variants of one stack key flown in one vehicle stack (zuav.runtime.stacked): {variant id: rows}, the
    rows each would give alone. If the stack fails, each variant is run alone, so one variant's error
    stays its own."""
    from zuav.runtime.stacked import run_stacked

    if len(variants) == 1:
        return {variants[0].id: run_variant(variants[0])}
    try:
        summaries = run_stacked([v.scenario for v in variants], progress=_progress_reporter(variants))
    except Exception:  # noqa: BLE001 - find the variant that fails, alone
        return {v.id: run_variant(v) for v in variants}
    return {v.id: _rows(v, s) for v, s in zip(variants, summaries)}


def chunks(todo: list[Variant], workers: int, max_stack: int = MAX_STACK) -> list[list[Variant]]:
    """The variants as stacks: those of one stack key together, split so that every worker gets work and
    no stack holds more than max_stack vehicles (max_stack 1: every variant alone)."""
    from zuav.runtime.stacked import stack_key

    groups: dict[str, list[Variant]] = {}
    for v in todo:
        groups.setdefault(stack_key(v.scenario), []).append(v)
    out = []
    for group in groups.values():
        per = max(1, len(group[0].scenario.vehicles))
        size = max(1, min(max_stack // per, math.ceil(len(group) / max(workers, 1))))
        out += [group[i:i + size] for i in range(0, len(group), size)]
    return out


def flatten(veh: dict) -> dict:
    """A summary.json vehicle as flat columns: scalars kept, alarms as first-alarm times per detector,
    lists and tables as JSON text."""
    out = {}
    for k, val in veh.items():
        if k == "alarms":
            for a in val:
                out[f"alarm.{a['detector']}_s"] = a["t_s"]
        elif k == "detector_stats":
            for name, st in val.items():
                out[f"stat.{name}.max"] = st["max"]
                out[f"stat.{name}.max_before_attack"] = st.get("max_before_attack")
                out[f"stat.{name}.envelope"] = json.dumps(st["envelope"])
        elif isinstance(val, (dict, list)):
            out[k] = json.dumps(val, sort_keys=True)
        else:
            out[k] = val
    out["attack_start_s"] = min((a["start_s"] for a in veh.get("attacks", [])), default=None)
    return out


def _write_part(path: Path, rows: list[dict]) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    tmp = path.with_suffix(".tmp")
    pq.write_table(pa.Table.from_pylist(rows), tmp)
    tmp.replace(path)


def combine(parts: Path, order: list[str], out: Path) -> int:
    """results.parquet from the parts, in variant order (the same campaign gives the same file)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    tables = [pq.read_table(parts / f"{vid}.parquet") for vid in order if (parts / f"{vid}.parquet").exists()]
    if not tables:
        return 0
    table = pa.concat_tables(tables, promote_options="default")
    pq.write_table(table, out)
    return table.num_rows


def _versions() -> dict:
    from importlib import metadata

    out = {"python": sys.version.split()[0]}
    for pkg in ("zuav", "numpy", "scipy", "numba", "eclipse-zenoh", "dask", "distributed", "pyarrow"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            pass
    return out


def run_campaign(path: str | Path, out_dir: str | Path | None = None, *, scheduler: str | None = None,
                 workers: int | None = None, progress=None, max_stack: int = MAX_STACK) -> dict:
    """Run every variant not done yet; returns {"variants", "done", "ran", "failed", "rows", "results"}."""
    if max_stack < 1:
        raise CampaignError(f"--stack {max_stack}: give at least 1 vehicle a stack")
    c = load_campaign(path)
    out = Path(out_dir) if out_dir else Path("campaigns") / c.spec.name
    parts = out / "parts"
    parts.mkdir(parents=True, exist_ok=True)
    (out / "campaign.toml").write_text(Path(path).read_text())
    copy_scenario(c.base.source, out)
    (out / "manifest.json").write_text(json.dumps({
        "name": c.spec.name, "versions": _versions(), "seeds": sorted({v.seed for v in c.variants}),
        "variants": [{"id": v.id, "seed": v.seed, "nominal": v.nominal, "values": v.values} for v in c.variants],
    }, indent=1) + "\n")
    todo = [v for v in c.variants if not (parts / f"{v.id}.parquet").exists()]
    say = progress if progress is not None else _stderr
    say(f"zuav campaign {c.spec.name}: {len(c.variants)} variants, {len(c.variants) - len(todo)} done before, "
        f"{len(todo)} to run")
    failed = 0
    t0 = time.monotonic()
    if todo:
        failed = _run_on_dask(todo, parts, scheduler, workers, say, max_stack)
    wall = time.monotonic() - t0
    rows = combine(parts, [v.id for v in c.variants], out / "results.parquet")
    return {"variants": len(c.variants), "ran": len(todo), "failed": failed, "rows": rows,
            "results": str(out / "results.parquet"), "out": str(out), "wall_s": wall}


class _Bar:
    """Campaign progress: variants flown (finished stacks plus the fraction of running ones), their rate
    and the time left. On a terminal a tqdm bar; otherwise (a log, a pipe) a line per finished stack."""

    def __init__(self, total: int, say) -> None:
        self.total, self.say, self.t0 = total, say, time.monotonic()
        self.tqdm = None
        if sys.stderr.isatty() and say is _stderr:
            try:
                import shutil

                from tqdm import tqdm

                size = shutil.get_terminal_size()
                self.tqdm = tqdm(total=total, unit="variant", file=sys.stderr, ncols=size.columns or 80,
                                 nrows=size.lines or 24,
                                 bar_format="{l_bar}{bar}| {n:.0f}/{total} [{elapsed}<{remaining}, {rate_fmt}]{postfix}")
            except ImportError:
                pass

    def show(self, flown: float, failed: int, finished: int | None = None) -> None:
        if self.tqdm is not None:
            self.tqdm.n = min(flown, self.total)
            if failed:
                self.tqdm.set_postfix_str(f"{failed} failed", refresh=False)
            self.tqdm.refresh()
        elif finished is not None:
            rate = finished / max(time.monotonic() - self.t0, 1e-9)
            eta = (self.total - finished) / rate if rate > 0 else float("inf")
            self.say(f"  {finished}/{self.total} variants  {rate:.2f}/s  ETA {eta:.0f} s"
                     + (f"  ({failed} failed)" if failed else ""))

    def close(self) -> None:
        if self.tqdm is not None:
            self.tqdm.close()


def _stderr(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def _run_on_dask(todo: list[Variant], parts: Path, scheduler: str | None, workers: int | None, say,
                 max_stack: int) -> int:
    from distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler:
        client = Client(scheduler, timeout="20s")
        client.wait_for_workers(1, timeout=120)
        n = max(1, sum(client.nthreads().values()))
    else:
        import os

        n = workers or max(1, os.cpu_count() or 1)
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                               host="127.0.0.1", silence_logs=40)
        client = Client(cluster)
    failed = 0
    t0 = time.monotonic()
    try:
        stacks = chunks(todo, n, max_stack)
        say(f"  as {len(stacks)} stacks of up to {max(len(s) for s in stacks)} variants")
        # retries: a worker lost mid-stack (killed, its machine gone) has its stack run again elsewhere
        bar = _Bar(len(todo), say)
        done = 0
        sizes = {s[0].id: len(s) for s in stacks}
        flying: dict[str, float] = {}  # stack -> the fraction of it flown (running stacks only)

        def on_progress(event) -> None:  # Dask calls this in the client's event loop: no blocking here
            msg = event[1] if isinstance(event, tuple) else event
            if isinstance(msg, dict) and msg.get("stack") in sizes and msg["stack"] in flying:
                flying[msg["stack"]] = max(flying[msg["stack"]], float(msg.get("fraction", 0.0)))
                bar.show(done + sum(sizes[k] * f for k, f in flying.items()), failed)

        flying.update({s[0].id: 0.0 for s in stacks})
        client.subscribe_topic(PROGRESS_TOPIC, on_progress)
        # retries: a worker lost mid-stack (killed, its machine gone) has its stack run again elsewhere
        futures = {client.submit(run_chunk, s, key=f"stack-{s[0].id}-{len(s)}", retries=3, pure=False): s
                   for s in stacks}
        for fut in as_completed(futures):
            stack = futures[fut]
            try:
                results = fut.result()
            except Exception as e:  # noqa: BLE001 - lost beyond its retries: recorded as failed
                results = {v.id: [dict(_base_row(v), error=f"{type(e).__name__}: {e}"[:2000])] for v in stack}
            for v in stack:
                rows = results[v.id]
                failed += any(r.get("error") for r in rows)
                _write_part(parts / f"{v.id}.parquet", rows)
            done += len(stack)
            flying.pop(stack[0].id, None)
            bar.show(done + sum(sizes[k] * f for k, f in flying.items()), failed, finished=done)
        bar.close()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return failed
