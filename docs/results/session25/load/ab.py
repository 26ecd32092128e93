import json, sys
from pathlib import Path
from swarm.experiments import bench_load as bl
import agents
out = Path(sys.argv[1])
res = bl.run(out, [1], ["paper_3robots"])
r = res["3 @ 30 Hz"][0]
print(agents.__file__, {k: round(v, 3) for k, v in r.items() if isinstance(v, float) and any(s in k for s in ("cpu", "refit", "skipped", "rmse", "busy", "startup", "main_"))}, flush=True)
