"""Metrics of a run (SPEC section 5), computed only from the run folder's CSV files.

Truth of a relative position: ``p_i^j(t) = R(-theta_i(0)) (p_j(t) - p_i(0))``; truth of an AP in
robot i's frame: ``R(-theta_i(0)) (p_AP - p_i(0))``. Errors are Euclidean (the paper's code
reports per-coordinate RMS, i.e. Euclidean / sqrt(2)).
"""

from __future__ import annotations

import csv
import json
import math
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from agents.estimation.relative import inside95
from swarm.errors import InputError
from swarm.frames import to_frame
from swarm.recordings import recorded_starts
from swarm.scenario import Scenario, load_scenario

RUN_FILES = ("scenario.yaml", "truth.csv", "estimates.csv", "ap_estimates.csv")


def _read(path: Path) -> list[dict[str, str]]:
    with path.open(newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def percentiles(values: list[float]) -> dict[str, float]:
    if not values:
        return {"p50": float("nan"), "p95": float("nan"), "p99": float("nan")}
    a = np.asarray(values)
    return {f"p{q}": float(np.percentile(a, q)) for q in (50, 95, 99)}




def _inside95(dx: float, dy: float, r: dict[str, str]) -> bool | None:
    """Whether the error ``(dx, dy)`` lies in the row's 95 % ellipse; None without a covariance."""
    if "cov_xx" not in r or r["cov_xx"] in ("", None):
        return None
    return inside95(dx, dy, float(r["cov_xx"]), float(r["cov_xy"]), float(r["cov_yy"]))


def _share(flags: list[bool | None]) -> float:
    known = [f for f in flags if f is not None]
    return float(sum(known) / len(known)) if known else float("nan")


def rmse(errs: list[float]) -> float:
    return float(math.sqrt(sum(e * e for e in errs) / len(errs))) if errs else float("nan")


def evaluate(run: Path, sc: Scenario, exclude: frozenset[str] = frozenset()) -> dict[str, Any]:
    """Accuracy metrics from ``truth.csv``, ``estimates.csv``, ``ap_estimates.csv``, ``timing.csv``;
    ``exclude``: robots whose estimates, and estimates of whom, are left out (e.g. a liar's)."""
    truth: dict[tuple[int, str], tuple[float, float, float]] = {}
    for r in _read(run / "truth.csv"):
        truth[(int(r["tick"]), r["robot"])] = (float(r["x"]), float(r["y"]), float(r["theta"]))
    robots = sc.robots.ids
    start = {rid: truth[(0, rid)] for rid in robots if (0, rid) in truth}
    frames = recorded_starts(sc) if sc.world.recording is not None else None
    if frames is not None:  # a played recording: the start frames, whatever the first odometry heading
        start = {rid: frames[rid] for rid in start}
    ticks_done = 1 + max((t for t, _ in truth), default=-1)
    if sc.world.recording is not None and (run / "sense.csv").exists():
        # a played recording without starts has no truth: the last tick is its last reading's
        ticks_done = max(ticks_done, 1 + max((int(r["tick"]) for r in _read(run / "sense.csv")), default=-1))
    est: dict[tuple[int, str, str], dict[str, str]] = {}
    for r in _read(run / "estimates.csv"):
        est[(int(r["tick"]), r["observer"], r["target"])] = r
    warm = sc.metrics.warmup_ticks
    final_from = sc.ticks - max(1, math.ceil(0.1 * sc.ticks))
    errs, errs_final, per_obs = [], [], defaultdict(list)
    rel_in: list[bool | None] = []
    triples = 0
    for t in range(warm, ticks_done):
        for i in robots:
            for j in robots:
                if i == j or i not in start or (t, j) not in truth or i in exclude or j in exclude:
                    continue
                triples += 1
                row = est.get((t, i, j))
                if row is None:
                    continue
                tx, ty = to_frame(start[i], truth[(t, j)][0], truth[(t, j)][1])
                dx, dy = float(row["x"]) - tx, float(row["y"]) - ty
                err = math.hypot(dx, dy)
                rel_in.append(_inside95(dx, dy, row))
                errs.append(err)
                per_obs[i].append(err)
                if t >= final_from:
                    errs_final.append(err)
    known = sc.world.recording is None or sc.world.recording.aps is not None  # a recording may not know them
    ap_pos = {ap.id: ap.position for ap in sc.access_points} if known else {}
    last_ap: dict[tuple[str, str], tuple[int, float, float]] = {}
    ap_in: list[bool | None] = []
    for r in _read(run / "ap_estimates.csv"):
        key = (r["robot"], r["ap"])
        t = int(r["tick"])
        if t >= warm and r["robot"] in start and r["ap"] in ap_pos:
            tx, ty = to_frame(start[r["robot"]], *ap_pos[r["ap"]])
            ap_in.append(_inside95(float(r["x"]) - tx, float(r["y"]) - ty, r))
        if key not in last_ap or t >= last_ap[key][0]:
            last_ap[key] = (t, float(r["x"]), float(r["y"]))
    ap_ale: dict[str, float] = {}
    for rid in robots:
        errs_r = []
        for ap, pos in ap_pos.items():
            if (rid, ap) in last_ap and rid in start:
                _, x, y = last_ap[(rid, ap)]
                tx, ty = to_frame(start[rid], *pos)
                errs_r.append(math.hypot(x - tx, y - ty))
        if errs_r:
            ap_ale[rid] = float(np.mean(errs_r))
    hgp, cyc = [], []
    timing_path = run / "timing.csv"
    if timing_path.exists():
        for r in _read(timing_path):
            hgp.append(float(r["hgp_ms"]))
            cyc.append(float(r["cycle_ms"]))
    return {
        "scenario": sc.name,
        "seed": sc.seed,
        "ticks": sc.ticks,
        "ticks_completed": ticks_done,
        "robots": len(robots),
        "rel_rmse_m": rmse(errs),
        "rel_rmse_final_m": rmse(errs_final),
        "rel_coverage": (len(errs) / triples) if triples else 0.0,
        "rel_rmse_per_robot_m": {i: rmse(per_obs[i]) for i in robots if per_obs[i]},
        "ap_ale_m": ap_ale,
        "ap_ale_mean_m": float(np.mean(list(ap_ale.values()))) if ap_ale else float("nan"),
        "ap_coverage95": _share(ap_in),
        "rel_coverage95": _share(rel_in),
        "hgp_ms": percentiles(hgp),
        "cycle_ms": percentiles(cyc),
    }


def collect_stats(run: Path) -> dict[str, Any]:
    """Counters of every process from ``logs/*.stats.json`` (each process writes its own at exit;
    hand-started processes too, given ``--stats logs/<name>.stats.json``)."""
    stats: dict[str, Any] = {"messages": {"sent": 0, "received": 0, "rejected": 0}, "deadline_misses": 0,
                             "overruns": 0, "skipped_ticks": 0, "gossip_bytes": 0, "gossip_count": 0,
                             "second_sources": 0, "gossip_dropped": 0, "senses_dropped": 0, "agent_samples": {},
                             "cpu_s": {}, "rss_mb": {}, "suspects": {}}
    for f in sorted((run / "logs").glob("*.stats.json")):
        name = f.name.removesuffix(".stats.json")
        d = json.loads(f.read_text())
        for k in ("cpu_s", "rss_mb"):
            if k in d:
                stats[k][name] = float(d[k])
        if name == "launcher":
            stats["launcher"] = d
            continue
        for k in ("sent", "received", "rejected"):
            stats["messages"][k] += int(d.get(k, 0))
        for k in ("deadline_misses", "overruns", "skipped_ticks", "gossip_bytes", "gossip_count", "second_sources",
                  "gossip_dropped", "senses_dropped"):
            stats[k] += int(d.get(k, 0))
        if name == "world":
            stats["world"] = d
        if name.startswith("agent-") and "samples" in d:
            stats["agent_samples"][name.removeprefix("agent-")] = int(d["samples"])
        if name.startswith("agent-"):
            stats["suspects"][name.removeprefix("agent-")] = list(d.get("suspect_peers", []))
    return stats


def suspect_peers(named: dict[str, list[str]]) -> list[str]:
    """Every robot some agent named a suspect, in natural order."""
    return sorted({p for peers in named.values() for p in peers}, key=lambda r: int(r[1:]))


def samples_lost(run: Path, learnt: dict[str, int]) -> int | None:
    """Samples the world published (``sense.csv``) that the agents never learnt (their stats'
    ``samples``), summed over the agents that left a stats file; None when none did."""
    if not learnt:
        return None
    published: dict[str, set[int]] = defaultdict(set)
    for r in _read(run / "sense.csv"):
        published[r["robot"]].add(int(r["tick"]))
    return sum(max(0, len(published.get(rid, ())) - n) for rid, n in learnt.items())


def summarize(run: Path) -> dict[str, Any]:
    """``summary.json`` of a run folder, from its files only: ``swarm run`` and ``swarm evaluate``
    both call this, so they agree exactly."""
    missing = [f for f in RUN_FILES if not (run / f).exists()]
    if missing:
        raise InputError(f"RUN_DIR: expected a run folder with {', '.join(RUN_FILES)}, "
                         f"got {str(run)!r} without {', '.join(missing)}")
    sc = load_scenario(run / "scenario.yaml", [])
    summary = evaluate(run, sc)
    st = collect_stats(run)
    wall = st.get("launcher", {}).get("wall_s", st.get("world", {}).get("wall_s", float("nan")))
    summary.update(
        gossip_bytes_mean=(st["gossip_bytes"] / st["gossip_count"]) if st["gossip_count"] else float("nan"),
        messages=st["messages"], deadline_misses=st["deadline_misses"], overruns=st["overruns"],
        skipped_ticks=st["skipped_ticks"], cpu_s=st["cpu_s"], rss_mb=st["rss_mb"], wall_s=wall,
        second_sources=st["second_sources"],  # beyond SPEC: gossip heard from two sessions for one robot
    )
    # beyond SPEC: what the fault model (scenario ``faults``) withheld, as the senders counted it
    summary["faults_injected"] = {"gossip_dropped": st["gossip_dropped"], "senses_dropped": st["senses_dropped"]}
    summary["restarts"] = int(st.get("launcher", {}).get("restarts", 0))
    summary["samples_lost"] = samples_lost(run, st["agent_samples"])
    # beyond SPEC: the peers some agent named for gossip that failed its checks (robust fusion)
    summary["suspect_peers"] = suspect_peers(st["suspects"])
    if "startup_s" in st.get("launcher", {}):
        summary["startup_s"] = st["launcher"]["startup_s"]  # beyond SPEC: launch to every agent alive
    return summary


def write_summary(run: Path) -> dict[str, Any]:
    summary = summarize(run)
    (run / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=True))
    return summary


def format_table(s: dict[str, Any]) -> str:
    """The summary table printed at the end of a run (a rich table, rendered to plain text)."""
    import io

    from rich.console import Console
    from rich.table import Table

    def f(v: float | None, unit: str = "") -> str:
        return "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.3f}{unit}"

    heading = (f"scenario {s['scenario']}  seed {s['seed']}  ticks {s['ticks_completed']}/{s['ticks']}  "
               f"robots {s['robots']}  wall {s.get('wall_s', float('nan')):.1f} s")
    t = Table()
    t.add_column("metric")
    t.add_column("value", justify="right")
    t.add_row("relative RMSE (Euclidean)", f(s["rel_rmse_m"], " m"))
    t.add_row("relative RMSE, last 10% of ticks", f(s["rel_rmse_final_m"], " m"))
    t.add_row("coverage (triples with estimate)", f(s["rel_coverage"]))
    for r, v in s["rel_rmse_per_robot_m"].items():
        t.add_row(f"  relative RMSE seen by {r}", f(v, " m"))
    for r, v in s["ap_ale_m"].items():
        t.add_row(f"  AP error of {r} (last tick)", f(v, " m"))
    t.add_row("AP error, mean", f(s["ap_ale_mean_m"], " m"))
    t.add_row("95% ellipse holds truth: AP / rel",
              f"{f(s.get('ap_coverage95'))} / {f(s.get('rel_coverage95'))}")
    for k in ("hgp_ms", "cycle_ms"):
        p = s[k]
        t.add_row(f"{k} p50/p95/p99", f"{f(p['p50'])}/{f(p['p95'])}/{f(p['p99'])}")
    m = s.get("messages", {})
    t.add_row("gossip bytes per message", f(s.get("gossip_bytes_mean")))
    t.add_row("messages sent/received/rejected", f"{m.get('sent', 0)}/{m.get('received', 0)}/{m.get('rejected', 0)}")
    t.add_row("deadline misses", str(s.get("deadline_misses", 0)))
    t.add_row("realtime overruns / skipped ticks", f"{s.get('overruns', 0)} / {s.get('skipped_ticks', 0)}")
    rss = s.get("rss_mb") or {}
    agents = [v for k, v in rss.items() if k.startswith("agent")]
    if agents:
        t.add_row("peak RSS per agent, max", f"{max(agents):.0f} MB")
    buf = io.StringIO()
    Console(file=buf, width=100, color_system=None, highlight=False).print(t)
    return heading + "\n" + buf.getvalue().rstrip()
