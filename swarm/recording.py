"""What the run's rerun recording shows, as functions of plain values (no zenoh here).

Entities (:class:`SwarmView`): ``world/arena``, ``world/ap/<id>`` (truth), ``world/robots/poses``
and ``world/robots/paths`` (truth, every robot in one entity), ``world/ap_estimates/<ap>`` and
``world/sees`` (every robot's AP estimate and every observer's neighbour estimates, drawn in the
world frame through the observer's true start pose, for review only, each with its 95 % ellipses
under ``.../ellipses``), ``metrics/rel_error/<observer>``, ``metrics/rel_rmse``,
``metrics/ap_error/<r>/<ap>``, ``timing/{hgp_ms,cycle_ms}/<r>``, ``events``. Agents add
``agents/<r>/map`` (GP posterior mean image) and ``agents/<r>/hgp`` (level windows) in their own
frame to their own part file, merged into ``recording.rrd`` at the end of a run.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from swarm.frames import frame_to_world
from swarm.messages import Estimate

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


def open_recording(path: str, recording_id: str, app: str = "swarm", viewer_url: str | None = None,
                   with_blueprint: bool = True) -> rr.RecordingStream:
    """A recording written to ``path`` and, with ``viewer_url`` (``rerun+http://HOST:PORT/proxy``),
    streamed live to that viewer too."""
    rec = rr.RecordingStream(app, recording_id=recording_id)
    sinks = [rr.FileSink(path)] + ([rr.GrpcSink(viewer_url)] if viewer_url else [])
    rec.set_sinks(*sinks, default_blueprint=blueprint() if with_blueprint else None)
    return rec


WALL_COLOR = (120, 120, 140)


def log_static_world(rec: rr.RecordingStream, arena: tuple[tuple[float, float], tuple[float, float]],
                     aps: dict[str, tuple[float, float]],
                     walls: Sequence[tuple[tuple[float, float], tuple[float, float], float]] = ()) -> None:
    (x0, x1), (y0, y1) = arena
    rec.log("world/arena", rr.LineStrips2D([[(x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0)]],
                                           colors=[(200, 200, 200)]), static=True)
    if walls:
        rec.log("world/walls", rr.LineStrips2D([[a, b] for a, b, _ in walls], colors=[WALL_COLOR],
                                               radii=[0.02], labels=[f"-{db:g} dB" for _, _, db in walls]),
                static=True)
    for name, (x, y) in aps.items():
        rec.log(f"world/ap/{name}", rr.Points2D([(x, y)], radii=[0.04], colors=[(255, 215, 0)],
                                                labels=[name]), static=True)


ELLIPSE_POINTS = 33  # 32 segments: smooth at any zoom that matters


def ellipses95(start: np.ndarray, centers: np.ndarray, covs: np.ndarray) -> np.ndarray:
    """The 95 % ellipses of estimates ``centers`` (k, 2) with covariances ``covs`` (k, 2, 2), both
    in the robot's own frame, as closed polylines in the world frame: (k, ELLIPSE_POINTS, 2)."""
    from agents.estimation.relative import CHI2_95_2D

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


class SwarmView:
    """The logger's drawing of the swarm, batched: one log call per entity and tick for all
    robots together (rerun costs about 0.1-0.3 ms a call, so per-robot entities cost a 50-robot
    run thousands of calls a second), for every ``every``-th tick; scalar series (errors, timing)
    are kept and sent as columns when the view closes. Feed it validated messages' values."""

    def __init__(self, rec: rr.RecordingStream, robots: list[str], ap_world: dict[str, np.ndarray],
                 every: int) -> None:
        self.rec = rec
        self.robots = robots
        self.ap_world = ap_world
        self.every = every
        self.colors = np.array([color(int(r[1:])) for r in robots], dtype=np.uint8)
        self.start: dict[str, np.ndarray] = {}
        self.truth: dict[int, dict[str, tuple[float, float]]] = {}
        self.pending: dict[int, list[Estimate]] = {}  # vis tick -> estimates of that tick
        self.paths: dict[str, list[tuple[float, float]]] = {r: [] for r in robots}
        self.series: dict[str, tuple[list[int], list[float]]] = {}
        self.drawn_before = 0
        rec.log("world/robots/poses", rr.Points2D.from_fields(radii=[0.055], colors=self.colors, labels=robots),
                static=True)

    def _scalar(self, path: str, tick: int, value: float) -> None:
        ticks, values = self.series.setdefault(path, ([], []))
        ticks.append(tick)
        values.append(value)

    def on_truth(self, tick: int, poses: dict[str, tuple[float, float, float]]) -> None:
        for rid, p in poses.items():
            self.start.setdefault(rid, np.array(p))
        self.truth[tick] = {r: (p[0], p[1]) for r, p in poses.items()}
        if tick % self.every == 0:
            self.rec.set_time("tick", sequence=tick)
            pts = np.array([self.truth[tick].get(r, (np.nan, np.nan)) for r in self.robots])
            self.rec.log("world/robots/poses", rr.Points2D(pts))
            for r, p in zip(self.robots, pts.tolist(), strict=True):
                self.paths[r].append((p[0], p[1]))
            if tick % (PATH_EVERY_VIS * self.every) == 0:
                self.rec.log("world/robots/paths", rr.LineStrips2D([self.paths[r] for r in self.robots],
                                                                   colors=self.colors))
        self.flush(before=tick - FLUSH_LAG_TICKS)

    def on_estimate(self, m: Estimate) -> None:
        tick, robot, timing = m.tick, m.robot, m.timing
        self._scalar(f"timing/hgp_ms/{robot}", tick, timing.hgp_ms)
        self._scalar(f"timing/cycle_ms/{robot}", tick, timing.cycle_ms)
        if tick % self.every == 0 and tick >= self.drawn_before:
            self.pending.setdefault(tick, []).append(m)  # (a straggler of a drawn tick is not drawn)

    def flush(self, before: int | None = None) -> None:
        """Draw the buffered ticks older than ``before`` (all when None)."""
        for tick in sorted(t for t in self.pending if before is None or t < before):
            self._draw(tick, self.pending.pop(tick))
        if before is not None:
            self.drawn_before = max(self.drawn_before, before)
        for t in [t for t in self.truth if before is not None and t < before - FLUSH_LAG_TICKS]:
            del self.truth[t]

    def _draw(self, tick: int, estimates: list[Estimate]) -> None:
        self.rec.set_time("tick", sequence=tick)
        truth = self.truth.get(tick, {})
        ap_pts: dict[str, list[tuple[str, np.ndarray, np.ndarray]]] = {}
        sees_pts, sees_own, sees_col, sees_obs = [], [], [], []
        e2_all: list[float] = []
        for m in estimates:
            rid = m.robot
            start = self.start.get(rid)
            if start is None:
                continue
            for ap, e in m.ap.items():
                ap_pts.setdefault(ap, []).append((rid, np.array([e.x, e.y]), np.array(e.cov_matrix())))
            tgts = sorted(m.neighbors, key=lambda r: int(r[1:]))
            if not tgts:
                continue
            own = np.array([(m.neighbors[t].x, m.neighbors[t].y) for t in tgts])
            world = frame_to_world(start, own)
            e2 = [float(np.sum((w - truth[t]) ** 2)) for t, w in zip(tgts, world, strict=True) if t in truth]
            if e2:
                self._scalar(f"metrics/rel_error/{rid}", tick, float(np.sqrt(np.mean(e2))))
                e2_all += e2
            sees_pts.append(world)
            sees_own.append((start, own, np.array([m.neighbors[t].cov for t in tgts])))
            sees_col += [color(int(t[1:])) for t in tgts]
            sees_obs += [f"{rid}>{t}" for t in tgts]
        for ap, items in ap_pts.items():
            starts = [self.start[r] for r, _, _ in items]
            world = np.array([frame_to_world(s, p) for s, (_, p, _) in zip(starts, items, strict=True)])
            cols = np.array([color(int(r[1:])) for r, _, _ in items], dtype=np.uint8)
            self.rec.log(f"world/ap_estimates/{ap}", rr.Points2D(world, radii=[0.025], colors=cols,
                                                                 labels=[r for r, _, _ in items]))
            self.rec.log(f"world/ap_estimates/{ap}/ellipses", rr.LineStrips2D(
                [ellipse95(s, tuple(p), c) for s, (_, p, c) in zip(starts, items, strict=True)], colors=cols))
            if ap in self.ap_world:
                for r, w in zip([r for r, _, _ in items], world, strict=True):
                    self._scalar(f"metrics/ap_error/{r}/{ap}", tick, float(np.hypot(*(w - self.ap_world[ap]))))
        if sees_pts:
            self.rec.log("world/sees", rr.Points2D(np.vstack(sees_pts), radii=[0.02],
                                                   colors=np.array(sees_col, dtype=np.uint8), labels=sees_obs))
            if tick % (ELLIPSE_EVERY_VIS * self.every) == 0:
                strips = np.vstack([ellipses95(s, own, cov) for s, own, cov in sees_own])
                self.rec.log("world/sees/ellipses", rr.LineStrips2D(strips, colors=np.array(sees_col, dtype=np.uint8)))
        if e2_all:
            self._scalar("metrics/rel_rmse", tick, float(np.sqrt(np.mean(e2_all))))

    def close(self) -> None:
        self.flush()
        for path, (ticks, values) in sorted(self.series.items()):
            self.rec.send_columns(path, indexes=[rr.TimeColumn("tick", sequence=np.asarray(ticks))],
                                  columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=float)))
        self.series.clear()


PATH_EVERY_VIS = 5  # drawn ticks between path updates
ELLIPSE_EVERY_VIS = 3  # drawn ticks between neighbour ellipse updates: N(N-1) polylines
FLUSH_LAG_TICKS = 2  # a tick is drawn once truth two ticks newer is in (its estimates are)
