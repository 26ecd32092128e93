"""``swarm bench``: the experiments write their tables, data and plots; bad arguments exit 2."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from swarm.experiments import bench_report
from swarm.experiments.bench_runs import DRAW_ETA_RANGE, SCENARIOS, drawn_truth, spread
from swarm.scenario import load_scenario


def _bench(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "swarm.cli", "bench", *args], capture_output=True, text=True,
                          timeout=600, check=False)


def test_bench_ap_writes_table_data_and_plot(tmp_path: Path) -> None:
    res = _bench("ap", "--trials", "1", "--out", str(tmp_path))
    assert res.returncode == 0, res.stderr
    folder = tmp_path / "ap"
    table = (folder / "table.md").read_text()
    for method in ("HGP (constant)", "GPR-Dense (path_loss)", "GPR-Sparse", "Gradient"):
        assert method in table
    assert "seeds 1..1" in table and "Euclidean" in table
    data = json.loads((folder / "results.json").read_text())
    assert set(data) == {"constant", "path_loss"}
    assert len(data["path_loss"]["HGP"]) == 3  # one record per robot of the paper scenario
    for lv in range(1, 7):
        assert f"HGP-L{lv}" in data["constant"]
    assert (folder / "ap_error.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bench_rejects_bad_arguments(tmp_path: Path) -> None:
    res = _bench("ap", "--trials", "0", "--out", str(tmp_path))
    assert res.returncode == 2 and "--trials" in res.stderr
    assert _bench("nonsense").returncode == 2


def test_report_tables_from_records(tmp_path: Path) -> None:
    rec = {"rmse_m": 1.0, "rmse_final_m": 0.5, "ale_m": 0.3, "ap_cov95": 0.95, "rel_cov95": 0.93,
           "wall_s": 6.0, "hgp_p50_ms": 1.0, "cycle_p50_ms": 4.0, "cycle_p95_ms": 9.0, "gossip_b": 162.0,
           "agent_cpu_pct": 30.0, "deadline_misses": 0}
    res = {"paper_noise_1db": {"ours (bayes)": [rec, rec | {"rmse_m": 3.0}],
                               "oracle": [{"rmse_m": 0.5, "rmse_final_m": 0.25, "ale_m": 0.1}] * 2}}
    bench_report.report_accuracy(res, tmp_path, "header")
    bench_report.plot_vs_noise(res, tmp_path)
    table = (tmp_path / "table.md").read_text()
    # mean ± std over trials, and the ratio of means to the oracle's
    assert "| paper_noise_1db | ours (bayes) | 2.000 ± 1.000 | 0.500 ± 0.000 | 0.300 ± 0.000 | 4.00 | 2.00 |" in table
    assert (tmp_path / "rmse_vs_noise.png").exists()
    ren = {"path_loss": [rec | {"spread0_m": 2.6, "spread_m": 0.3, "ratio": 0.3 / 2.6, "success": 1.0},
                         rec | {"spread0_m": 2.6, "spread_m": 0.9, "ratio": 0.9 / 2.6, "success": 0.0}]}
    bench_report.report_rendezvous(ren, tmp_path / "r", "header", 0.5)
    assert "| path_loss | 50% |" in (tmp_path / "r" / "table.md").read_text()


def test_spread_is_the_largest_pairwise_distance() -> None:
    assert spread({"r0": (0.0, 0.0), "r1": (3.0, 4.0), "r2": (1.0, 0.0)}) == pytest.approx(5.0)


def test_drawn_truth_is_seeded_inside_the_arena_and_a_valid_override() -> None:
    path = SCENARIOS / "three_aps.yaml"
    sc = load_scenario(path)
    sets = drawn_truth(sc, 3)
    assert sets == drawn_truth(sc, 3) and sets != drawn_truth(sc, 4)
    assert len(sets) == 2 * len(sc.access_points)
    drawn = load_scenario(path, sets)
    positions = {ap.position for ap in drawn.access_points}
    assert len(positions) == len(sc.access_points)  # each AP its own draw
    for ap in drawn.access_points:
        assert sc.arena.x[0] <= ap.position[0] <= sc.arena.x[1]
        assert sc.arena.y[0] <= ap.position[1] <= sc.arena.y[1]
        assert DRAW_ETA_RANGE[0] <= ap.path_loss_exponent <= DRAW_ETA_RANGE[1]
    assert [ap.rssi_d0 for ap in drawn.access_points] == [ap.rssi_d0 for ap in sc.access_points]


def test_bench_calibration_draws_the_truths_and_reports_both_oracles(tmp_path: Path) -> None:
    res = _bench("calibration", "--trials", "1", "--ticks", "40", "--variants", "ours", "--out", str(tmp_path))
    assert res.returncode == 0, res.stderr
    folder = tmp_path / "calibration-t40"
    table = (folder / "table.md").read_text()
    for noise in (1, 2, 4, 6, 8):
        for row in ("ours (bayes)", "oracle", "oracle, channel prior"):
            assert f"| paper_noise_{noise}db | {row} |" in table
    assert (folder / "coverage_vs_noise.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    run = load_scenario(folder / "runs" / "paper_noise_8db-t40-ours-s1-drawn" / "scenario.yaml")
    assert run.access_points[0].position != (0.0, 0.0)  # drawn, not the sweep's mid-arena AP


def _paths(run: Path) -> dict[tuple[str, str], tuple[float, float]]:
    rows = (line.split(",") for line in (run / "truth.csv").read_text().splitlines()[1:])
    return {(t, r): (float(x), float(y)) for t, r, x, y, _ in rows}


def test_lockstep_beside_real_time_includes_runs_with_paths_a_millimetre_apart(tmp_path: Path) -> None:
    from swarm.experiments.bench_load import PATH_PERTURBATIONS, lockstep_record, perturbed

    sc = load_scenario(SCENARIOS / "paper_3robots.yaml", ["ticks=60", "seed=2"])
    moved = perturbed(sc, 1.001)
    assert moved.robots.max_speed == pytest.approx(0.2002)
    assert moved.model_copy(update={"robots": sc.robots}) == sc  # nothing else changed
    out = tmp_path / "lockstep" / "paper-s2"
    rec = lockstep_record(sc, out, rt_rmse=1.0)
    assert len(rec["lockstep_perturbed_m"]) == len(PATH_PERTURBATIONS)
    assert rec["x_lockstep"] == pytest.approx(1.0 / rec["lockstep_rel_rmse_m"])
    mean = (rec["lockstep_rel_rmse_m"] + sum(rec["lockstep_perturbed_m"])) / (1 + len(PATH_PERTURBATIONS))
    assert rec["x_lockstep_perturbed"] == pytest.approx(1.0 / mean)
    # the same random draws, paths apart by under a millimetre (real time moves them by 1-13 mm)
    base, far = _paths(out), _paths(out.with_name("paper-s2-p1.001"))
    gap = max(abs(a - b) for k in base for a, b in zip(base[k], far[k], strict=True))
    assert base.keys() == far.keys() and 0.0 < gap < 1e-3
    stamp = (out / "summary.json").stat().st_mtime_ns
    assert lockstep_record(sc, out, rt_rmse=2.0)["lockstep_perturbed_m"] == rec["lockstep_perturbed_m"]
    assert (out / "summary.json").stat().st_mtime_ns == stamp  # reused, not run again
