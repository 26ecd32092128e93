"""``swarm bench ros2``: what publishing every estimate as ROS 2 topics costs an agent.

10 robots (``scenarios/scale_6x5_10robots.yaml``), 300 ticks, lockstep through ``swarm run``
(every tick estimated by every agent, so CPU per tick compares like with like), with
``ros2.enabled`` off and on, the two interleaved trial by trial (this machine is shared and
noisy: a drift in its load hits both alike). Per trial, from the agents' own stats files: CPU per
agent-tick after start-up (``cpu_run_s`` / ticks, mean over agents), the main thread's share spent
building, serializing (CDR) and putting the ROS 2 messages (``cpu_parts_ms.ros2``), and the ROS 2
messages sent per agent-tick. The estimates are the same either way (checked: ``estimates.csv``
equal byte for byte).
"""

from __future__ import annotations

import json
import statistics
import time
from pathlib import Path
from typing import Any

from swarm.experiments import bench_report as rep
from swarm.experiments.bench_runs import SCENARIOS, run_trial

SCENARIO = "scale_6x5_10robots"
VARIANTS = {"ros2 off": ["ros2.enabled=false"], "ros2 on": ["ros2.enabled=true"]}
TARGET_GROWTH_PCT = 10.0


def _agents(run: Path) -> list[dict[str, Any]]:
    return [json.loads(f.read_text()) for f in sorted((run / "logs").glob("agent-*.stats.json"))]


def record(run: Path) -> dict[str, float]:
    agents = _agents(run)
    done = [max(1, a["ticks"]) for a in agents]
    return {
        "agent_cpu_ms_per_tick": statistics.mean(a["cpu_run_s"] * 1e3 / d for a, d in zip(agents, done, strict=True)),
        "ros2_ms_per_tick": statistics.mean(a.get("cpu_parts_ms", {}).get("ros2", 0.0) / d
                                            for a, d in zip(agents, done, strict=True)),
        "ros2_msgs_per_tick": statistics.mean(a.get("ros2_sent", 0) / d for a, d in zip(agents, done, strict=True)),
    }


def run(out: Path, seeds: list[int]) -> dict[str, list[dict[str, float]]]:
    res: dict[str, list[dict[str, float]]] = {v: [] for v in VARIANTS}
    t0 = time.monotonic()
    for seed in seeds:
        folders = {}
        for label, sets in VARIANTS.items():
            folder = out / "runs" / f"{label.replace(' ', '_')}-s{seed}"
            run_trial(SCENARIOS / f"{SCENARIO}.yaml", folder, [f"seed={seed}", "ticks=300", *sets])
            res[label].append(record(folder))
            folders[label] = folder
            print(f"  {label:<9} seed {seed} done at {time.monotonic() - t0:7.1f} s", flush=True)
        same = all((folders["ros2 off"] / f).read_bytes() == (folders["ros2 on"] / f).read_bytes()
                   for f in ("estimates.csv", "ap_estimates.csv"))
        res["ros2 on"][-1]["same_estimates"] = float(same)
    return res


def report(res: dict[str, list[dict[str, float]]], out: Path, header: str) -> None:
    off, on = res["ros2 off"], res["ros2 on"]
    rows = []
    for k, (a, b) in enumerate(zip(off, on, strict=True)):
        growth = 100.0 * (b["agent_cpu_ms_per_tick"] / a["agent_cpu_ms_per_tick"] - 1.0)
        rows.append([f"trial {k + 1}", f"{a['agent_cpu_ms_per_tick']:.3f}", f"{b['agent_cpu_ms_per_tick']:.3f}",
                     f"{growth:+.1f}", f"{b['ros2_ms_per_tick']:.3f}", f"{b['ros2_msgs_per_tick']:.1f}",
                     "yes" if b.get("same_estimates") else "NO"])
    m_off = statistics.mean(r["agent_cpu_ms_per_tick"] for r in off)
    m_on = statistics.mean(r["agent_cpu_ms_per_tick"] for r in on)
    m_part = statistics.mean(r["ros2_ms_per_tick"] for r in on)
    rows.append(["mean", f"{m_off:.3f}", f"{m_on:.3f}", f"{100.0 * (m_on / m_off - 1.0):+.1f}", f"{m_part:.3f}",
                 f"{statistics.mean(r['ros2_msgs_per_tick'] for r in on):.1f}", ""])
    text = (header + "\n\n" + rep.table(
        ["", "agent CPU ms/tick, off", "on", "growth %", "of which ROS 2 (main thread) ms/tick",
         "ROS 2 msgs per agent-tick", "same estimates"], rows)
        + f"\n\nTarget: growth <= {TARGET_GROWTH_PCT:.0f} %. The whole-process difference is noisy (refits run "
          "in a worker thread and this machine is shared); the main thread's own `ros2` part is the direct "
          f"measurement: {m_part:.3f} ms of {m_off:.3f} ms, {100.0 * m_part / m_off:.1f} %.")
    rep.write(out, "ros2", text, res)
