"""``zuav report DIR``: plots and a metrics table of a finished run (batch or distributed).

For each vehicle one PNG, ``DIR/report-uav<id>.png``: the true, estimated and nominal paths on the
ground, cropped to the vehicle's own area, with the attackers (one far away is drawn at the edge with its
distance); the deviation from the nominal twin and the estimation error over time with the attack
windows shaded, every alarm labelled with its detector, failsafes and the crash marked; every detector
statistic over its threshold (the C/N0 monitor's among them), for batch and distributed runs alike. The nominal path is the same scenario flown in the batch runtime
with nothing reaching the sensors from outside (no attackers, emitters or faults): lockstep determinism
makes it the twin the run's deviations were measured against.

A batch run's directory has ``timeseries.npz``, ``summary.json`` and ``scenario.toml``; a distributed
one has ``run.mcap`` (truth, estimate and detectors channels, the scenario as an attachment) and
``summary.json``.
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np

from zuav.scenario import ScenarioError, parse_scenario


def _scenario_text(run_dir: Path) -> str:
    if (run_dir / "scenario.toml").exists():
        return (run_dir / "scenario.toml").read_text()
    mcap_path = run_dir / "run.mcap"
    if mcap_path.exists():
        from mcap.reader import make_reader

        with open(mcap_path, "rb") as f:
            for att in make_reader(f).iter_attachments():
                if att.name == "scenario.toml":
                    return att.data.decode()
    raise ScenarioError(f"{run_dir}: no scenario.toml and no run.mcap with the scenario attached")


def _series_from_recording(path: Path, ids: list[int]) -> dict:
    """Truth and estimate per vehicle from a recording, on the first vehicle's truth times."""
    from mcap.reader import make_reader

    from zuav.bus import keys

    from zuav.models.detectors import STATISTICS

    truth: dict[int, list] = {i: [] for i in ids}
    est: dict[int, list] = {i: [] for i in ids}
    det: dict[int, list] = {i: [] for i in ids}  # (t, {statistic: value})
    thresholds: dict[str, float] = {}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            info = keys.parse(channel.topic)
            if not info or info.section != "uav" or len(info.rest) != 2 \
                    or info.rest[1] not in ("truth", "estimate", "detectors"):
                continue
            d = json.loads(message.data)
            if d["id"] not in truth:
                continue
            if info.rest[1] == "detectors":
                det[d["id"]].append((d["t"], d.get("statistics", {})))
                thresholds.update(d.get("thresholds", {}))
                continue
            (truth if info.rest[1] == "truth" else est)[d["id"]].append((d["t"], d["pos_enu"]))
    t = np.array(sorted({x[0] for x in truth[ids[0]]}))

    def sample(rows):
        if not rows:
            return np.full((t.size, 3), np.nan)
        rt = np.array([r[0] for r in rows])
        rp = np.array([r[1] for r in rows], float)
        return np.stack([np.interp(t, rt, rp[:, k]) for k in range(3)], axis=1)

    out = {"t": t, "truth_pos": np.stack([sample(truth[i]) for i in ids], axis=1),
           "est_pos": np.stack([sample(est[i]) for i in ids], axis=1)}
    if any(det.values()):  # the detectors' statistics, as every UAV publishes them each step
        stats = np.full((t.size, len(ids), len(STATISTICS)), np.nan)
        for j, i in enumerate(ids):
            rows = sorted(det[i], key=lambda r: r[0])
            if not rows:
                continue
            rt = np.array([r[0] for r in rows])
            at = np.clip(np.searchsorted(rt, t, side="right") - 1, 0, len(rows) - 1)  # the latest at each t
            for c, name in enumerate(STATISTICS):
                col = np.array([r[1].get(name, np.nan) for r in rows], float)
                stats[:, j, c] = col[at]
        out["detector_stats"] = stats
        out["statistic_names"] = np.array(STATISTICS)
        out["statistic_thresholds"] = np.array([thresholds.get(name, np.nan) for name in STATISTICS])
    return out


def _nominal(text: str, where: str) -> dict:
    from zuav.runtime.batch import run_batch

    scn = parse_scenario(text, where)
    scn.attackers, scn.emitters, scn.faults = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        run_batch(scn, tmp, progress=False, quiet=True)
        return dict(np.load(Path(tmp) / "timeseries.npz"))


def metrics_table(vehicles: list[dict]) -> str:
    head = (f"{'id':>4} {'attacks':<22} {'first alarm':<20} {'t detect s':>10} {'max dev m':>9} "
            f"{'dev<det m':>9} {'final m':>8} {'crash':>5}  failsafe")
    rows = [head, "-" * len(head)]
    for v in vehicles:
        names = ",".join(sorted({a["attacker"] for a in v.get("attacks", [])})) or "-"
        first = v["alarms"][0] if v.get("alarms") else None
        alarm = f"{first['detector']}@{first['t_s']:.1f}" if first else "-"
        ttd = v.get("time_to_detect_s")
        rows.append(f"{v['id']:>4} {names[:22]:<22} {alarm:<20} {('-' if ttd is None else f'{ttd:.2f}'):>10} "
                    f"{v.get('max_deviation_m', 0.0):>9.2f} {v.get('max_deviation_before_detection_m', 0.0):>9.2f} "
                    f"{v.get('final_deviation_m', 0.0):>8.2f} {('yes' if v.get('crashed') else 'no'):>5}  "
                    + (",".join(f["kind"] for f in v.get("failsafe", [])) or "-"))
    return "\n".join(rows)


def observers_table(observers: list[dict]) -> str:
    """What each Remote ID observer reconstructed (tracks, operators, prediction errors) and detected."""
    rows = []
    for o in observers:
        det = o.get("detection") or {}
        rows.append(f"observer {o['observer']} ({o['receivers']} receivers): ghosts flagged "
                    f"{det.get('ghosts_flagged', 0)}/{det.get('ghost_tracks', 0)}, false alarms "
                    f"{det.get('false_alarms', 0)}/{det.get('real_tracks', 0)}")
        head = f"  {'sender':<12} {'uas id':<22} {'heard':>5} {'pos err m':>9} {'op err m':>8} {'cv 1/2/5 s m':>16}  flags"
        rows += [head, "  " + "-" * (len(head) - 2)]
        for u in o["uas"]:
            cv = (u.get("prediction_error_m") or {}).get("constant_velocity") or {}
            pred = "/".join("-" if cv.get(h) is None else f"{cv[h]:.1f}" for h in ("1s", "2s", "5s")) if cv else "-"
            fmt = (lambda x: "-" if x is None else f"{x:.2f}")
            rows.append(f"  {u['emitter']:<12} {u['uas_id'][:22]:<22} {u['locations']:>5} "
                        f"{fmt(u['mean_position_error_m']):>9} {fmt(u['operator_error_m']):>8} {pred:>16}  "
                        + (",".join(sorted(u.get("flags", {}))) or "-"))
        rows += prediction_table(o["uas"])
    return "\n".join(rows)


def prediction_table(uas: list[dict]) -> list[str]:
    """Each prediction model's mean horizontal error over the real drones an observer tracked, per
    horizon (zuav.remoteid.predict: all evaluated the same way, against the truth)."""
    from zuav.remoteid.predict import HORIZONS_S, MODELS

    errs = [u["prediction_error_m"] for u in uas if u.get("prediction_error_m")]
    if not errs:
        return []
    heads = [f"{h:g}s" for h in HORIZONS_S]
    out = [f"  prediction error m (mean over {len(errs)} drones)  " + " ".join(f"{h:>7}" for h in heads)]
    for model in MODELS:
        cells = []
        for h in heads:
            vals = [e[model][h] for e in errs if model in e and e[model].get(h) is not None]
            cells.append(f"{sum(vals) / len(vals):7.2f}" if vals else f"{'-':>7}")
        out.append(f"    {model:<44}" + " ".join(cells))
    return out


def report(run_dir: str | Path) -> list[Path]:
    """Write the report's PNGs into run_dir, print the metrics table, return the files written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run_dir = Path(run_dir)
    try:
        summary = json.loads((run_dir / "summary.json").read_text())
    except (OSError, ValueError) as e:
        raise ScenarioError(f"{run_dir}: no readable summary.json ({e})") from None
    vehicles = summary.get("vehicles", [])
    if not vehicles:
        raise ScenarioError(f"{run_dir}/summary.json: no vehicles (did the run fail?)")
    ids = [v["id"] for v in vehicles]
    text = _scenario_text(run_dir)
    scn = parse_scenario(text, str(run_dir / "scenario.toml"))
    if (run_dir / "timeseries.npz").exists():
        series = dict(np.load(run_dir / "timeseries.npz"))
        cols = [list(series["vehicle_ids"]).index(i) for i in ids]
    else:
        series = _series_from_recording(run_dir / "run.mcap", ids)
        cols = list(range(len(ids)))
    nominal = _nominal(text, str(run_dir))
    ncol = {int(v): j for j, v in enumerate(nominal["vehicle_ids"])}
    t = series["t"]
    written = []
    has_stats = "detector_stats" in series
    for v, col in zip(vehicles, cols):
        vid = v["id"]
        fig, axes = plt.subplots(1, 3 if has_stats else 2, figsize=(17 if has_stats else 11, 5.0))
        nom_t = nominal["t"]
        nom = np.stack([np.interp(t, nom_t, nominal["truth_pos"][:, ncol[vid], k]) for k in range(3)], axis=1)
        _map(axes[0], vid, t, series["truth_pos"][:, col], series["est_pos"][:, col], nom, scn.attackers, v)
        ax = axes[1]
        dev = np.linalg.norm(series["truth_pos"][:, col] - nom, axis=1)
        err = np.linalg.norm(series["est_pos"][:, col] - series["truth_pos"][:, col], axis=1)
        ax.plot(t, dev, label="deviation from nominal", color="tab:red")
        ax.plot(t, err, label="estimation error", color="tab:blue")
        _marks(ax, v)
        ax.set_xlabel("t s")
        ax.set_ylabel("m")
        ax.legend(fontsize=8, loc="upper left")
        ax.set_title("deviation and estimate (attacks shaded; alarms, failsafes, crash marked)")
        if has_stats:
            _statistics(axes[2], t, series, col, v)
        fig.tight_layout()
        out = run_dir / f"report-uav{vid}.png"
        fig.savefig(out, dpi=90)
        plt.close(fig)
        written.append(out)
    if (run_dir / "run.mcap").exists():
        written += _link_figures(run_dir, plt)
    print(metrics_table(vehicles))
    if summary.get("observers"):
        print(observers_table(summary["observers"]))
    return written


STAT_LABELS = {"nis_window": "windowed NIS", "cusum": "CUSUM", "gnss_imu": "GNSS vs IMU", "cn0_drop": "C/N0 drop",
               "cn0_rise": "C/N0 rise", "gnss_flow": "GNSS vs flow", "baro_gnss": "baro vs GNSS",
               "range_gnss": "range vs GNSS"}


def _marks(ax, v: dict) -> None:
    """Attack windows shaded; each alarm a dashed line labelled with its detector; failsafes dotted;
    the crash a thick red line."""
    for a in v.get("attacks", []):
        ax.axvspan(a["start_s"], a["end_s"], color="tab:red", alpha=0.12, lw=0)
    for k, a in enumerate(v.get("alarms", [])):
        ax.axvline(a["t_s"], color="k", ls="--", lw=0.7)
        ax.annotate(a.get("detector", "alarm"), (a["t_s"], 1.0), xycoords=("data", "axes fraction"), rotation=90,
                    fontsize=7, va="top", ha="right", xytext=(-1, -2 - 40 * (k % 3)), textcoords="offset points")
    for f in v.get("failsafe", []):
        ax.axvline(f["t_s"], color="tab:orange", ls=":", lw=1.2)
        ax.annotate("failsafe", (f["t_s"], 0.0), xycoords=("data", "axes fraction"), rotation=90, fontsize=7,
                    va="bottom", ha="right", color="tab:orange")
    crash = v.get("crash")
    if crash:
        ax.axvline(crash["t_s"], color="tab:red", lw=2.0)
        ax.annotate("crash", (crash["t_s"], 0.5), xycoords=("data", "axes fraction"), rotation=90, fontsize=8,
                    color="tab:red", ha="right")


def _statistics(ax, t, series, col: int, v: dict) -> None:
    """Every detector statistic over its threshold (an alarm when a line crosses 1): the C/N0 monitor's
    drop and rise among them."""
    names = [str(x) for x in series["statistic_names"]]
    th = np.asarray(series["statistic_thresholds"], float)
    stats = series["detector_stats"][:, col, :]
    for c, name in enumerate(names):
        y = stats[:, c] / th[c] if np.isfinite(th[c]) and th[c] != 0 else np.full(t.size, np.nan)
        if not np.isfinite(y).any():
            continue
        ax.semilogy(t, np.clip(y, 1e-3, None), label=STAT_LABELS.get(name, name), lw=1.0)
    ax.axhline(1.0, color="k", ls="--", lw=0.8)
    _marks(ax, v)
    ax.set_xlabel("t s")
    ax.set_ylabel("statistic / its threshold")
    ax.legend(fontsize=7, ncol=2, loc="lower right")
    ax.set_title("detector statistics (over 1: alarm)")


def _map(ax, vid: int, t, truth, est, nom, attackers, v: dict) -> None:
    """The vehicle's own area (its true, estimated and nominal paths, with a margin); an attacker outside
    it is drawn at the edge, pointing where it is, with its distance."""
    pts = np.concatenate([truth[:, 0:2], est[:, 0:2], nom[:, 0:2]])
    pts = pts[np.isfinite(pts).all(axis=1)]
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pad = 0.15 * (hi - lo).max() + 10.0
    lo, hi = lo - pad, hi + pad
    ax.plot(truth[:, 0], truth[:, 1], label="true", color="k")
    ax.plot(est[:, 0], est[:, 1], label="estimated", color="tab:blue", ls="--")
    ax.plot(nom[:, 0], nom[:, 1], label="nominal (no attack)", color="tab:green", ls=":")
    crash = v.get("crash")
    if crash:  # where the truth was when the referee judged it
        at = truth[min(int(np.searchsorted(t, crash["t_s"])), len(t) - 1)]
        ax.plot(at[0], at[1], marker="X", ms=12, color="tab:red", ls="none", label=f"crash ({crash.get('cause', '')})")
    centre = 0.5 * (lo + hi)
    for a in attackers:
        p = np.asarray(a.pos[0:2], float)
        if np.all(p >= lo) and np.all(p <= hi):
            ax.plot(p[0], p[1], marker="*", ms=12, ls="none", color="tab:red")
            ax.annotate(a.id, tuple(p), textcoords="offset points", xytext=(4, 4), fontsize=8)
            continue
        d = p - centre  # to the edge of the box along the line from its centre
        scale = min((hi[k] - centre[k]) / abs(d[k]) if d[k] else np.inf for k in (0, 1))
        edge = centre + d * scale * 0.97
        ax.annotate("", xy=tuple(edge), xytext=tuple(centre + d * scale * 0.85),
                    arrowprops=dict(arrowstyle="->", color="tab:red"))
        dist = float(np.linalg.norm(p - truth[0, 0:2]))
        ax.annotate(f"{a.id} ({dist:.0f} m)", tuple(edge), fontsize=8, color="tab:red", ha="center",
                    textcoords="offset points", xytext=(0, 6))
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_xlabel("east m")
    ax.set_ylabel("north m")
    ax.set_aspect("equal", adjustable="box")
    ax.legend(fontsize=8)
    ax.set_title(f"uav/{vid}: paths")


def link_data(path: Path) -> dict:
    """What a distributed run's recording says of its links: ``frames`` {(vehicle, "up" | "down" | another
    transmitter): [t]}, ``commands`` {vehicle: [(t, MAV_CMD name, MAV_RESULT)]} from the vehicle's
    COMMAND_ACKs, ``tracks`` {(observer, emitter): [(t, pos, flagged)]}, ``truth`` {vehicle: [(t, pos)]}."""
    from mcap.reader import make_reader

    from zuav.bus import keys

    frames: dict[tuple[int, str], list[float]] = {}
    commands: dict[int, list[tuple[float, str, int]]] = {}  # vehicle -> (t, command, MAV_RESULT)
    tracks: dict[tuple[str, str], list] = {}  # (observer, emitter) -> [(t, pos, flagged)]
    truth: dict[int, list] = {}
    wire = None
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            info = keys.parse(channel.topic)
            if info is None:
                continue
            t = message.log_time * 1e-9
            if info.section == "uav" and len(info.rest) >= 3 and info.rest[1] == "mavlink" \
                    and (info.rest[2] in ("up", "down") or (info.rest[2] == "radio" and len(info.rest) == 4)):
                vid = int(info.rest[0])
                # up, down, or another transmitter on the vehicle's channel (a MAVLink attacker's frames)
                frames.setdefault((vid, info.rest[2] if info.rest[2] != "radio" else info.rest[3]), []).append(t)
                if info.rest[2] == "down":  # the vehicle's answers: COMMAND_ACK
                    if wire is None:
                        from zuav.mavlink.wire import Wire

                        wire = Wire(255, 190)
                    for msg in wire.parse(message.data):
                        if msg.get_type() == "COMMAND_ACK":
                            commands.setdefault(vid, []).append((t, _cmd_name(msg.command), int(msg.result)))
            elif info.section == "uav" and len(info.rest) == 2 and info.rest[1] == "truth":
                d = json.loads(message.data)
                truth.setdefault(d["id"], []).append((d["t"], d["pos_enu"]))
            elif info.section == "rid" and len(info.rest) == 2 and info.rest[1] == "track":
                d = json.loads(message.data)
                tracks.setdefault((d["observer"], d["emitter"]), []).append((d["t"], d["pos_enu"], bool(d.get("flags"))))
    return {"frames": frames, "commands": commands, "tracks": tracks, "truth": truth}


def _link_figures(run_dir: Path, plt) -> list[Path]:
    """From a distributed run's recording: ``report-mavlink.png`` (each vehicle's MAVLink frames per second
    through the radio link, the ground station's and any other transmitter's, and the commands it answered
    with their results) and ``report-rid.png`` (each observer's tracks against the truth, a track its
    checks flagged in red)."""
    data = link_data(run_dir / "run.mcap")
    frames, commands, tracks, truth = data["frames"], data["commands"], data["tracks"], data["truth"]
    out = []
    if frames:
        vids = sorted({v for v, _ in frames})
        fig, axes = plt.subplots(len(vids), 2, figsize=(13, 3.2 * len(vids)), squeeze=False)
        for row, vid in enumerate(vids):
            ax = axes[row][0]
            others = sorted(d for v, d in frames if v == vid and d not in ("up", "down"))
            labels = {"down": "downlink (to the ground)", "up": "uplink (from the ground station)"}
            for direction in ["down", "up", *others]:
                ts = np.asarray(frames.get((vid, direction), []))
                if ts.size:
                    edges = np.arange(0.0, ts.max() + 1.0, 1.0)
                    n, _ = np.histogram(ts, edges)
                    ax.step(edges[:-1], n, where="post", label=labels.get(direction, f"from {direction} (another transmitter)"))
            ax.set_xlabel("t s")
            ax.set_ylabel("frames / s")
            ax.set_title(f"uav/{vid}: MAVLink through the radio link")
            ax.legend(fontsize=8)
            ax = axes[row][1]
            acks = commands.get(vid, [])
            names = sorted({c for _, c, _ in acks})
            for t_ack, name, result in acks:
                ax.plot(t_ack, names.index(name), marker="o" if result == 0 else "x", ls="none",
                        color="tab:green" if result == 0 else "tab:red")
            ax.set_yticks(range(len(names)), names, fontsize=7)
            ax.set_xlabel("t s")
            ax.set_title(f"uav/{vid}: commands (o accepted, x refused)" if acks else f"uav/{vid}: no commands")
        fig.tight_layout()
        path = run_dir / "report-mavlink.png"
        fig.savefig(path, dpi=80)
        plt.close(fig)
        out.append(path)
    if tracks:
        fig, ax = plt.subplots(figsize=(7, 6))
        for vid, rows in sorted(truth.items()):
            p = np.array([r[1] for r in rows], float)
            ax.plot(p[:, 0], p[:, 1], color="k", lw=0.8, label="truth" if vid == min(truth) else None)
        for (obs, em), rows in sorted(tracks.items()):
            p = np.array([r[1] for r in rows], float)
            flagged = any(r[2] for r in rows)
            ax.plot(p[:, 0], p[:, 1], ls="--", lw=1.0, color="tab:red" if flagged else "tab:green",
                    label=f"{obs}: {em}" + (" (flagged)" if flagged else ""))
        ax.set_xlabel("east m")
        ax.set_ylabel("north m")
        ax.set_aspect("equal", adjustable="datalim")
        ax.legend(fontsize=7)
        ax.set_title("Remote ID: the observers' tracks (red: flagged by their checks) and the truth")
        fig.tight_layout()
        path = run_dir / "report-rid.png"
        fig.savefig(path, dpi=80)
        plt.close(fig)
        out.append(path)
    return out


def _cmd_name(command: int) -> str:
    from zuav.mavlink.wire import mavlink as M

    e = M.enums["MAV_CMD"].get(command)
    return e.name.replace("MAV_CMD_", "") if e is not None else str(command)
