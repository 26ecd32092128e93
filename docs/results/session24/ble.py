import glob
import json
import statistics
import sys

sys.path.insert(0, str(__import__("pathlib").Path(__file__).parent))
from pathlib import Path

import numpy as np
import patch

from swarm.experiments.replay import ap_errors, radius95, rel_errors, replay, replay_scenario, scores
from swarm.recordings import read_aps, read_starts
from swarm.scenario import parse_scenario

variant = sys.argv[1]
patch.apply(variant)
D = Path("tests/data/ble-tracks")
sc = parse_scenario("name: replay", ["dt=0.2", "arena.x=[0,18]", "arena.y=[0,18]"])
sc = replay_scenario(sorted(Path(p) for p in glob.glob(str(D / "tracks/*.csv"))), sc)
starts, aps = read_starts(D / "starts.csv"), read_aps(D / "aps.csv")
res = replay(sc)
s = scores(res, starts, aps)
for name, rows in (("ap", ap_errors(res, starts, aps)), ("rel", rel_errors(res, starts))):
    radius = statistics.median(radius95(c) for *_, c in rows)
    s[name + "_radius_over_error"] = radius / statistics.median(float(np.linalg.norm(e)) for *_, e, _ in rows)
print(json.dumps({"variant": variant} | s), flush=True)
