"""Markdown tables and matplotlib plots of the benchmark experiments (files in a results folder)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

COVERAGE_TARGET = (0.90, 0.98)  # issue #20: a 95 % ellipse holding the truth this often is honest

Records = list[dict[str, float]]


def ms(values: list[float], digits: int = 3) -> str:
    """``mean ± std`` of finite values (``n/a`` when none)."""
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], float)
    if not len(v):
        return "n/a"
    return f"{v.mean():.{digits}f} ± {v.std():.{digits}f}"


def med(values: list[float], digits: int = 2) -> str:
    v = [x for x in values if math.isfinite(x)]
    return f"{float(np.median(v)):.{digits}f}" if v else "n/a"


def col(recs: Records, key: str) -> list[float]:
    return [r[key] for r in recs]


def table(header: list[str], rows: list[list[str]]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out)


def write(out: Path, name: str, text: str, data: Any) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "table.md").write_text(text + "\n")
    (out / "results.json").write_text(json.dumps(data, indent=1, allow_nan=True))
    print(f"## {name}\n\n{text}\n\nwritten to {out}/")


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")  # files only, no display
    import matplotlib.pyplot as plt

    return plt


def _save(plt: Any, fig: Any, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ------------------------------------------------------------------ experiment 1
def report_ap(res: dict[str, dict[str, Records]], out: Path, header: str) -> None:
    main = ["HGP", "GPR-Dense", "GPR-Sparse", "Gradient"]
    rows = []
    for mean, by in res.items():
        for m in [*main[:2], "GPR-Dense-pointwise", *main[2:]]:
            rows.append([f"{m} ({mean})", ms(col(by[m], "err_m")), med(col(by[m], "train_ms"), 1),
                         med(col(by[m], "infer_ms"), 2)])
    t1 = table(["method (GP mean)", "AP error [m] mean ± std", "training [ms] median", "inference [ms] median"], rows)
    rows = []
    for mean, by in res.items():
        for lv in range(1, 7):
            recs = by[f"HGP-L{lv}"]
            rows.append([f"{lv} ({mean})", ms(col(recs, "err_m")), med(col(recs, "infer_ms"), 2)])
    t2 = table(["HGP levels (GP mean)", "AP error [m]", "inference [ms] median"], rows)
    write(out, "AP source prediction", f"{header}\n\n{t1}\n\nHGP with 1 to 6 levels:\n\n{t2}", res)
    plt = _plt()
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    w = 0.38
    for k, (mean, by) in enumerate(res.items()):
        errs = [np.mean(col(by[m], "err_m")) for m in main]
        sd = [np.std(col(by[m], "err_m")) for m in main]
        ax[0].bar(np.arange(4) + (k - 0.5) * w, errs, w, yerr=sd, capsize=3, label=f"mean: {mean}")
        ax[1].plot(range(1, 7), [np.mean(col(by[f"HGP-L{lv}"], "err_m")) for lv in range(1, 7)], "o-", label=mean)
    ax[0].set_xticks(range(4), main)
    ax[0].set_ylabel("AP localization error [m] (Euclidean)")
    ax[0].legend()
    ax[1].set_xlabel("HGP levels")
    ax[1].set_ylabel("AP error [m]")
    ax[1].legend()
    _save(plt, fig, out / "ap_error.png")


# ------------------------------------------------------------------ experiment 2
def plot_vs_noise(res: dict[str, dict[str, Records]], out: Path) -> None:
    """Relative RMSE against the shadowing std (scenario names ``paper_noise_<N>db``), per variant."""
    plt, fig, ax, noises = _noise_figure(res)
    for label in next(iter(res.values())):
        for k, key in enumerate(("rmse_m", "rmse_final_m")):
            m = [np.mean(col(res[n][label], key)) for n in res]
            sd = [np.std(col(res[n][label], key)) for n in res]
            ax[k].errorbar(noises, m, yerr=sd, marker="o", capsize=3, label=label)
    _finish_noise(plt, fig, ax, ("all ticks >= warmup", "last 10 % of ticks"), "relative RMSE [m] (Euclidean)",
                  out / "rmse_vs_noise.png")


def plot_coverage_vs_noise(res: dict[str, dict[str, Records]], out: Path) -> None:
    """AP and relative 95 % coverage against the shadowing std, per variant, beside the target band."""
    plt, fig, ax, noises = _noise_figure(res)
    for label in next(iter(res.values())):
        for k, key in enumerate(("ap_cov95", "rel_cov95")):
            m = [np.nanmean([r.get(key, math.nan) for r in res[n][label]]) for n in res]
            if np.isfinite(m).any():
                ax[k].plot(noises, m, marker="o", label=label)
    for a in ax:
        a.axhspan(*COVERAGE_TARGET, color="0.9", label="target")
    _finish_noise(plt, fig, ax, ("AP", "relative"), "share of estimates whose 95 % ellipse holds the truth",
                  out / "coverage_vs_noise.png")


def _noise_figure(res: dict[str, dict[str, Records]]) -> tuple[Any, Any, Any, list[int]]:
    """Two panels and the shadowing std of each ``paper_noise_<N>db`` scenario in ``res``."""
    plt = _plt()
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    return plt, fig, ax, [int(n.removeprefix("paper_noise_").removesuffix("db")) for n in res]


def _finish_noise(plt: Any, fig: Any, ax: Any, titles: tuple[str, str], ylabel: str, path: Path) -> None:
    for a, title in zip(ax, titles, strict=True):
        a.set_xlabel("shadowing std [dB]")
        a.set_ylabel(ylabel)
        a.set_title(title)
    ax[0].legend()
    _save(plt, fig, path)


def report_accuracy(res: dict[str, dict[str, Records]], out: Path, header: str) -> None:
    """Ours / the paper's method / the previous default / the oracle, side by side per scenario."""
    rows = []
    for name, by in res.items():
        orc = by.get("oracle", [])
        for label, recs in by.items():
            ratio = [a / b for a, b in zip(col(recs, "rmse_m"), col(orc, "rmse_m"), strict=False)] if orc else []
            ratio_f = ([a / b for a, b in zip(col(recs, "rmse_final_m"), col(orc, "rmse_final_m"), strict=False)]
                       if orc else [])
            rows.append([name, label, ms(col(recs, "rmse_m")), ms(col(recs, "rmse_final_m")), ms(col(recs, "ale_m")),
                         f"{np.mean(col(recs, 'rmse_m')) / np.mean(col(orc, 'rmse_m')):.2f}" if orc else "n/a",
                         f"{np.mean(col(recs, 'rmse_final_m')) / np.mean(col(orc, 'rmse_final_m')):.2f}"
                         if orc else "n/a",
                         med(ratio), med(ratio_f),
                         ms([r.get("ap_cov95", math.nan) for r in recs], 3),
                         ms([r.get("rel_cov95", math.nan) for r in recs], 3), str(len(recs))])
    t = table(["scenario", "variant", "rel. RMSE [m]", "last 10% RMSE [m]", "AP error [m]", "x oracle (all)",
               "x oracle (last 10%)", "median x oracle", "median x oracle last 10%", "AP 95% coverage",
               "rel. 95% coverage", "trials"], rows)
    write(out, "Accuracy against the information limit", f"{header}\n\n{t}", res)


# ------------------------------------------------------------------ experiment 3
def _per_coordinate(recs: Records) -> list[float]:
    """Last-10 % relative RMSE per coordinate (the paper's metric: Euclidean / sqrt 2), per trial."""
    return [r / math.sqrt(2.0) for r in col(recs, "rmse_final_m")]


def report_scalability(res: dict[str, dict[str, Records]], out: Path, header: str,
                       paper_m: dict[str, float]) -> None:
    """Table III online: the last-10 % relative RMSE per coordinate (the paper's metric) beside the
    paper's pretrained numbers, with the Euclidean errors and the 95 % coverage."""
    rows = []
    for name, by in res.items():
        for v, recs in by.items():
            per = _per_coordinate(recs)
            rows.append([name.removeprefix("scale_"), v, ms(per), f"{max(per):.3f}", f"{paper_m[name]:.3f}",
                         f"{np.mean(per) / paper_m[name]:.2f}", f"{sum(x <= paper_m[name] for x in per)}/{len(per)}",
                         ms(col(recs, "rmse_final_m")), ms(col(recs, "rmse_m")), ms(col(recs, "ale_m")),
                         ms(col(recs, "ap_cov95")), ms(col(recs, "rel_cov95")), med(col(recs, "wall_s"), 0),
                         str(len(recs))])
    t = table(["arena / robots", "behaviour", "last 10% per coord. [m]", "worst seed", "paper (pretrained)",
               "/ paper", "seeds <= paper", "last 10% Euclidean [m]", "all ticks Euclidean [m]",
               "AP error [m]", "AP 95% coverage", "rel. 95% coverage", "wall [s]", "trials"], rows)
    write(out, "Scalability (Table III online)", f"{header}\n\n{t}", res)
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4))
    labels = [n.removeprefix("scale_") for n in res]
    ax.plot(labels, [paper_m[n] for n in res], "k--", label="paper (pretrained GPs)")
    for v in next(iter(res.values())):
        by_size = [_per_coordinate(res[n][v]) for n in res]
        ax.plot(labels, [np.mean(seeds) for seeds in by_size], "o-", label=f"ours, {v} (mean)")
        for label, seeds in zip(labels, by_size, strict=True):
            ax.scatter([label] * len(seeds), seeds, s=10, alpha=0.5)
    ax.set_ylabel("last-10 % relative RMSE per coordinate [m]")
    ax.set_yscale("log")
    ax.legend()
    ax.tick_params(axis="x", rotation=20)
    _save(plt, fig, out / "scalability.png")


# ------------------------------------------------------------------ experiment 4
def report_rendezvous(res: dict[str, Records], out: Path, header: str, success_m: float) -> None:
    rows = [[mean, f"{100 * np.mean(col(recs, 'success')):.0f}%", ms(col(recs, "spread0_m"), 2),
             ms(col(recs, "spread_m"), 2), ms(col(recs, "ratio"), 2), ms(col(recs, "rmse_m")), str(len(recs))]
            for mean, recs in res.items()]
    success = f"success (corners: final spread < {success_m} m; close starts: <= 0.35 of the initial)"
    t = table(["GP mean", success, "initial spread [m]", "final spread [m]",
               "final / initial", "rel. RMSE [m]", "trials"], rows)
    write(out, "Rendezvous", f"{header}\n\n{t}", res)
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5, 4))
    for k, (mean, recs) in enumerate(res.items()):
        ax.scatter(np.full(len(recs), k) + np.linspace(-0.1, 0.1, len(recs)), col(recs, "spread_m"), label=mean)
    ax.axhline(success_m, ls="--", c="gray")
    ax.set_xticks(range(len(res)), list(res))
    ax.set_ylabel("final largest pairwise distance [m]")
    _save(plt, fig, out / "rendezvous.png")
