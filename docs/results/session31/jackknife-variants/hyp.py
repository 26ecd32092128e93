import sys
from pathlib import Path
import agents.estimator as E
from swarm.experiments.offline import run_folder
from swarm.scenario import load_scenario
from swarm.heap import keep_large_blocks
keep_large_blocks()
orig = E.RobotEstimator._apply
def _apply(self, ap, job):
    orig(self, ap, job)
    f = self.bayes.get(ap)
    if f is not None and job.hyper:
        hs = ' '.join(f"len={h.length:.3f} sd={h.signal_var**0.5:.2f} sn={h.noise_var**0.5:.2f}" for h in f.hypers)
        print(self._seed % 1000, job.start_n, hs, 'w=', tuple(round(w, 2) for w in f.weights), 'verdict', self.room_verdict(ap), flush=True)
E.RobotEstimator._apply = _apply
sc = load_scenario(Path(sys.argv[1]), [f"seed={sys.argv[2]}"])
run_folder(sc, Path(sys.argv[3]))
