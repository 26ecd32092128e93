"""``swarm bench load``: the whole runtime in real time at N = 3, 10, 25 and 50 robots on this machine.

Each trial is one ``swarm run ... --set clock=realtime`` alone on the machine (a load test shares
the cores with nothing of ours). From its run folder: the agents' cycle p50/p99, overruns and
skipped ticks as a share of ticks, coverage, accuracy, CPU per agent per tick (the whole process,
start-up excluded, and the main thread's parts), peak RSS per agent, start-up (launch to every
agent alive), messages per second; and, from ``psutil``, how busy the machine's cores were.
At 10 and 25 robots both topologies run, which is what the topology threshold rests on. Each row also
gives the relative RMSE of the same scenario and seed run in lockstep (in-process), so the cost of
real time in accuracy shows beside its latency, and beside it the range of lockstep runs whose
paths differ by a few millimetres (:data:`PATH_PERTURBATIONS`): real time's command timing moves
the paths by 1-13 mm, and on some seeds lockstep's own answer moves more than 10 % with that.
"""

from __future__ import annotations

import json
import statistics
import time
from pathlib import Path
from typing import Any

import psutil

from swarm.experiments import bench_report as rep
from swarm.experiments.bench_runs import SCENARIOS, run_trial
from swarm.scenario import Scenario, load_scenario

# (label, scenario file, overrides): 30 Hz up to 10 robots, 10 Hz for the big swarms (the issue's)
CASES: list[tuple[str, str, list[str]]] = [
    ("3 @ 30 Hz", "paper_3robots", []),
    ("10 @ 30 Hz, peer mesh", "scale_6x5_10robots", ["network.mode=peer"]),
    ("10 @ 30 Hz, router", "scale_6x5_10robots", ["network.mode=client"]),
    ("25 @ 10 Hz, router", "scale_10x10_50robots", ["robots.count=25", "network.mode=client"]),
    ("25 @ 10 Hz, peer mesh", "scale_10x10_50robots", ["robots.count=25", "network.mode=peer"]),
    ("50 @ 10 Hz", "scale_10x10_50robots", []),
]


# Lockstep runs beside the plain one: ``robots.max_speed`` scaled by these factors, every random
# draw unchanged. Over a 300-tick path that moves each robot by 1-4 mm, no more than real
# time's command timing does (1-13 mm, RESULTS 0, session 31), so the range says how far lockstep's
# own answer moves with paths that close (paper seed 2: 1.39-1.70 m about a plain 1.40 m).
PATH_PERTURBATIONS = (0.999, 0.9995, 1.0005, 1.001)
RT_TARGET = 1.1  # issue #22: real time within 1.1x lockstep's relative RMSE
# ... at 3 and 10 robots (the sizes); a 50-robot lockstep run is long and runs once
PERTURB_MAX_ROBOTS = 10


def _busy(before: Any, after: Any) -> float:
    """Share of the machine's CPU time that was busy between two ``psutil.cpu_times()``."""
    idle = (after.idle + getattr(after, "iowait", 0.0)) - (before.idle + getattr(before, "iowait", 0.0))
    total = sum(after) - sum(before)
    return 1.0 - idle / total if total > 0 else float("nan")


def _agents(run: Path) -> list[dict[str, Any]]:
    return [json.loads(f.read_text()) for f in sorted((run / "logs").glob("agent-*.stats.json"))]


def record(run: Path, summary: dict[str, Any], busy: float) -> dict[str, Any]:
    """One trial's row, from its run folder."""
    agents = _agents(run)
    ticks, n = summary["ticks"], summary["robots"]
    world = json.loads((run / "logs" / "world.stats.json").read_text())
    per_tick = [a["cpu_run_s"] * 1e3 / max(1, a["ticks"] + a["skipped_ticks"]) for a in agents]
    parts: dict[str, float] = {}
    for a in agents:
        done = max(1, a["ticks"])
        for k, v in a.get("cpu_parts_ms", {}).items():
            parts[k] = parts.get(k, 0.0) + v / done / len(agents)
    rss = [v for k, v in summary["rss_mb"].items() if k.startswith("agent")]
    return {
        "robots": n, "rate_hz": round(1.0 / (summary.get("dt", 0.0) or 1.0), 1),
        "cycle_p50_ms": summary["cycle_ms"]["p50"], "cycle_p99_ms": summary["cycle_ms"]["p99"],
        "overruns_pct": 100.0 * summary["overruns"] / ticks,
        "skipped_pct": 100.0 * summary["skipped_ticks"] / (ticks * n),
        "coverage": summary["rel_coverage"], "rel_rmse_m": summary["rel_rmse_m"],
        "ticks_completed": summary["ticks_completed"],
        "agent_cpu_ms_per_tick": statistics.mean(per_tick),
        "agent_refit_ms_per_tick": statistics.mean(a["refit_cpu_ms_total"] / ticks for a in agents),
        **{f"main_{k}_ms": v for k, v in sorted(parts.items())},
        "agent_rss_mb_max": max(rss), "logger_rss_mb": summary["rss_mb"].get("logger", float("nan")),
        "startup_s": summary.get("startup_s", float("nan")),
        "msgs_per_s": summary["messages"]["sent"] / max(world.get("wall_s", 0.0), 1e-9),
        "machine_busy_pct": 100.0 * busy, "wall_s": summary["wall_s"],
    }


def _lockstep_rmse(sc: Scenario, out: Path) -> float:
    """The relative RMSE of the same scenario and seed in lockstep (in-process; reused if done)."""
    done = out / "summary.json"
    if not done.exists():
        from swarm.experiments.offline import run_folder

        run_folder(sc.model_copy(update={"clock": "lockstep"}), out)
    return float(json.loads(done.read_text())["rel_rmse_m"])


def perturbed(sc: Scenario, factor: float) -> Scenario:
    """``sc`` with ``robots.max_speed`` scaled by ``factor`` (:data:`PATH_PERTURBATIONS`)."""
    return sc.model_copy(update={"robots": sc.robots.model_copy(update={"max_speed": sc.robots.max_speed * factor})})


def lockstep_record(sc: Scenario, out: Path, rt_rmse: float) -> dict[str, Any]:
    """The lockstep run of ``sc`` into ``out`` and the perturbed ones beside it (``out``-p<factor>),
    and real time's relative RMSE ``rt_rmse`` over the plain one and over the perturbed runs'
    mean (the plain run included). Above PERTURB_MAX_ROBOTS robots only the plain run."""
    base = _lockstep_rmse(sc, out)
    factors = PATH_PERTURBATIONS if sc.robots.count <= PERTURB_MAX_ROBOTS else ()
    runs = [_lockstep_rmse(perturbed(sc, f), out.with_name(f"{out.name}-p{f}")) for f in factors]
    mean = statistics.mean([base, *runs])
    return {"lockstep_rel_rmse_m": base, "lockstep_perturbed_m": runs, "x_lockstep": rt_rmse / base,
            "x_lockstep_perturbed": rt_rmse / mean}


def _case_name(name: str, sets: list[str], seed: int) -> str:
    """A trial's folder name: the scenario, its overrides and the seed."""
    return f"{name}{'-' + '-'.join(sets) if sets else ''}-s{seed}".replace("=", "_")


def _lockstep_name(name: str, sets: list[str], seed: int) -> str:
    """The lockstep folder of a case: the topology (``network.*``) plays no part in lockstep."""
    return _case_name(name, [s for s in sets if not s.startswith("network.")], seed)


def run(out: Path, seeds: list[int], scenarios: list[str] | None = None) -> dict[str, list[dict[str, Any]]]:
    """Every case (or those of the named ``scenarios``) for every seed."""
    res: dict[str, list[dict[str, Any]]] = {}
    t0 = time.monotonic()
    for label, name, sets in CASES:
        if scenarios is not None and name not in scenarios:
            continue
        for seed in seeds:
            folder = out / "runs" / _case_name(name, sets, seed)
            before = psutil.cpu_times()
            summary = run_trial(SCENARIOS / f"{name}.yaml", folder, ["clock=realtime", f"seed={seed}", *sets])
            busy = _busy(before, psutil.cpu_times())
            sc = load_scenario(folder / "scenario.yaml")
            summary["dt"] = sc.dt
            rec = record(folder, summary, busy)
            rec |= lockstep_record(sc, out / "lockstep" / _lockstep_name(name, sets, seed), rec["rel_rmse_m"])
            res.setdefault(label, []).append(rec)
            print(f"  {label:<24} seed {seed} done at {time.monotonic() - t0:7.1f} s", flush=True)
    return res


COLUMNS = [("cycle p50 / p99 ms", lambda r: f"{r['cycle_p50_ms']:.1f} / {r['cycle_p99_ms']:.1f}"),
           ("overruns %", lambda r: f"{r['overruns_pct']:.1f}"), ("skipped %", lambda r: f"{r['skipped_pct']:.1f}"),
           ("coverage", lambda r: f"{r['coverage']:.3f}"),
           ("rel. RMSE m (lockstep)", lambda r: f"{r['rel_rmse_m']:.2f} ({r['lockstep_rel_rmse_m']:.2f})"),
           ("x lockstep", lambda r: f"{r['x_lockstep']:.3f}"),
           ("lockstep, paths mm apart", lambda r: "{:.2f}-{:.2f}".format(*_span(r))),
           ("x their mean", lambda r: f"{r['x_lockstep_perturbed']:.3f}"),
           ("agent CPU ms/tick", lambda r: f"{r['agent_cpu_ms_per_tick']:.2f}"),
           ("of which refits", lambda r: f"{r['agent_refit_ms_per_tick']:.2f}"),
           ("agent RSS MB (max)", lambda r: f"{r['agent_rss_mb_max']:.0f}"),
           ("start-up s", lambda r: f"{r['startup_s']:.1f}"), ("msgs/s", lambda r: f"{r['msgs_per_s']:.0f}"),
           ("machine busy %", lambda r: f"{r['machine_busy_pct']:.0f}")]


def _span(r: dict[str, Any]) -> tuple[float, float]:
    """The lowest and highest lockstep relative RMSE, plain and perturbed."""
    v = [r["lockstep_rel_rmse_m"], *r["lockstep_perturbed_m"]]
    return min(v), max(v)


PARTS = ["receive", "gossip_in", "sense", "finish", "publish"]


def report(res: dict[str, list[dict[str, Any]]], out: Path, header: str) -> None:
    rows = []
    for label, recs in res.items():
        for r in recs:
            rows.append([label, *(f(r) for _, f in COLUMNS)])
    text = header + "\n\n" + rep.table(["robots", *(c for c, _ in COLUMNS)], rows)
    prow = [[label, *(f"{recs[0].get(f'main_{p}_ms', float('nan')):.3f}" for p in PARTS)]
            for label, recs in res.items()]
    text += ("\n\nThe agents' main thread, CPU ms per estimated tick by part (mean over agents; "
             "`receive` is pulling and validating messages, `finish` is Eq. 11 and the estimate):\n\n"
             + rep.table(["robots", *PARTS], prow))
    arow = [[label, f"{sum(r['x_lockstep'] <= RT_TARGET for r in recs)}/{len(recs)}",
             f"{statistics.mean(r['x_lockstep'] for r in recs):.3f}",
             f"{sum(r['x_lockstep_perturbed'] <= RT_TARGET for r in recs)}/{len(recs)}",
             f"{statistics.mean(r['x_lockstep_perturbed'] for r in recs):.3f}"] for label, recs in res.items()]
    text += (f"\n\nReal time's relative RMSE over lockstep's (seeds within {RT_TARGET}x, mean ratio), over the "
             "plain lockstep run and over the mean of it and the runs with paths a few mm apart:\n\n"
             + rep.table(["robots", "<= plain", "mean x plain", "<= perturbed mean", "mean x perturbed"], arow))
    rep.write(out, "load", text, res)
    plot(res, out)


def plot(res: dict[str, list[dict[str, Any]]], out: Path) -> None:
    plt = rep._plt()
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.6))
    labels = list(res)
    x = range(len(labels))
    a.bar([i - 0.2 for i in x], [res[k][0]["cycle_p50_ms"] for k in labels], 0.4, label="p50")
    a.bar([i + 0.2 for i in x], [res[k][0]["cycle_p99_ms"] for k in labels], 0.4, label="p99")
    a.set_ylabel("agent cycle (ms)")
    a.set_xticks(list(x), labels, rotation=20, fontsize=7)
    a.legend()
    b.bar(list(x), [res[k][0]["coverage"] for k in labels], color="tab:green")
    b.axhline(0.97, ls="--", c="k", lw=0.8)
    b.set_ylabel("coverage")
    b.set_ylim(0, 1.05)
    b.set_xticks(list(x), labels, rotation=20, fontsize=7)
    rep._save(plt, fig, out / "load.png")
