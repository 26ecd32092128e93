"""``swarm run`` end to end: real OS processes with real zenoh sessions on loopback."""

from __future__ import annotations

import csv
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from swarm.logger import BACKLOG_BYTES_PER_CHANNEL
from tests.swarm.conftest import paper_args, run_paper

pytestmark = pytest.mark.integration
FILES = ["endpoint", "scenario.yaml", "truth.csv", "sense.csv", "estimates.csv", "ap_estimates.csv",
         "summary.json", "recording.rrd"]


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open() as f:
        return list(csv.DictReader(f))


def _independent_metrics(run: Path, warm: int, ticks: int) -> dict[str, float]:
    """SPEC section 5 formulas, implemented again from the CSV files only."""
    truth = {(int(r["tick"]), r["robot"]): (float(r["x"]), float(r["y"]), float(r["theta"]))
             for r in _rows(run / "truth.csv")}
    robots = sorted({r for _, r in truth})

    def frame(i: str, x: float, y: float) -> tuple[float, float]:
        x0, y0, th = truth[(0, i)]
        return (math.cos(-th) * (x - x0) - math.sin(-th) * (y - y0), math.sin(-th) * (x - x0) + math.cos(-th) * (y - y0))

    sq, sq_final, n_triples = [], [], 0
    est = {(int(r["tick"]), r["observer"], r["target"]): (float(r["x"]), float(r["y"])) for r in _rows(run / "estimates.csv")}
    final_from = ticks - math.ceil(0.1 * ticks)
    for t in range(warm, ticks):
        for i in robots:
            for j in robots:
                if i == j:
                    continue
                n_triples += 1
                if (t, i, j) in est:
                    tx, ty = frame(i, *truth[(t, j)][:2])
                    e2 = (est[(t, i, j)][0] - tx) ** 2 + (est[(t, i, j)][1] - ty) ** 2
                    sq.append(e2)
                    if t >= final_from:
                        sq_final.append(e2)
    last: dict[str, tuple[int, float, float]] = {}
    for r in _rows(run / "ap_estimates.csv"):
        if r["robot"] not in last or int(r["tick"]) >= last[r["robot"]][0]:
            last[r["robot"]] = (int(r["tick"]), float(r["x"]), float(r["y"]))
    ale = {i: math.dist(last[i][1:], frame(i, 0.0, 0.0)) for i in last}
    return {"rel_rmse_m": math.sqrt(sum(sq) / len(sq)), "rel_rmse_final_m": math.sqrt(sum(sq_final) / len(sq_final)),
            "rel_coverage": len(sq) / n_triples, "ap_ale_mean_m": sum(ale.values()) / len(ale)}


def test_run_writes_every_file_and_summary_matches_recompute(paper_run: Path) -> None:
    for f in FILES:
        assert (paper_run / f).exists(), f
    assert re.fullmatch(r"tcp/127\.0\.0\.1:\d+\n", (paper_run / "endpoint").read_text())
    summary = json.loads((paper_run / "summary.json").read_text())
    for key in ["scenario", "seed", "ticks", "ticks_completed", "robots", "rel_rmse_m", "rel_rmse_final_m",
                "rel_coverage", "rel_rmse_per_robot_m", "ap_ale_m", "ap_ale_mean_m", "hgp_ms", "cycle_ms",
                "gossip_bytes_mean", "messages", "deadline_misses", "wall_s"]:
        assert key in summary, key
    assert summary["ticks_completed"] == 300
    ours = _independent_metrics(paper_run, 30, 300)
    for k, v in ours.items():
        assert summary[k] == pytest.approx(v, rel=1e-9, abs=1e-12), k
    # every tick of truth, one row per robot
    assert len(_rows(paper_run / "truth.csv")) == 300 * 3
    assert summary["gossip_bytes_mean"] <= 300  # one AP with covariance and channel summary
    for key in ("ap_coverage95", "rel_coverage95"):
        assert 0.0 <= summary[key] <= 1.0, key
    assert summary["messages"]["rejected"] == 0
    # the agents came from the fork server (swarm/forkserver.py), the launcher's subreaper children
    assert json.loads((paper_run / "logs" / "launcher.stats.json").read_text())["forkserver"] == "used"
    # swarm run's agents are batch tasks (README "What an agent does when it falls behind")
    for rid in ("r0", "r1", "r2"):
        assert json.loads((paper_run / "logs" / f"agent-{rid}.stats.json").read_text())["sched"] == "batch"
    # the logger's backlog, bounded by bytes per channel (README "The logger loses nothing")
    logger = json.loads((paper_run / "logs" / "logger.stats.json").read_text())
    assert set(logger["backlog_bound_bytes"]) == {"truth", "sense", "end", "estimate"}
    assert all(0 < b <= BACKLOG_BYTES_PER_CHANNEL for b in logger["backlog_bound_bytes"].values())
    assert logger["backlogged_turns"] >= 0


def _mean_error_by_tick(run: Path) -> dict[int, float]:
    """Mean Euclidean relative error over every (observer, target) pair, per tick (SPEC truth formula)."""
    truth = {(int(r["tick"]), r["robot"]): (float(r["x"]), float(r["y"]), float(r["theta"]))
             for r in _rows(run / "truth.csv")}
    by_tick: dict[int, list[float]] = {}
    for r in _rows(run / "estimates.csv"):
        t, i, j = int(r["tick"]), r["observer"], r["target"]
        x0, y0, th = truth[(0, i)]
        xj, yj, _ = truth[(t, j)]
        tx = math.cos(th) * (xj - x0) + math.sin(th) * (yj - y0)
        ty = -math.sin(th) * (xj - x0) + math.cos(th) * (yj - y0)
        by_tick.setdefault(t, []).append(math.hypot(float(r["x"]) - tx, float(r["y"]) - ty))
    return {t: sum(v) / len(v) for t, v in by_tick.items()}


def test_relative_error_small_and_decreasing(paper_run: Path) -> None:
    summary = json.loads((paper_run / "summary.json").read_text())
    assert summary["rel_coverage"] > 0.9
    err = _mean_error_by_tick(paper_run)
    windows = [(30, 120), (120, 210), (210, 300)]  # thirds after the metrics warmup
    means = [sum(err[t] for t in range(a, b)) / (b - a) for a, b in windows]
    assert max(means) < 3.2  # well below the arena's size (3.2 m x 2 m)
    # lower as samples accumulate: the last third beats both earlier ones (seed 7 is not monotone
    # in between: a robot's AP estimate wanders while its path is still short)
    assert means[2] < min(means[0], means[1]), means
    assert summary["rel_rmse_final_m"] < summary["rel_rmse_m"]


def test_distributed_run_equals_the_in_process_oracle(paper_run: Path, tmp_path: Path) -> None:
    """The same seed in one process (no transport) gives the very same estimates as the
    multi-process lockstep run: nothing in the distributed runtime depends on scheduling."""
    from swarm.experiments.offline import simulate
    from swarm.scenario import load_scenario

    sc = load_scenario(paper_run / "scenario.yaml")
    simulate(sc, tmp_path)
    for name in ("estimates.csv", "ap_estimates.csv", "truth.csv", "sense.csv"):
        # canonical order (SPEC section 5): the very same bytes, not merely the same rows
        assert (tmp_path / name).read_bytes() == (paper_run / name).read_bytes(), name


def test_evaluate_reproduces_the_launchers_summary_exactly(paper_run: Path, tmp_path: Path) -> None:
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(paper_run, copy)
    (copy / "summary.json").unlink()
    res = subprocess.run([sys.executable, "-m", "swarm.cli", "evaluate", str(copy), "--json"],
                         capture_output=True, text=True, timeout=120, check=False)
    assert res.returncode == 0, res.stderr
    assert (copy / "summary.json").read_bytes() == (paper_run / "summary.json").read_bytes()
    assert json.loads(res.stdout) == json.loads((paper_run / "summary.json").read_text())
    summary = json.loads((copy / "summary.json").read_text())
    # every process reports its CPU and peak memory; the run skipped nothing (lockstep)
    assert set(summary["rss_mb"]) == {"agent-r0", "agent-r1", "agent-r2", "logger", "world", "launcher"}
    assert set(summary["cpu_s"]) == set(summary["rss_mb"]) and all(v > 0 for v in summary["rss_mb"].values())
    assert summary["skipped_ticks"] == 0 and summary["overruns"] == 0
    assert summary["samples_lost"] == 0 and summary["restarts"] == 0  # every published sample learnt


def test_evaluate_rejects_a_folder_that_is_not_a_run(tmp_path: Path) -> None:
    res = subprocess.run([sys.executable, "-m", "swarm.cli", "evaluate", str(tmp_path)],
                         capture_output=True, text=True, timeout=60, check=False)
    assert res.returncode == 2 and "RUN_DIR" in res.stderr and "truth.csv" in res.stderr


def test_recording_has_expected_entities(paper_run: Path) -> None:
    from rerun.chunk import RrdReader

    from swarm.scenario import load_scenario

    reader = RrdReader(paper_run / "recording.rrd")
    assert len(reader.recordings()) == 1  # logger and agents share one recording id ...
    # ... the one every process derives from the namespace and seed (hand-started hosts too)
    assert reader.recordings()[0].recording_id == load_scenario(paper_run / "scenario.yaml").recording_id
    schema = str(reader.store().schema())
    paths = set(re.findall(r"Entity path: (\S+)", schema))
    for expected in ["/world/arena", "/world/ap/ap0", "/world/robots/poses", "/world/robots/paths",
                     "/world/ap_estimates/ap0", "/world/sees", "/metrics/rel_error/r0", "/metrics/rel_rmse",
                     "/metrics/ap_error/r2/ap0", "/timing/hgp_ms/r0", "/timing/cycle_ms/r2", "/events",
                     "/agents/r0/ap0/posterior", "/agents/r1/ap0/levels", "/agents/r0/ap0/ellipse",
                     "/world/ap_estimates/ap0/ellipses", "/world/sees/ellipses"]:
        assert expected in paths, expected


def test_same_seed_lockstep_runs_give_identical_estimates(tmp_path: Path) -> None:
    outs = [tmp_path / "a", tmp_path / "b"]
    for o in outs:
        res = run_paper(o, "ticks=45", "metrics.warmup_ticks=5")
        assert res.returncode == 0, res.stderr
    for name in ("truth.csv", "sense.csv", "estimates.csv", "ap_estimates.csv"):
        # rows arrive in network order, the files are written in canonical order: byte-identical
        a, b = ((o / name).read_bytes() for o in outs)
        assert a == b and len(a.splitlines()) > 50, name


def test_realtime_clock_runs_at_wall_speed(tmp_path: Path) -> None:
    """``clock: realtime``: the world ticks at 1/dt Hz and never waits; agents use the newest gossip."""
    out = tmp_path / "rt"
    res = run_paper(out, "clock=realtime", "ticks=150", "metrics.warmup_ticks=30")
    assert res.returncode == 0, res.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ticks_completed"] == 150 and "overruns" in summary and "skipped_ticks" in summary
    # the logger drains up to the world's end mark: every tick of truth, every sample sensed
    assert len(_rows(out / "truth.csv")) == 150 * 3
    assert len(_rows(out / "sense.csv")) == 150 * 3
    assert summary["samples_lost"] == 0  # skipped ticks are learnt all the same
    assert summary["wall_s"] >= 150 * 0.033  # never faster than real time
    assert summary["rel_coverage"] > 0.3  # an estimate for most (observer, target, tick) triples
    assert summary["deadline_misses"] == 0  # realtime never waits, so nothing can be missed


def test_bad_scenario_exits_2_and_starts_nothing(tmp_path: Path) -> None:
    out = tmp_path / "never"
    res = run_paper(out, "robots.count=-1")
    assert res.returncode == 2 and "robots.count" in res.stderr
    assert not out.exists()


def _children(pid: int) -> list[int]:
    import psutil

    return [c.pid for c in psutil.Process(pid).children(recursive=True)]


def _wait_for_ticks(out: Path, n: int, proc: subprocess.Popen, timeout: float = 120) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        f = out / "truth.csv"
        if f.exists() and len(f.read_text().splitlines()) > n * 3:
            return
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.2)
    raise AssertionError("run did not progress")


def test_sigint_stops_every_child_and_leaves_readable_recording(tmp_path: Path) -> None:
    import psutil

    out = tmp_path / "int"
    proc = subprocess.Popen(paper_args(out), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for_ticks(out, 15, proc)
    kids = _children(proc.pid)
    assert len(kids) >= 5  # world, 3 agents, logger
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=20)
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline and any(psutil.pid_exists(k) and psutil.Process(k).status() != "zombie" for k in kids):
        time.sleep(0.1)
    assert not [k for k in kids if psutil.pid_exists(k) and psutil.Process(k).status() != "zombie"]
    from rerun.chunk import RrdReader

    assert RrdReader(out / "recording.rrd").recordings()
    assert (out / "summary.json").exists()


def test_killed_child_is_reported_by_name(tmp_path: Path) -> None:
    import psutil

    out = tmp_path / "kill"
    # restarts off: a dead agent ends the run (with them on, test_restart.py)
    proc = subprocess.Popen(paper_args(out, "restart.enabled=false"), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    _wait_for_ticks(out, 10, proc)
    victim = next(c for c in psutil.Process(proc.pid).children(recursive=True)
                  if "--robot" in c.cmdline() and "r1" in c.cmdline())
    os.kill(victim.pid, signal.SIGKILL)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 1
    assert "agent-r1" in err


def test_viewer_url_streams_the_logger_and_the_agents_maps_live(tmp_path: Path) -> None:
    """``swarm run --viewer-url``: what ``--viewer`` does with the viewer it opens, here with a
    headless rerun that saves what it receives."""
    import warnings

    from rerun.chunk import RrdReader

    from swarm.launcher import rerun_binary
    from swarm.transport import free_tcp_locator

    port = free_tcp_locator().rsplit(":", 1)[1]
    live = tmp_path / "live.rrd"
    rerun = rerun_binary()
    # its own process group: the ``rerun`` script runs the viewer binary as a child, which outlived
    # a terminate() of the script alone
    server = subprocess.Popen([rerun, "--port", port, "--save", str(live)], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        res = subprocess.run(
            [*paper_args(tmp_path / "v"),
             "--set", "ticks=60", "--viewer-url", f"rerun+http://127.0.0.1:{port}/proxy"],
            capture_output=True, text=True, timeout=300, check=False)
        assert res.returncode == 0, res.stderr
    finally:
        os.killpg(server.pid, signal.SIGTERM)
        server.wait(timeout=30)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a stream saved by the viewer has no footer
        reader = RrdReader(live)
        entities = {str(c.entity_path) for c in reader.stream()}
        [rec] = reader.recordings()
    from swarm.scenario import load_scenario

    assert rec.recording_id == load_scenario(tmp_path / "v" / "scenario.yaml").recording_id  # one recording
    assert {"/world/robots/poses", "/agents/r0/ap0/posterior", "/agents/r2/ap0/samples"} <= entities
