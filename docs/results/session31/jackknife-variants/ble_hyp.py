"""ble-tracks replay with every hyperparameter refit's RBF length and model weights printed."""
import sys
from collections import Counter
import agents.estimator as E
from swarm.experiments import bench_real as br
from swarm.heap import keep_large_blocks
keep_large_blocks()
stats = Counter()
orig = E.RobotEstimator._apply
def _apply(self, ap, job):
    orig(self, ap, job)
    f = self.bayes.get(ap)
    if f is not None and job.hyper and job.start_n >= 60:
        rbf = f.hypers[0]
        mm = rbf.length <= 0.05
        stats[(mm, f.weights[0] >= 0.5)] += 1
E.RobotEstimator._apply = _apply
ds = br.datasets()["ble-tracks"]
args = ["replay", *map(str, ds.files), "--json"]
if ds.starts is not None:
    args += ["--truth", str(ds.starts)]
if ds.aps is not None:
    args += ["--aps", str(ds.aps)]
for s in ds.sets:
    args += ["--set", s]
import io, contextlib
from swarm.cli import main
buf = io.StringIO()
with contextlib.redirect_stdout(buf):
    main(args)
print("(rbf mm length, rbf weight >= 0.5): count", dict(stats))
