"""What the run's rerun recording shows, as functions of plain values (no zenoh here).

Entities: ``world/arena``, ``world/ap/<id>`` (truth), ``world/robots/<r>/{pose,path}`` (truth),
``world/robots/<r>/ap_estimate/<ap>`` and ``world/robots/<obs>/sees/<tgt>`` (estimates drawn in the
world frame through the observer's true start pose, for review only, each with its 95 % ellipse
under ``.../ellipse``), ``metrics/rel_error/<o>-<t>``,
``metrics/ap_error/<r>``, ``timing/{hgp_ms,cycle_ms}/<r>``, ``events``. Agents add
``agents/<r>/map`` (GP posterior mean image) and ``agents/<r>/hgp`` (level windows) in their own
frame to their own part file, merged into ``recording.rrd`` at the end of a run.
"""

from __future__ import annotations

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from swarm.frames import frame_to_world

COLORS = [(230, 25, 75), (60, 180, 75), (0, 130, 200), (245, 130, 48), (145, 30, 180),
          (70, 240, 240), (240, 50, 230), (210, 245, 60), (250, 190, 212), (0, 128, 128)]


def color(i: int) -> tuple[int, int, int]:
    return COLORS[i % len(COLORS)]


def blueprint() -> rrb.Blueprint:
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(rrb.Spatial2DView(name="World (truth vs estimates)", origin="world"),
                         rrb.TextLogView(name="Events", origin="events"), row_shares=[4, 1]),
            rrb.Vertical(
                rrb.TimeSeriesView(name="Relative error (m)", origin="metrics/rel_error"),
                rrb.TimeSeriesView(name="AP error (m)", origin="metrics/ap_error"),
                rrb.TimeSeriesView(name="HGP ms", origin="timing/hgp_ms"),
                rrb.TimeSeriesView(name="Cycle ms", origin="timing/cycle_ms"),
            ),
            rrb.Vertical(rrb.Spatial2DView(name="Agent maps (own frames)", origin="agents")),
            column_shares=[3, 2, 2],
        ),
        # open on the newest tick (the whole run when reviewing a file), not on tick 0
        rrb.TimePanel(timeline="tick", play_state="following", state="collapsed"),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
    )


def open_recording(path: str, recording_id: str, app: str = "swarm") -> rr.RecordingStream:
    rec = rr.RecordingStream(app, recording_id=recording_id)
    rec.save(path, default_blueprint=blueprint())
    return rec


def log_static_world(rec: rr.RecordingStream, arena: tuple[tuple[float, float], tuple[float, float]],
                     aps: dict[str, tuple[float, float]]) -> None:
    (x0, x1), (y0, y1) = arena
    rec.log("world/arena", rr.LineStrips2D([[(x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0)]],
                                           colors=[(200, 200, 200)]), static=True)
    for name, (x, y) in aps.items():
        rec.log(f"world/ap/{name}", rr.Points2D([(x, y)], radii=[0.04], colors=[(255, 215, 0)],
                                                labels=[name]), static=True)


ELLIPSE_POINTS = 33  # 32 segments: smooth at any zoom that matters


def ellipses95(start: np.ndarray, centers: np.ndarray, covs: np.ndarray) -> np.ndarray:
    """The 95 % ellipses of estimates ``centers`` (k, 2) with covariances ``covs`` (k, 2, 2), both
    in the robot's own frame, as closed polylines in the world frame: (k, ELLIPSE_POINTS, 2)."""
    from swarm.evaluation import CHI2_95_2D

    covs = 0.5 * (covs + np.swapaxes(covs, 1, 2))
    vals, vecs = np.linalg.eigh(covs)
    axes = vecs * np.sqrt(np.maximum(vals, 0.0) * CHI2_95_2D)[:, None, :]
    t = np.linspace(0.0, 2.0 * np.pi, ELLIPSE_POINTS)
    circle = np.stack([np.cos(t), np.sin(t)])  # (2, P)
    pts = centers[:, None, :] + np.einsum("kij,jp->kpi", axes, circle)
    return frame_to_world(start, pts)


def ellipse95(start: np.ndarray, p: tuple[float, float], cov: np.ndarray) -> np.ndarray:
    """One estimate's 95 % ellipse (see :func:`ellipses95`): (ELLIPSE_POINTS, 2)."""
    return ellipses95(start, np.asarray(p, dtype=float)[None, :], np.asarray(cov, dtype=float)[None])[0]
