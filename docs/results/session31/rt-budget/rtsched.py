"""Lockstep runs with the real-time refit schedule (inline jobs): which part of real time costs accuracy."""
import sys, json
from pathlib import Path
import agents.core as core
from swarm.experiments.offline import run_folder
from swarm.scenario import load_scenario
from swarm.heap import keep_large_blocks
keep_large_blocks()
scen, seed, budget, out = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), Path(sys.argv[4])
share = len(sys.argv) > 5 and sys.argv[5] == 'share'
orig = core.AgentCore.__init__
def init(self, *a, **k):
    orig(self, *a, **k)
    import os
    self.estimator.deterministic = False
    from agents.realtime import Budgets
    b = Budgets.for_machine(self.sc.robots.count, 1.0 / self.sc.dt, 2)
    self.estimator.refit_budget_ms = budget if budget > 0 else b.refit_ms_per_sample * float(os.environ.get("BMUL", "1"))
    self.estimator.first_fit_spread = int(os.environ.get("SPREAD", b.first_fit_spread))
    import os
    if os.environ.get("GOSSIP_EVERY"):
        self.gossip_every = int(os.environ["GOSSIP_EVERY"])
    if not share:
        self.estimator.update_share = lambda ap: 1.0
core.AgentCore.__init__ = init
sc = load_scenario(Path(scen), [f"seed={seed}"])
import os
import agents.estimator as E
if os.environ.get("HSHARE"): E.REALTIME_HYPER_SHARE = float(os.environ["HSHARE"])
if os.environ.get("HGROW"): E.REALTIME_HYPER_GROWTH = float(os.environ["HGROW"])
_close = E.RobotEstimator.close
def close(self):
    if os.environ.get("ACCT"):
        for ap in self.ap_ids:
            print(self._seed % 1000, ap, 'n', self.samples, 'hyper spent %.0f' % self._hyper_spent.get(ap, 0), 'last %.0f' % self._hyper_last.get(ap, 0),
                  'post spent %.0f' % self._post_spent.get(ap, 0), 'last %.0f' % self._post_last.get(ap, 0), 'hyper_n', self._hyper_n.get(ap), 'refits', self.refits,
                  'budget %.0f' % (self.refit_budget_ms * self.samples))
    _close(self)
E.RobotEstimator.close = close
import os
if os.environ.get("LAG_SLOW"):
    # model the worker's wall time: a job is done LAG_SLOW x its CPU later (in samples at dt)
    slow = float(os.environ["LAG_SLOW"])
    class _Lagged:
        def __init__(self, est, value, ready_at):
            self.est, self.value, self.ready_at = est, value, ready_at
        def done(self):
            return self.est.samples >= self.ready_at
        def result(self):
            return self.value
    _run_async = E.RobotEstimator.run_async
    def run_async(self, fn, *args):
        fut = _run_async(self, fn, *args)
        if fn is not E._timed:
            return fut
        value = fut.result()
        lag = max(1, int(round(value[1] * slow / (1000.0 * sc.dt))))
        return _Lagged(self, value, self.samples + lag)
    E.RobotEstimator.run_async = run_async
r = run_folder(sc, out)
s = json.load(open(out / "summary.json"))
print(out.name, round(s['rel_rmse_m'], 3), round(s['rel_rmse_final_m'], 3), round(s['rel_coverage95'], 3), round(s['ap_coverage95'], 3))
