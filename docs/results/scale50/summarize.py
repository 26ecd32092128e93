"""One line set per real-time run folder: the issue's 50-robot numbers (section 15 of RESULTS).

    python docs/results/scale50/summarize.py RUN_FOLDER

coverage, relative RMSE, cycle percentiles, overruns and skipped agent-ticks from summary.json;
agent CPU per agent-tick after start-up (cpu_run_s over ticks + skipped ticks, mean over agents),
refit worker CPU per tick and the main thread's parts per estimated tick from the agents' stats
files; peak RSS per process (ru_maxrss).
"""

import glob
import json
import statistics as st
import sys

d = sys.argv[1]
s = json.load(open(d + "/summary.json"))
A = [json.load(open(f)) for f in sorted(glob.glob(d + "/logs/agent-*.stats.json"))]
print("coverage", round(s["rel_coverage"], 3), "rmse", round(s["rel_rmse_m"], 3),
      "cycle", {k: round(v) for k, v in s["cycle_ms"].items()},
      "overruns", s["overruns"], "skipped", s["skipped_ticks"])
per_tick = [a["cpu_run_s"] * 1e3 / max(1, a["ticks"] + a["skipped_ticks"]) for a in A]
print("cpu_run ms/tick", round(st.mean(per_tick), 3),
      "refit", round(st.mean(a["refit_cpu_ms_total"] / s["ticks"] for a in A), 3),
      "startup cpu s", round(st.mean(a["cpu_s"] - a["cpu_run_s"] for a in A), 3))
parts: dict[str, float] = {}
for a in A:
    for k, v in a.get("cpu_parts_ms", {}).items():
        parts[k] = parts.get(k, 0) + v / max(1, a["ticks"]) / len(A)
print({k: round(v, 3) for k, v in parts.items()})
r = s["rss_mb"]
print("rss agent max", max(v for k, v in r.items() if k.startswith("agent")),
      {k: v for k, v in r.items() if not k.startswith("agent")})
print("startup_s", s.get("startup_s"),
      "cpu", {k: round(v, 1) for k, v in s["cpu_s"].items() if not k.startswith("agent")})
