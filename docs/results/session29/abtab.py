import json, sys, glob, os
keys = ["agent_cpu_ms_per_tick", "overruns_pct", "skipped_pct", "coverage", "rel_rmse_m", "cycle_p99_ms", "main_finish_ms", "main_receive_ms", "main_gossip_in_ms", "main_sense_ms", "main_publish_ms", "agent_refit_ms_per_tick", "agent_rss_mb_max", "logger_rss_mb"]
rows = []
for f in sorted([p for p in glob.glob(sys.argv[1] + "/*.json") if not p.endswith(".processes.json")], key=lambda p: (int(p.split("-s")[-1].split(".")[0]), p)):
    try: d = json.load(open(f))
    except Exception: continue
    rows.append((os.path.basename(f)[:-5], d))
print("| run | " + " | ".join(k.replace("_ms_per_tick","").replace("agent_","") for k in keys) + " |")
for n, d in rows:
    print(f"| {n} | " + " | ".join(f"{d.get(k, float('nan')):.3f}" for k in keys) + " |")
