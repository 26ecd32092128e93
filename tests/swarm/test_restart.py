"""Crash and restart: an agent SIGKILLed in the middle of a real-time run comes back, resumes from
its checkpoint and the world's history, and no sample is lost. Real processes, real zenoh."""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from swarm.history import sense_history
from swarm.keys import KeySpace
from swarm.scenario import load_scenario
from tests.procs import cmdline
from tests.swarm.conftest import PAPER

TICKS = 600
KILL_AFTER_LINES = 200  # checkpoint lines (about 200 ticks) before a process is killed
EVERY_TICK = {r: set(range(TICKS)) for r in ("r0", "r1", "r2")}


def _agent(proc: subprocess.Popen[str], robot: str) -> int:
    import psutil

    return next(c.pid for c in psutil.Process(proc.pid).children(recursive=True)
                if "--robot" in (cl := cmdline(c)) and robot in cl)


@contextlib.contextmanager
def _launched(*args: str) -> Iterator[subprocess.Popen[str]]:
    """``swarm run`` in the background, stopped (SIGINT: it stops its children) if a test fails."""
    proc = subprocess.Popen([sys.executable, "-m", "swarm.cli", "run", str(PAPER), "--quiet", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.communicate(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()


def _wait_lines(path: Path, n: int, proc: subprocess.Popen[str], timeout: float = 180) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if path.exists() and path.read_bytes().count(b"\n") >= n:
            return
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    raise AssertionError(f"{path} never reached {n} lines")


def _kill_in_real_time(out: Path, journal: Path, kill: Callable[[subprocess.Popen[str]], None], *sets: str) -> None:
    """A real-time paper run of ``TICKS`` ticks into ``out``; ``kill`` once ``journal`` has
    ``KILL_AFTER_LINES`` lines; the run must still end well."""
    with _launched("--out", str(out), "--set", "clock=realtime", "--set", f"ticks={TICKS}", *sets) as proc:
        _wait_lines(journal, KILL_AFTER_LINES, proc)
        kill(proc)
        stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr + stdout


def test_history_window_is_bounded_and_answers_since() -> None:
    h = sense_history(KeySpace("t"), ticks=5)
    for t in range(12):
        h.add("r0", t, f"s{t}".encode())
    assert h.since("r0", 0) == [f"s{t}".encode() for t in range(7, 12)]
    assert h.since("r0", 10) == [b"s10", b"s11"]
    assert h.since("r1", 0) == []


@pytest.mark.integration
@pytest.mark.timeout(400)
def test_sigkilled_agent_is_restarted_and_loses_no_sample(tmp_path: Path) -> None:
    out = tmp_path / "crash"
    _kill_in_real_time(out, out / "checkpoints" / "r1.jsonl", lambda proc: os.kill(_agent(proc, "r1"), signal.SIGKILL))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["restarts"] == 1
    assert summary["samples_lost"] == 0
    assert summary["ticks_completed"] == TICKS
    stats = json.loads((out / "logs" / "agent-r1.stats.json").read_text())
    # journal lines are samples, a few hyperparameter lines among them
    assert stats["resumed_samples"] >= KILL_AFTER_LINES // 2 and stats["recovered_samples"] > 0
    assert stats["samples"] == TICKS
    # r1's estimates are there at the end, and its peers took it back
    final_from = TICKS - math.ceil(0.1 * TICKS)
    with (out / "estimates.csv").open() as f:
        rows = [r for r in csv.DictReader(f) if int(r["tick"]) >= final_from]
    assert {r["target"] for r in rows if r["observer"] == "r1"} == {"r0", "r2"}
    assert {r["observer"] for r in rows if r["target"] == "r1"} == {"r0", "r2"}
    assert "restart 1" in (out / "logs" / "agent-r1.log").read_text()
    from rerun.chunk import RrdReader

    assert RrdReader(out / "recording.rrd").recordings()  # the dead part has no footer: merged anyway


def _estimates(run: Path) -> dict[tuple[str, str, str], tuple[str, ...]]:
    with (run / "estimates.csv").open() as f:
        return {(r["tick"], r["observer"], r["target"]): tuple(r.values()) for r in csv.DictReader(f)}


def _kill(proc: subprocess.Popen[str], role: str) -> None:
    import psutil

    pid = next(c.pid for c in psutil.Process(proc.pid).children(recursive=True)
               if cmdline(c)[3:4] == [role])  # python -m swarm.cli <role> ...
    os.kill(pid, signal.SIGKILL)


@pytest.mark.integration
@pytest.mark.timeout(400)
def test_world_and_logger_sigkilled_in_lockstep_resume_and_change_no_estimate(tmp_path: Path, paper_run: Path) -> None:
    clean = paper_run
    ticks = load_scenario(clean / "scenario.yaml").ticks
    out = tmp_path / "crash"
    journal = out / "checkpoints" / "world.jsonl"
    with _launched("--out", str(out), "--set", f"ticks={ticks}") as proc:
        _wait_lines(journal, 100, proc)
        _kill(proc, "world")
        _wait_lines(journal, 200, proc)  # the restarted world goes on from its journal
        _kill(proc, "logger")
        stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr + stdout
    summary = json.loads((out / "summary.json").read_text())
    assert summary["restarts"] == 2 and summary["ticks_completed"] == ticks
    launcher = json.loads((out / "logs" / "launcher.stats.json").read_text())
    assert launcher["restarts_by_process"] == {"world": 1, "logger": 1}
    # the world resumed bit for bit, and the restarted logger fetched from the histories what the
    # dead one had not written: every file equals the clean run's
    assert _estimates(out) == _estimates(clean)
    for name in ("truth.csv", "sense.csv", "ap_estimates.csv"):
        assert (out / name).read_text() == (clean / name).read_text(), name
    assert json.loads((out / "logs" / "logger.stats.json").read_text())["recovered"]["estimate"] > 0
    from rerun.chunk import RrdReader

    assert RrdReader(out / "recording.rrd").recordings()


def _ticks_of(run: Path, name: str, who: str) -> dict[str, set[int]]:
    out: dict[str, set[int]] = {}
    with (run / name).open() as f:
        for r in csv.DictReader(f):
            out.setdefault(r[who], set()).add(int(r["tick"]))
    return out


@pytest.mark.integration
@pytest.mark.timeout(400)
def test_sigkilled_logger_in_real_time_recovers_what_was_published_while_it_was_down(tmp_path: Path) -> None:
    out = tmp_path / "logger"
    _kill_in_real_time(out, out / "checkpoints" / "world.jsonl", lambda proc: _kill(proc, "logger"))
    assert json.loads((out / "summary.json").read_text())["restarts"] == 1
    # the world's and the agents' histories filled the gap: every tick's truth and senses
    assert _ticks_of(out, "truth.csv", "robot") == EVERY_TICK
    assert _ticks_of(out, "sense.csv", "robot") == EVERY_TICK
    # and every estimate an agent published: a real-time agent skips only the ticks it counts
    ap = _ticks_of(out, "ap_estimates.csv", "robot")
    for rid in ("r0", "r1", "r2"):
        stats = json.loads((out / "logs" / f"agent-{rid}.stats.json").read_text())
        first = min(ap[rid])
        missing = set(range(first, TICKS)) - ap[rid]
        assert len(missing) <= stats["skipped_ticks"], (rid, sorted(missing))
    recovered = json.loads((out / "logs" / "logger.stats.json").read_text())["recovered"]
    assert recovered["truth"] > 0 and recovered["sense"] > 0 and recovered["estimate"] > 0


@pytest.mark.integration
@pytest.mark.timeout(400)
def test_sigkilled_router_is_restarted_and_the_gap_is_healed_from_the_histories(tmp_path: Path) -> None:
    out = tmp_path / "router"
    _kill_in_real_time(out, out / "checkpoints" / "world.jsonl", lambda proc: _kill(proc, "router"),
                       "--set", "network.mode=client")
    summary = json.loads((out / "summary.json").read_text())
    launcher = json.loads((out / "logs" / "launcher.stats.json").read_text())
    assert launcher["restarts_by_process"] == {"router": 1}
    assert summary["ticks_completed"] == TICKS
    # everything published while no router carried it: learnt by the agents, recorded by the logger
    assert summary["samples_lost"] == 0
    assert _ticks_of(out, "truth.csv", "robot") == EVERY_TICK
    assert _ticks_of(out, "sense.csv", "robot") == EVERY_TICK
    assert sum(json.loads((out / "logs" / f"agent-{r}.stats.json").read_text())["recovered_samples"]
               for r in ("r0", "r1", "r2")) > 0


@pytest.mark.integration
@pytest.mark.timeout(400)
def test_an_agent_that_dies_more_often_than_the_cap_ends_the_run_naming_it(tmp_path: Path) -> None:
    out = tmp_path / "cap"
    journal = out / "checkpoints" / "r1.jsonl"
    with _launched("--out", str(out), "--set", "ticks=100000", "--set", "restart.max_per_process=1") as proc:
        _wait_lines(journal, 50, proc)
        first = _agent(proc, "r1")
        os.kill(first, signal.SIGKILL)
        t0 = time.monotonic()
        while time.monotonic() - t0 < 120:  # until the restarted agent is up and has recovered
            assert proc.poll() is None, proc.communicate()
            try:
                pid = _agent(proc, "r1")
            except StopIteration:
                pid = first
            if pid != first and "recovered" in (out / "logs" / "agent-r1.log").read_text():
                break
            time.sleep(0.1)
        os.kill(_agent(proc, "r1"), signal.SIGKILL)
        _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 1 and "agent-r1" in stderr
    assert json.loads((out / "logs" / "launcher.stats.json").read_text())["restarts"] == 1
