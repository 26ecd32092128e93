"""Agent CPU per tick by part, two checkouts interleaved 3 times: python compare.py OLD_DIR NEW_DIR
(OLD_DIR: a checkout of the commit before the msgspec codec, NEW_DIR: after it)."""
import json
import statistics
import subprocess
import sys

code = {"pydantic": sys.argv[1], "msgspec": sys.argv[2]}
snippet = ("import json; from swarm.experiments.bench_parts import bench_parts; "
           "print(json.dumps(bench_parts(repeat=15)))")
res = {k: [] for k in code}
for r in range(3):
    for k, path in code.items():
        out = subprocess.run([sys.executable, "-c", snippet], capture_output=True, text=True,
                             env={"PYTHONPATH": path, "PATH": "/usr/bin"}, cwd=path)
        res[k].append(json.loads(out.stdout.strip().splitlines()[-1]))
        print(r, k, "done", flush=True)
json.dump(res, open("results.json", "w"))
parts = ["decode_ms", "gossip_in_ms", "encode_ms", "finish_ms", "sense_ms", "cycle_ms"]
print("| N | " + " | ".join(f"{p} pydantic | {p} msgspec" for p in parts) + " |")
for n in res["pydantic"][0]:
    row = [n]
    for p in parts:
        for k in code:
            row.append(f"{statistics.median(x[n][p] for x in res[k]):.3f}")
    print("| " + " | ".join(row) + " |")
