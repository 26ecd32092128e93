"""The agent's own part of the run's recording, in its own frame, at a low rate (``swarm run``
merges the parts into ``recording.rrd``): with the Bayesian model the AP posterior on its finest
grid level and the level windows; otherwise the GP posterior-mean map and the HGP windows."""

from __future__ import annotations

import numpy as np
import rerun as rr

from agents.core import AgentCore
from agents.estimation.ap_posterior import ApPosterior
from swarm.recording import ellipse95, open_recording


class AgentViz:
    def __init__(self, robot: str, path: str, recording_id: str, viewer_url: str | None = None) -> None:
        self.robot = robot
        # the logger's part carries the blueprint; an agent's adds its maps to the same recording
        self.rec = open_recording(path, recording_id, viewer_url=viewer_url, with_blueprint=False)

    def log(self, tick: int, core: AgentCore) -> None:
        self.rec.set_time("tick", sequence=tick)
        base = f"agents/{self.robot}"
        for ap, fix in core.fixes.items():
            if fix.ready and fix.posterior is not None:
                self._log_posterior(f"{base}/{ap}", fix.posterior, core.estimator.positions(ap))
                continue
            if not fix.ready or fix.search is None:
                continue
            gp = core.estimator.gps[ap]
            lv = fix.search.levels[0]
            half = lv.half_window
            xs = np.linspace(lv.center[0] - half, lv.center[0] + half, 60)
            ys = np.linspace(lv.center[1] - half, lv.center[1] + half, 60)
            mu = gp.mean_grid(xs, ys)
            norm = (mu - mu.min()) / max(float(np.ptp(mu)), 1e-9)
            img = (255 * norm[::-1]).astype(np.uint8)  # image rows go down: flip y
            self.rec.log(f"{base}/{ap}/map", rr.Image(img))
            boxes = [lvl for lvl in fix.search.levels]
            self.rec.log(f"{base}/{ap}/hgp", rr.Boxes2D(
                centers=[b.center for b in boxes], half_sizes=[(b.half_window, b.half_window) for b in boxes],
                labels=[f"L{i + 1}" for i in range(len(boxes))]))
            self.rec.log(f"{base}/{ap}/estimate", rr.Points2D([(fix.x, fix.y)], radii=[0.03]))
            self.rec.log(f"{base}/{ap}/samples", rr.Points2D(gp.X, radii=[0.01]))

    def _log_posterior(self, path: str, post: ApPosterior, X: np.ndarray) -> None:
        lv = post.levels[-1]
        w = lv.weights / max(float(lv.weights.max()), 1e-300)
        self.rec.log(f"{path}/posterior", rr.Image((255 * w[::-1]).astype(np.uint8)))
        self.rec.log(f"{path}/levels", rr.Boxes2D(
            centers=[(0.5 * (L.xs[0] + L.xs[-1]), 0.5 * (L.ys[0] + L.ys[-1])) for L in post.levels],
            half_sizes=[(0.5 * (L.xs[-1] - L.xs[0]), 0.5 * (L.ys[-1] - L.ys[0])) for L in post.levels],
            labels=[f"L{i + 1}" for i in range(len(post.levels))]))
        self.rec.log(f"{path}/estimate", rr.Points2D([tuple(post.mean)], radii=[0.03]))
        self.rec.log(f"{path}/ellipse", rr.LineStrips2D([ellipse95(np.zeros(3), tuple(post.mean), post.cov)]))
        self.rec.log(f"{path}/samples", rr.Points2D(X, radii=[0.01]))

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()
