import sys
from swarm.experiments.bench_runs import drawn_truth, SCENARIOS
from swarm.scenario import load_scenario
print(" ".join(drawn_truth(load_scenario(SCENARIOS / f"paper_noise_{sys.argv[1]}db.yaml"), int(sys.argv[2]))).replace(", ", ","))
