"""Time one posterior update (fit_bayes, no hyperparameter refit) at M samples; dump its result."""
import sys, time, pickle, cProfile, pstats
import numpy as np
from threadpoolctl import threadpool_limits
from swarm.experiments.bench_parts import _state
M = int(sys.argv[1]); out = sys.argv[2]
import os
if os.environ.get("HEAP"):
    from swarm.heap import keep_large_blocks; print("heap", keep_large_blocks())
with threadpool_limits(1):
    base, _, _ = _state(M)
    est = base.estimator
    ap = est.ap_ids[0]
    fn, args = est._job(ap, est.gps[ap], est.samples, False)
    res = fn(*args)
    ts = []
    for _ in range(15):
        t = time.thread_time(); fn(*args); ts.append((time.thread_time() - t) * 1e3)
    print("post update ms min/med", round(min(ts), 2), round(sorted(ts)[7], 2), "weights", res.weights)
    pickle.dump((res.posterior.mean, res.posterior.cov, res.posterior.beta.mean, res.posterior.own_beta.cov), open(out, "wb"))
    if len(sys.argv) > 3:
        pr = cProfile.Profile(time.thread_time); pr.enable()
        for _ in range(5): fn(*args)
        pr.disable()
        pstats.Stats(pr).sort_stats("tottime").print_stats(25)
