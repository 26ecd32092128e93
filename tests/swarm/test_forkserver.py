"""The agents' fork server: a forked ``swarm`` command behaves like one started by ``subprocess``
(exit code, log, command line, signals, a working zenoh session), and a dead server gives
``None`` so the launcher falls back. Real processes, real zenoh."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from swarm.forkserver import ForkedProc, ForkServer, become_subreaper, enabled
from swarm.launcher import child_env
from swarm.transport import Endpoints, free_tcp_locator, open_session
from tests.conftest import SCENARIOS

pytestmark = pytest.mark.integration
CLI = [sys.executable, "-m", "swarm.cli"]
UP_TIMEOUT_S = 60.0


@pytest.fixture
def server(tmp_path: Path) -> Iterator[ForkServer]:
    assert become_subreaper(), "this suite runs on Linux"
    forks = ForkServer(tmp_path / "forkserver.log", child_env())
    yield forks
    forks.close()


def _spawned(forks: ForkServer, argv: list[str], log: Path) -> ForkedProc:
    proc = forks.spawn(argv, log)
    assert proc is not None, (forks.failed, (log.parent / "forkserver.log").read_text())
    return proc


def test_a_forked_command_exits_with_its_code_and_writes_its_log(server: ForkServer, tmp_path: Path) -> None:
    log = tmp_path / "version.log"
    assert _spawned(server, [*CLI, "--version"], log).wait(timeout=UP_TIMEOUT_S) == 0
    assert "swarm" in log.read_text()
    bad = tmp_path / "bad.log"
    code = _spawned(server, [*CLI, "agent", str(tmp_path / "missing.yaml"), "--robot", "r0",
                             "--connect", "tcp/127.0.0.1:1"], bad).wait(timeout=UP_TIMEOUT_S)
    assert code == 2  # SPEC: invalid input exits 2, with the reason in the log
    assert "error:" in bad.read_text()


def _wait_cmdline(pid: int, role: str) -> list[str]:
    import psutil

    deadline = time.monotonic() + UP_TIMEOUT_S
    while time.monotonic() < deadline:
        cl = psutil.Process(pid).cmdline()
        if cl[3:4] == [role]:
            return cl
        time.sleep(0.05)
    raise AssertionError(f"expected the command line of `swarm {role}`, got {cl}")


def test_a_forked_router_serves_zenoh_and_stops_on_signals(server: ForkServer, tmp_path: Path) -> None:
    scenario = str(SCENARIOS / "paper_3robots.yaml")
    loc = free_tcp_locator()
    router = _spawned(server, [*CLI, "router", scenario, "--listen", loc], tmp_path / "router.log")
    assert _wait_cmdline(router.pid, "router")[4] == scenario  # what ps and the tests' process finders see
    assert os.getsid(router.pid) == router.pid  # its own session, as start_new_session gives
    # a client session opens only if the forked router's zenoh runtime is up and answering
    with open_session(Endpoints("client", (), (loc,), False)) as session:
        assert str(session.info.zid())
    os.kill(router.pid, signal.SIGTERM)
    assert router.wait(timeout=UP_TIMEOUT_S) == 0
    other = _spawned(server, [*CLI, "router", scenario, "--listen", free_tcp_locator()], tmp_path / "r2.log")
    _wait_cmdline(other.pid, "router")
    os.kill(other.pid, signal.SIGKILL)
    assert other.wait(timeout=UP_TIMEOUT_S) == -signal.SIGKILL  # as Popen reports it
    running = _spawned(server, [*CLI, "router", scenario, "--listen", free_tcp_locator()], tmp_path / "r3.log")
    with pytest.raises(subprocess.TimeoutExpired):
        running.wait(timeout=0.2)
    os.kill(running.pid, signal.SIGTERM)
    assert running.wait(timeout=UP_TIMEOUT_S) == 0


def test_a_dead_server_gives_no_child_and_says_why(server: ForkServer, tmp_path: Path) -> None:
    server.proc.kill()
    server.proc.wait()
    assert server.spawn([*CLI, "--version"], tmp_path / "v.log") is None
    assert "fork server gave no child" in server.failed
    assert server.spawn([*CLI, "--version"], tmp_path / "v.log") is None  # and stays out of the way


def test_only_swarm_commands_are_forked(server: ForkServer, tmp_path: Path) -> None:
    assert server.spawn([sys.executable, "-c", "pass"], tmp_path / "x.log") is None
    assert not server.failed


def test_the_environment_switch_turns_it_off(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SWARM_FORKSERVER", "0")
    assert not enabled()
    monkeypatch.setenv("SWARM_FORKSERVER", "1")
    assert enabled()
