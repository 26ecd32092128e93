"""``swarm replay FILE... [--truth STARTS] [--aps APS] [--json]`` (SPEC section 6).

Every robot of a recording (:mod:`swarm.recordings`) gets the agent core of a live run
(:class:`agents.core.AgentCore`), fed the recording's readings tick by tick (ticks of the
scenario's ``dt``) in lockstep, with gossip between the robots as in a live run, so the channel is
shared as it is there. The recording's robots are the runtime's ``r0 .. r{N-1}`` in natural order
of their names; the output uses the recording's names.

Output: each robot's final AP estimates in its own frame, and ``relative[i][j]``: robot j's start
position in robot i's start frame by Eq. 11 from both robots' final AP posteriors, fused over every
AP they share. With ``--truth`` (``starts.csv``) and ``--aps`` (``aps.csv``) it scores itself.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agents.core import AgentCore
from agents.estimation.alignment import CellMap, aligned_fix, alignment
from agents.estimation.relative import CHI2_95_2D, FrameView, RelativeFix, inside95, locate_neighbors, rot
from swarm.errors import DataFileError
from swarm.experiments.offline import simulate
from swarm.frames import to_frame
from swarm.recordings import load_recorded, read_aps, read_starts, recorded_scenario, runtime_ids
from swarm.scenario import Scenario, load_scenario, parse_scenario

Start = tuple[float, float, float]


def replay_scenario(files: list[Path], base: Scenario, starts: Path | None = None,
                    aps: Path | None = None) -> Scenario:
    """``base`` playing the recording ``files`` (``world.recording``)."""
    data = base.model_dump(mode="json", by_alias=True)
    data["world"] = {"recording": {"files": [str(f) for f in files], "starts": str(starts) if starts else None,
                                   "aps": str(aps) if aps else None}}
    return recorded_scenario(Scenario.model_validate(data))


@dataclass(frozen=True)
class ReplayResult:
    robots: dict[str, dict[str, Any]]  # SPEC's "robots"
    relative: dict[str, dict[str, dict[str, Any]]]  # SPEC's "relative"


def _aligned(fix: RelativeFix, own: CellMap, peer: CellMap, R: np.ndarray) -> RelativeFix:
    """A start-to-start Eq. 11 fix times the final maps' evidence (cooperative map alignment)."""
    grid = alignment(own, peer, np.array(fix.position), np.array(fix.cov), R)
    return aligned_fix(grid, fix, np.zeros(2))


def _cov3(c: np.ndarray) -> list[float]:
    return [float(c[0, 0]), float(c[0, 1]), float(c[1, 1])]


def replay(sc: Scenario) -> ReplayResult:
    """The in-process lockstep run of a recorded scenario (:func:`swarm.experiments.offline.simulate`,
    the same loop as a simulated run), then every robot's final estimates."""
    final: dict[str, AgentCore] = {}

    def keep(tick: int, cores: dict[str, AgentCore]) -> None:
        final.update(cores)

    simulate(sc, on_tick=keep)
    rec = load_recorded(sc)
    return _result(runtime_ids(rec.robots), final)


def _result(ids: dict[str, str], cores: dict[str, AgentCore]) -> ReplayResult:
    robots: dict[str, dict[str, Any]] = {}
    views: dict[str, FrameView] = {}
    headings: dict[str, float] = {}
    for name, rid in ids.items():
        core = cores[rid]
        fixes = {a: f for a, f in core.estimator.locate(core.pose[:2]).items() if f.ready}
        robots[name] = {"samples": core.estimator.samples,
                        "aps": {a: {"x": f.x, "y": f.y, "cov": _cov3(f.cov2)} for a, f in sorted(fixes.items())}}
        # the start: the origin of the own frame
        views[name] = FrameView({a: ((f.x, f.y), f.cov2) for a, f in fixes.items()}, (0.0, 0.0),
                                core.heading.mean, core.heading.var)
        headings[name] = core.heading.mean
    relative: dict[str, dict[str, dict[str, Any]]] = {}
    maps = {name: cores[rid].current_map() for name, rid in ids.items()}
    aligned = next(iter(cores.values())).sc.agent.alignment.enabled
    for i, me in views.items():
        peers = {j: v for j, v in views.items() if j != i}
        rel = locate_neighbors(me, peers) if me.ap else {}
        if aligned:
            rel = {j: _aligned(f, maps[i], maps[j], rot(headings[j] - headings[i])) for j, f in rel.items()}
        relative[i] = {j: {"x": f.position[0], "y": f.position[1],
                           "cov": [f.cov[0][0], f.cov[0][1], f.cov[1][1]]}
                       for j, f in sorted(rel.items()) if f.finite}
    return ReplayResult(robots, relative)


# ----------------------------------------------------------------------------- scores


def radius95(cov: list[float]) -> float:
    """The 95 % ellipse's equal-area radius, ``sqrt(chi2 sqrt(det))`` (m)."""
    xx, xy, yy = cov
    return math.sqrt(CHI2_95_2D * math.sqrt(max(xx * yy - xy * xy, 0.0)))


def ap_errors(res: ReplayResult, starts: Mapping[str, Start],
              aps: Mapping[str, tuple[float, float]]) -> list[tuple[str, str, np.ndarray, list[float]]]:
    """``(robot, ap, error vector, cov)`` for every scored AP estimate (truth in the robot's frame)."""
    out = []
    for r, v in res.robots.items():
        for a, e in v["aps"].items():
            if r in starts and a in aps:
                truth = to_frame(starts[r], *aps[a])
                out.append((r, a, np.array([e["x"] - truth[0], e["y"] - truth[1]]), e["cov"]))
    return out


def rel_errors(res: ReplayResult, starts: Mapping[str, Start]) -> list[tuple[str, str, np.ndarray, list[float]]]:
    """``(observer, target, error vector, cov)``: truth ``R(-heading_i) (start_j - start_i)``."""
    out = []
    for i, row in res.relative.items():
        for j, e in row.items():
            if i in starts and j in starts:
                truth = to_frame(starts[i], starts[j][0], starts[j][1])
                out.append((i, j, np.array([e["x"] - truth[0], e["y"] - truth[1]]), e["cov"]))
    return out


def _rmse(errs: list[np.ndarray]) -> float | None:
    return float(math.sqrt(np.mean([float(e @ e) for e in errs]))) if errs else None


def _cover(rows: list[tuple[str, str, np.ndarray, list[float]]]) -> float | None:
    return float(np.mean([inside95(float(e[0]), float(e[1]), *c) for *_, e, c in rows])) if rows else None


def scores(res: ReplayResult, starts: Mapping[str, Start],
           aps: Mapping[str, tuple[float, float]] | None) -> dict[str, Any]:
    """SPEC section 6's ``scores``: the AP keys need ``aps``."""
    rel = rel_errors(res, starts)
    out: dict[str, Any] = {}
    if aps is not None:
        ap = ap_errors(res, starts, aps)
        out |= {"ap_rmse_m": _rmse([e for *_, e, _ in ap]), "ap_coverage95": _cover(ap)}
    return out | {"rel_rmse_m": _rmse([e for *_, e, _ in rel]), "rel_coverage95": _cover(rel), "pairs": len(rel)}


def report(res: ReplayResult, starts: Mapping[str, Start] | None,
           aps: Mapping[str, tuple[float, float]] | None) -> dict[str, Any]:
    """Exactly SPEC section 6's JSON object."""
    out: dict[str, Any] = {"robots": res.robots, "relative": res.relative}
    if starts is not None:
        out["scores"] = scores(res, starts, aps)
    return out


# ----------------------------------------------------------------------------- command


def _scenario(args: argparse.Namespace) -> Scenario:
    if args.scenario:
        return load_scenario(args.scenario, args.overrides)
    return parse_scenario("name: replay", args.overrides)


def main(args: argparse.Namespace) -> int:
    sc = _scenario(args)
    truth_file = args.truth or args.starts
    if args.aps and not truth_file:
        raise DataFileError("--aps: expected --truth STARTS beside it (an AP is scored in a robot's start frame), "
                            "got none")
    starts = read_starts(truth_file) if truth_file else None  # bad truth files exit 2 before any work
    aps = read_aps(args.aps) if args.aps else None
    sc = replay_scenario(list(args.files), sc)
    for w in load_recorded(sc).warnings:
        print(f"warning: {w}", file=sys.stderr)
    res = replay(sc)
    out = report(res, starts, aps)
    if args.json:
        print(json.dumps(out))
        return 0
    for r, v in out["robots"].items():
        for a, e in v["aps"].items():
            print(f"{r} {a}: AP at ({e['x']:.3f}, {e['y']:.3f}) m in its own frame, "
                  f"95 % radius {radius95(e['cov']):.2f} m, {v['samples']} samples")
    for i, row in out["relative"].items():
        for j, e in row.items():
            print(f"{i} sees {j}'s start at ({e['x']:.3f}, {e['y']:.3f}) m, 95 % radius {radius95(e['cov']):.2f} m")
    if "scores" in out:
        print("scores: " + ", ".join(f"{k} {v:.3f}" if isinstance(v, float) else f"{k} {v}"
                                     for k, v in out["scores"].items()))
    return 0
