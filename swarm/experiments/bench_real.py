"""``swarm bench real``: the estimators on real recordings (SPEC section 6), side by side.

Datasets (copies in ``tests/data``): ``ble-tracks`` (9 tracks as 9 robots sharing 12 receivers as
APs, camera ground truth: scored with SPEC's scores) and ``hgprl-lab`` (the paper's three robots,
one AP, no ground truth: the AP estimates are reported, each in its robot's own frame). Each
(dataset, variant) is one ``swarm replay --json`` in a child process, two at a time.

Variants: ``ours`` (the default estimator), ``paper`` (``agent.gp.mean=constant`` with the paper's
RBF kernel and the scenario's HGP grids: level 1 is 3 m wide around the robot), ``paper_wide``
(the same with grids scaled so level 1 spans twice the building: from anywhere in it, the whole
prior box; the paper's method given the building's size, as a fair user would set it),
``path_loss`` (the previous default) and ``ours_no_alignment`` (ours without the cooperative map alignment).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from swarm.errors import InputError, ProcessFailure
from swarm.experiments.replay import ReplayResult, ap_errors, radius95, rel_errors
from swarm.lifeline import parented_env
from swarm.recordings import read_aps, read_starts
from swarm.scenario import DEFAULT_RESOLUTIONS

DATA = Path(__file__).resolve().parents[2] / "tests" / "data"
GRID = 30  # the scenario's default HGP grid (cells per axis and level)
NO_ALIGNMENT = "agent.alignment.enabled=false"
WIDE_SPAN = 2.0  # paper_wide: level 1 spans twice the building, so it holds the whole box from anywhere in it


@dataclass(frozen=True)
class Dataset:
    name: str
    files: tuple[Path, ...]
    sets: tuple[str, ...]  # the building's size and the tick length
    box_m: float  # the prior box's width (m): the wide paper variant's level-1 window
    starts: Path | None = None
    aps: Path | None = None


def datasets(root: Path = DATA) -> dict[str, Dataset]:
    ble, lab = root / "ble-tracks", root / "hgprl-lab"
    return {
        "ble-tracks": Dataset("ble-tracks", tuple(sorted((ble / "tracks").glob("*.csv"))),
                              ("dt=0.2", "arena.x=[0,18]", "arena.y=[0,18]"), 18.0,
                              ble / "starts.csv", ble / "aps.csv"),
        "hgprl-lab": Dataset("hgprl-lab", tuple(sorted(lab.glob("tb2_*.csv"))),
                             ("dt=0.5", "arena.x=[-5,5]", "arena.y=[-6.5,6.5]"), 13.0),
    }


def _wide_resolutions(box_m: float) -> str:
    """HGP resolutions whose level 1 spans ``box_m`` (each level halves, as the default's)."""
    first = WIDE_SPAN * box_m / GRID
    return "[" + ",".join(f"{first * r / DEFAULT_RESOLUTIONS[0]:.4g}" for r in DEFAULT_RESOLUTIONS) + "]"


def variants(ds: Dataset) -> dict[str, list[str]]:
    paper = ["agent.gp.mean=constant", "agent.gp.kernel=rbf"]
    wide = [*paper, f"agent.hgp.resolutions={_wide_resolutions(ds.box_m)}"]
    # the map alignment is ours (beyond the paper): the other variants go without it
    return {"ours": [], "ours_no_alignment": [NO_ALIGNMENT], "paper": [*paper, NO_ALIGNMENT],
            "paper_wide": [*wide, NO_ALIGNMENT], "path_loss": ["agent.gp.mean=path_loss", NO_ALIGNMENT]}


def _replay(ds: Dataset, sets: list[str], out: Path) -> dict[str, Any]:
    args = [sys.executable, "-m", "swarm.cli", "replay", *map(str, ds.files), "--json"]
    if ds.starts is not None:
        args += ["--truth", str(ds.starts)]
    if ds.aps is not None:
        args += ["--aps", str(ds.aps)]
    for s in [*ds.sets, *sets]:
        args += ["--set", s]
    wall = out.with_suffix(".wall_s")
    if out.exists() and wall.exists():  # a finished replay is reused when a bench is restarted
        return json.loads(out.read_text()) | {"wall_s": float(wall.read_text())}
    t0 = time.monotonic()
    res = subprocess.run(args, capture_output=True, text=True, check=False, env=parented_env())
    if res.returncode != 0:
        raise ProcessFailure("swarm replay", f"exit {res.returncode}", res.stderr[-2000:])
    out.write_text(res.stdout)
    wall.write_text(f"{time.monotonic() - t0:.1f}")
    return json.loads(res.stdout) | {"wall_s": time.monotonic() - t0}


def _details(ds: Dataset, out: dict[str, Any]) -> dict[str, Any]:
    """Per-estimate errors and 95 % radii (scored data), beside SPEC's scores."""
    if ds.starts is None:
        return {}
    res = ReplayResult(out["robots"], out["relative"])
    starts = read_starts(ds.starts)
    aps = read_aps(ds.aps) if ds.aps else {}
    ap = [(float(np.hypot(*e)), radius95(c)) for *_, e, c in ap_errors(res, starts, aps)]
    rel = [(float(np.hypot(*e)), radius95(c)) for *_, e, c in rel_errors(res, starts)]
    return {"ap": ap, "rel": rel}


def run(out: Path, names: list[str], chosen: list[str]) -> dict[str, dict[str, Any]]:
    all_ds = datasets()
    unknown = [n for n in names if n not in all_ds]
    if unknown:
        raise InputError(f"--scenarios: expected datasets from {sorted(all_ds)}, got {unknown}")
    out.mkdir(parents=True, exist_ok=True)
    tasks = [(n, v, sets) for n in names for v, sets in variants(all_ds[n]).items() if v in chosen]
    with ThreadPoolExecutor(2) as pool:  # two cores: two replays at a time
        done = list(pool.map(lambda t: _replay(all_ds[t[0]], t[2], out / f"{t[0]}-{t[1]}.json"), tasks))
    res: dict[str, dict[str, Any]] = {}
    for (n, v, _), o in zip(tasks, done, strict=True):
        res.setdefault(n, {})[v] = {"scores": o.get("scores"), "wall_s": o["wall_s"], **_details(all_ds[n], o),
                                    "robots": o["robots"]}
    return res


def _f(v: float | None, digits: int = 2) -> str:
    return f"{v:.{digits}f}" if v is not None and math.isfinite(v) else "n/a"


def _median(pairs: list[tuple[float, float]], k: int) -> float | None:
    return float(np.median([p[k] for p in pairs])) if pairs else None


def report(res: dict[str, dict[str, Any]], out: Path, header: str) -> None:
    from swarm.experiments import bench_report as rep

    text = [header, ""]
    if "ble-tracks" in res:
        rows = []
        for v, r in res["ble-tracks"].items():
            s = r["scores"]
            rows.append([v, _f(s["ap_rmse_m"]), _f(_median(r["ap"], 0)), _f(s["ap_coverage95"]),
                         _f(_median(r["ap"], 1)), _f(s["rel_rmse_m"]), _f(_median(r["rel"], 0)),
                         _f(s["rel_coverage95"]), _f(_median(r["rel"], 1)), f"{r['wall_s']:.0f}"])
        text += ["**ble-tracks** (9 robots, 12 APs; 108 AP estimates, 72 ordered pairs; SPEC scores; "
                 "95 % radius = the ellipse's equal-area radius):", "",
                 rep.table(["variant", "AP RMSE m", "AP median m", "AP cover95", "AP radius95 median m",
                            "rel RMSE m", "rel median m", "rel cover95", "rel radius95 median m", "wall s"], rows), ""]
    if "hgprl-lab" in res:
        rows = []
        for v, r in res["hgprl-lab"].items():
            for robot, e in r["robots"].items():
                a = e["aps"].get("ap0")
                if a is not None:
                    rows.append([v, robot, f"({a['x']:.2f}, {a['y']:.2f})", _f(radius95(a["cov"]))])
        text += ["**hgprl-lab** (no ground truth: each robot's AP estimate in its own frame, with its 95 % radius; "
                 "the three agree only if the robots' start offsets say so):", "",
                 rep.table(["variant", "robot", "AP (own frame) m", "radius95 m"], rows), ""]
    data = {n: {v: {k: x for k, x in r.items() if k != "robots"} for v, r in d.items()} for n, d in res.items()}
    rep.write(out, "real", "\n".join(text), data)
    if "ble-tracks" in res:
        _plot(res["ble-tracks"], out / "errors_vs_radius.png")


def _plot(res: dict[str, Any], path: Path) -> None:
    from swarm.experiments.bench_report import _plt, _save

    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.5))
    for ax, key, title in ((axes[0], "ap", "AP estimates"), (axes[1], "rel", "relative (start to start)")):
        top = 1.0
        for v, r in res.items():
            e = np.array([p[0] for p in r[key]])
            rad = np.array([p[1] for p in r[key]])
            ax.scatter(rad, e, s=10, alpha=0.6, label=v)
            top = max(top, float(np.nanmax(np.concatenate([e, rad]))))
        ax.plot([0.01, top], [0.01, top], "k--", lw=1, label="error = 95 % radius")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("reported 95 % radius (m)")
        ax.set_ylabel("error (m)")
        ax.set_title(f"ble-tracks, {title}: honest = below the line")
        ax.legend(fontsize=7)
    _save(plt, fig, path)
