"""One real-time run folder's numbers for RESULTS section 15 (the issue's 50-robot targets).

    PYTHONPATH=. python docs/results/scale50/summarize.py RUN_FOLDER

``swarm bench load``'s row of the run (:func:`swarm.experiments.bench_load.record`: coverage,
cycle percentiles, overruns, agent CPU per agent-tick after start-up and its parts, peak RSS),
plus what that row leaves out: the router's peak RSS and the agents' start-up CPU (mean).
"""

import json
import statistics
import sys
from pathlib import Path

from swarm.experiments.bench_load import _agents, record
from swarm.scenario import load_scenario

run = Path(sys.argv[1])
summary = json.loads((run / "summary.json").read_text())
summary["dt"] = load_scenario(run / "scenario.yaml").dt
row = record(run, summary, float("nan"))  # how busy the machine was is not known afterwards
row["router_rss_mb"] = summary["rss_mb"].get("router", float("nan"))
row["agent_startup_cpu_s"] = statistics.mean(a["cpu_s"] - a["cpu_run_s"] for a in _agents(run))
print(json.dumps({k: round(v, 3) if isinstance(v, float) else v for k, v in row.items()}, indent=1))
