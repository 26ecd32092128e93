"""A child of ours ends with its parent, even a SIGKILLed one: a bare child, and a whole
``swarm run`` (launcher, fork server, world, agents, logger) under a killed bench-like parent."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import psutil
import pytest

from swarm.lifeline import ORPHAN_EXIT, PARENT_ENV, parented_env
from tests.procs import ROOT, cmdline, wait_until
from tests.swarm.conftest import PAPER

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")

CHILD = "from swarm.lifeline import die_with_parent; import time; print(die_with_parent(), flush=True); time.sleep(600)"
# a parent that starts ARGV with parented_env, prints the child's pid and waits for it
PARENT = ("import subprocess, sys; from swarm.lifeline import parented_env; "
          "p = subprocess.Popen(sys.argv[1:], env=parented_env(), stdout=subprocess.DEVNULL, "
          "stderr=subprocess.DEVNULL, cwd={root!r}); print(p.pid, flush=True); p.wait()")
EXIT_TIMEOUT_S = 60.0


def _parent(argv: list[str]) -> tuple[subprocess.Popen[str], int]:
    parent = subprocess.Popen([sys.executable, "-c", PARENT.format(root=str(ROOT)), *argv], cwd=ROOT,
                              stdout=subprocess.PIPE, text=True)
    assert parent.stdout is not None
    return parent, int(parent.stdout.readline())


def test_child_gets_sigterm_when_its_parent_is_killed() -> None:
    parent, pid = _parent([sys.executable, "-c", CHILD])
    child = psutil.Process(pid)
    wait_until(lambda: child.ppid() == parent.pid, "the child started", 30)
    parent.kill()
    parent.wait()
    child.wait(timeout=EXIT_TIMEOUT_S)  # raises TimeoutExpired if it lives on
    assert not psutil.pid_exists(pid) or child.status() == psutil.STATUS_ZOMBIE


def test_child_of_a_parent_already_gone_exits() -> None:
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    env = dict(os.environ) | {PARENT_ENV: str(gone.pid)}
    res = subprocess.run([sys.executable, "-c", CHILD], env=env, cwd=ROOT, capture_output=True, text=True,
                         timeout=EXIT_TIMEOUT_S, check=False)
    assert res.returncode == ORPHAN_EXIT
    assert f"expected parent process {gone.pid}" in res.stderr


def test_without_the_variable_nothing_is_asked() -> None:
    env = {k: v for k, v in os.environ.items() if k != PARENT_ENV}
    res = subprocess.run([sys.executable, "-c", "from swarm.lifeline import die_with_parent; print(die_with_parent())"],
                         env=env, cwd=ROOT, capture_output=True, text=True, timeout=EXIT_TIMEOUT_S, check=True)
    assert res.stdout.strip() == "False"


def test_parented_env_names_this_process() -> None:
    assert parented_env({"A": "1"}) == {"A": "1", PARENT_ENV: str(os.getpid())}


@pytest.mark.integration
@pytest.mark.timeout(300)
def test_a_killed_parent_takes_a_whole_run_with_it(tmp_path: Path) -> None:
    """A bench-like parent SIGKILLed mid-run: the launcher gets SIGTERM and stops everything it
    started (fork server, forked agents, world, logger); nothing of the run is left running."""
    out = tmp_path / "run"
    parent, launcher_pid = _parent([sys.executable, "-m", "swarm.cli", "run", str(PAPER), "--quiet", "--out", str(out),
                                    "--set", "clock=realtime", "--set", "ticks=100000"])
    launcher = psutil.Process(launcher_pid)

    def agents_up() -> bool:
        kids = launcher.children(recursive=True)
        return sum(1 for k in kids if "--robot" in cmdline(k)) == 3 and (out / "truth.csv").exists()

    wait_until(agents_up, "the run's three agents and its truth.csv", 180)
    tree = [launcher, *launcher.children(recursive=True)]
    parent.send_signal(signal.SIGKILL)
    parent.wait()
    _gone, alive = psutil.wait_procs(tree, timeout=EXIT_TIMEOUT_S * 2)
    for p in alive:  # leave nothing behind whatever the assertion says
        p.kill()
    assert not alive, f"expected every process of the run gone, found {[cmdline(p) for p in alive]}"
    assert (out / "truth.csv").read_text().startswith("tick,")

