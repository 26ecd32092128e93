"""Helpers for tests that start real OS processes on loopback."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import psutil

ROOT = Path(__file__).resolve().parents[1]


def wait_listening(entry: str, proc: subprocess.Popen, timeout: float = 60.0) -> None:
    """Until a process's TCP locator accepts a connection (or the process died)."""
    host, port = entry[4:].rsplit(":", 1)
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout and proc.poll() is None:
        try:
            socket.create_connection((host, int(port)), timeout=1.0).close()
            return
        except OSError:
            time.sleep(0.1)
    raise AssertionError(f"{entry}: expected it listening within {timeout} s, got exit {proc.poll()}")


def start(args: list[str], log: Path) -> subprocess.Popen[bytes]:
    """``python -m swarm.cli ARGS`` with its output in ``log``."""
    with log.open("wb") as f:
        return subprocess.Popen([sys.executable, "-m", "swarm.cli", *args], stdout=f, stderr=subprocess.STDOUT,
                                cwd=ROOT)


def stop_all(procs: list[subprocess.Popen[bytes]]) -> None:
    for p in procs:
        if p.poll() is None:
            p.terminate()
            p.wait(timeout=20)


def wait_until(cond: Callable[[], object], what: str, timeout: float = 60.0,
               seen: Callable[[], object] | None = None) -> None:
    """Until ``cond()`` holds, polling; fails naming ``what`` (and ``seen()``) after ``timeout``."""
    t0 = time.monotonic()
    while not cond():
        assert time.monotonic() - t0 < timeout, f"expected {what} within {timeout} s" + (
            f" (have {seen()})" if seen else "")
        time.sleep(0.05)


def cmdline(p: psutil.Process) -> list[str]:
    """A process's command line; empty for one gone or not reaped yet (a zombie)."""
    try:
        return p.cmdline()
    except psutil.Error:
        return []
