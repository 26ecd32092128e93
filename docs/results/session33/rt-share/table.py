"""Per seed: real-time relative RMSE over lockstep's (0.715 / 1.403 / 0.507 / 1.124 / 0.703 m,
RESULTS 0 session 32), base (4 ms cap) against new (16 ms cap), from ab.sh's lines
"VARIANT SEED REP RMSE LAST10 OVERRUNS RELCOV AGENT_CPU_S"."""
import sys
from collections import defaultdict

LOCK = {1: 0.715, 2: 1.403, 3: 0.507, 4: 1.124, 5: 0.703}
for path in sys.argv[1:]:
    runs = defaultdict(list)
    for line in open(path):
        v, s, _, rmse, *_ = line.split()
        runs[(v.split("-")[-1], int(s))].append(float(rmse) / LOCK[int(s)])
    print(f"## {path}")
    print("| variant | " + " | ".join(f"seed {s}" for s in LOCK) + " | runs <= 1.1x | max |x - 1| |")
    print("|---|" + "---|" * (len(LOCK) + 2))
    for v in ("base", "new"):
        cells = [" / ".join(f"{r:.2f}" for r in runs[(v, s)]) or "-" for s in LOCK]
        allr = [r for s in LOCK for r in runs[(v, s)]]
        ok = sum(r <= 1.1 for r in allr)
        print(f"| {v} | " + " | ".join(cells) + f" | {ok}/{len(allr)} | {max(abs(r - 1) for r in allr):.2f} |")
