"""An offline run with the jackknife inflation off (JACK_SCALE = 0), RESULTS section 0, session 15:

    .venv/bin/python docs/results/session15/noise-nojack/nojack.py scenarios/paper_noise_4db.yaml OUT seed=S
"""
import runpy, sys
import agents.estimator as est
est.JACK_SCALE = 0.0
sys.argv = ["offline", *sys.argv[1:]]
runpy.run_module("swarm.experiments.offline", run_name="__main__")
