"""Real time over lockstep, relative RMSE per seed, from a `swarm bench load` output folder."""
import glob
import json
import os
import sys

root = sys.argv[1] if len(sys.argv) > 1 else os.path.dirname(__file__)
cases = {"paper_3robots": "3 @ 30 Hz", "scale_6x5_10robots-network.mode_peer": "10 @ 30 Hz, peer mesh",
         "scale_6x5_10robots-network.mode_client": "10 @ 30 Hz, router"}
print("| case | seed 1 | 2 | 3 | 4 | 5 | seeds <= 1.1x | mean |")
print("|---|---|---|---|---|---|---|---|")
for key, label in cases.items():
    if not os.path.exists(f"{root}/runs/{key}-s1"): continue
    r = []
    for s in range(1, 6):
        rt = json.load(open(f"{root}/runs/{key}-s{s}/summary.json"))["rel_rmse_m"]
        ls = json.load(open(f"{root}/lockstep/{key}-s{s}/summary.json"))["rel_rmse_m"]
        r.append(rt / ls)
    print(f"| {label} | " + " | ".join(f"{v:.3f}" for v in r) + f" | {sum(v <= 1.1 for v in r)}/5 | {sum(r) / 5:.3f} |")
