"""offline run with JACK_SCALE set: jk.py SCALE SCENARIO OUT KEY=VAL..."""
import sys
from pathlib import Path
import agents.estimator as E
E.JACK_SCALE = float(sys.argv[1])
from swarm.experiments.offline import run_folder
from swarm.heap import keep_large_blocks
from swarm.scenario import load_scenario
keep_large_blocks()
run_folder(load_scenario(sys.argv[2], sys.argv[4:]), Path(sys.argv[3]))
