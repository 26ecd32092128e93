"""An offline run with CLAIM_MAX_VAR patched (RESULTS 13, session 15): python claimvar.py VAR SCENARIO OUT k=v..."""
import runpy, sys
import agents.core as core
core.CLAIM_MAX_VAR = float(sys.argv[1])
sys.argv = ["offline", *sys.argv[2:]]
runpy.run_module("swarm.experiments.offline", run_name="__main__")
