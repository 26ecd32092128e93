"""``swarm replay FILE...``: one agent estimator per recorded RSSI trajectory, fed in path order.

Input format (``../shared/data/hgprl-lab/``): CSV ``seq,x_m,y_m,rssi_value`` per robot, positions
in the robot's own start frame. A bad row (non-numeric, NaN/inf, impossible RSSI) is reported with
its line number and skipped. Output: the AP estimate per file (keyed by file stem) in the robot's
own frame; ``--starts`` (CSV ``robot,x,y,heading``) adds the pairwise relative-position errors
implied by those starts at the last sample.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path

import numpy as np

from agents.estimator import EstimatorConfig, RobotEstimator
from agents.relative import relative_position
from swarm.errors import DataFileError
from swarm.frames import frame_to_world, to_frame
from swarm.scenario import Scenario, load_scenario, parse_scenario

COLUMNS = ["seq", "x_m", "y_m", "rssi_value"]
RSSI_RANGE = (-150.0, 150.0)  # dB-like values, possibly shifted positive (see the data README)


def read_trajectory(path: Path) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Positions (n, 2), RSSI (n,), and one warning per skipped row."""
    try:
        text = path.read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise DataFileError(f"{path}: expected a readable CSV file, got {exc.strerror}") from exc
    rows = list(csv.reader(text))
    if not rows or [c.strip() for c in rows[0]] != COLUMNS:
        got = ",".join(rows[0]) if rows else "nothing"
        raise DataFileError(f"{path}: expected header {','.join(COLUMNS)}, got {got}")
    pts, vals, warnings = [], [], []
    for lineno, row in enumerate(rows[1:], start=2):
        try:
            if len(row) != 4:
                raise ValueError(f"expected 4 columns, got {len(row)}")
            x, y, r = float(row[1]), float(row[2]), float(row[3])
            if not all(math.isfinite(v) for v in (x, y, r)):
                raise ValueError("expected finite numbers, got NaN or inf")
            if not RSSI_RANGE[0] <= r <= RSSI_RANGE[1]:
                raise ValueError(f"expected RSSI in {list(RSSI_RANGE)}, got {r}")
        except ValueError as exc:
            warnings.append(f"{path.name}:{lineno}: skipped ({exc})")
            continue
        pts.append((x, y))
        vals.append(r)
    if len(pts) < 3:
        raise DataFileError(f"{path}: expected at least 3 valid rows, got {len(pts)}")
    return np.array(pts), np.array(vals), warnings


def replay(files: list[Path], sc: Scenario, every: bool = False) -> tuple[dict[str, dict], list[str]]:
    cfg = EstimatorConfig.from_scenario(sc.agent, sc.arena)  # the AP's prior box: the arena's size
    results: dict[str, dict] = {}
    warnings: list[str] = []
    for i, f in enumerate(files):
        X, y, w = read_trajectory(f)
        warnings += w
        est = RobotEstimator(cfg, ["ap"], seed=sc.seed * 1000 + i)
        trace = []
        for p, v in zip(X, y, strict=True):
            est.add(p, {"ap": float(v)})
            if every and est.ready:
                fix = est.locate(p)["ap"]
                trace.append([fix.x, fix.y, fix.var])
        fix = est.locate(X[-1])["ap"]
        results[f.stem] = {"ap": [fix.x, fix.y], "var": fix.var, "cov": fix.cov2.tolist(),
                           "samples": len(X), "last": X[-1].tolist()}
        if fix.posterior is not None:
            results[f.stem]["p_path_loss"] = fix.posterior.p_path_loss
        if every:
            results[f.stem]["trace"] = trace
    return results, warnings


def read_starts(path: Path) -> dict[str, tuple[float, float, float]]:
    out = {}
    for lineno, row in enumerate(csv.DictReader(path.open()), start=2):
        try:
            out[row["robot"]] = (float(row["x"]), float(row["y"]), float(row["heading"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise DataFileError(f"{path}:{lineno}: expected robot,x,y,heading, got {row} ({exc})") from exc
    return out


def pairwise_errors(results: dict[str, dict], starts: dict[str, tuple[float, float, float]]) -> dict[str, float]:
    errs = {}
    for i, ri in results.items():
        for j, rj in results.items():
            if i == j or i not in starts or j not in starts:
                continue
            si, sj = starts[i], starts[j]
            p, _ = relative_position(np.array(ri["ap"]), np.array(ri["cov"]), np.array(rj["ap"]),
                                     np.array(rj["cov"]), np.array(rj["last"]), si[2], sj[2])
            truth = to_frame(si, *frame_to_world(sj, rj["last"]).tolist())
            errs[f"{i}->{j}"] = math.dist(p, truth)
    return errs


def main(args: argparse.Namespace) -> int:
    if args.scenario:
        sc = load_scenario(args.scenario, args.overrides)
    else:
        sc = parse_scenario("name: replay", args.overrides)
    results, warnings = replay(list(args.files), sc, every=args.every)
    for w in warnings:
        print(f"warning: {w}", file=sys.stderr)
    errs = pairwise_errors(results, read_starts(args.starts)) if args.starts else {}
    if args.json:
        out = {k: {"ap": v["ap"], "var": v["var"]} | ({"trace": v["trace"]} if "trace" in v else {})
               for k, v in results.items()}
        if errs:
            out["relative_errors_m"] = errs  # type: ignore[assignment]
        print(json.dumps(out))
    else:
        for k, v in results.items():
            print(f"{k}: AP at ({v['ap'][0]:.3f}, {v['ap'][1]:.3f}) m in its own frame, var {v['var']:.4f} m^2, "
                  f"{v['samples']} samples")
        for k, e in errs.items():
            print(f"{k}: relative error {e:.3f} m")
    return 0
