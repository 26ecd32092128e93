"""CPU per agent-tick by thread kind (the agents' ``cpu_threads_s``), mean over agents, for run folders.

    python docs/results/session15/scale50/threads.py RUN_FOLDER...

``_cpu_run`` is ``cpu_run_s`` (after start-up), ``_cpu_s_total`` is ``cpu_s`` (start-up included).
"""
import json, sys, glob, statistics
from collections import defaultdict
for run in sys.argv[1:]:
    acc = defaultdict(list)
    for f in glob.glob(run + "/logs/agent-*.stats.json"):
        a = json.load(open(f))
        ticks = a["ticks"] + a["skipped_ticks"]
        for k, v in a.get("cpu_threads_s", {}).items():
            acc[k].append(v * 1e3 / ticks)
        acc["_cpu_s_total"].append(a["cpu_s"] * 1e3 / ticks)
        acc["_cpu_run"].append(a["cpu_run_s"] * 1e3 / ticks)
    print(run, {k: round(statistics.mean(v), 3) for k, v in sorted(acc.items())})
