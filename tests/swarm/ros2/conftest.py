"""Shared pieces of the ROS 2 tests: the scenario, a router process, loopback clients."""

from __future__ import annotations

import csv
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from swarm.keys import KeySpace
from swarm.transport import free_tcp_locator
from tests.procs import start, stop_all, wait_listening, wait_until
from tests.swarm.conftest import PAPER

TICKS = 40
SETS = ["--set", f"ticks={TICKS}", "--set", "metrics.warmup_ticks=5", "--set", "network.mode=client",
        "--set", "ros2.enabled=true"]
NS2 = "paper_3robots"
DT = 0.033
KEYS = KeySpace("paper-3robots")  # the scenario's key space (its name; the ROS 2 namespace is NS2)


@pytest.fixture
def router(tmp_path: Path) -> Iterator[str]:
    entry = free_tcp_locator()
    proc = start(["router", str(PAPER), *SETS, "--listen", entry], tmp_path / "router.log")
    try:
        wait_listening(entry, proc)
        yield entry
    finally:
        stop_all([proc])


def until_matched(session: zenoh.Session, key: str, timeout: float = 60.0) -> None:
    """Until a subscriber's declaration of ``key`` has reached ``session`` (a publisher there matches)."""
    pub = session.declare_publisher(key)
    wait_until(lambda: pub.matching_status.matching, f"a subscriber of {key}", timeout)
    pub.undeclare()


def client(entry: str) -> list[str]:
    return ["--mode", "client", "--connect", entry, "--listen-none"]


def read_rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def wait_alive(session: zenoh.Session, robots: list[str], timeout: float = 120.0) -> None:
    """Until every agent's liveliness token is up (each declares it after its subscriptions)."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        got = {str(r.ok.key_expr).rsplit("/", 1)[-1] for r in session.liveliness().get(KEYS.alive_all("agent"))
               if r.ok is not None}
        if set(robots) <= got:
            return
        time.sleep(0.2)
    raise AssertionError(f"agents {robots}: expected alive within {timeout} s")
