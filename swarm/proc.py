"""Process hygiene shared by every swarm process: logging, signals, liveliness, stats file."""

from __future__ import annotations

import json
import logging
import os
import resource
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

import zenoh

from swarm.errors import MessageError
from swarm.keys import KeySpace


def setup_logging(name: str, log_file: str | None = None, level: int = logging.INFO) -> logging.Logger:
    handlers: list[logging.Handler] = [logging.StreamHandler(sys.stderr)]
    if log_file:
        Path(log_file).parent.mkdir(parents=True, exist_ok=True)
        handlers = [logging.FileHandler(log_file, mode="a", encoding="utf-8")]
    logging.basicConfig(level=level, handlers=handlers, force=True,
                        format=f"%(asctime)s {name} %(levelname)s %(name)s: %(message)s")
    return logging.getLogger(name)


def install_stop_handlers() -> threading.Event:
    """SIGTERM/SIGINT set the returned event; the main loop checks it and shuts down cleanly."""
    stop = threading.Event()

    def handler(signum: int, _frame: object) -> None:
        logging.getLogger("swarm").info("signal %d: stopping", signum)
        stop.set()

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)
    return stop


def process_usage() -> dict[str, float]:
    """This process's CPU seconds (all threads) and peak resident memory (MB), for the stats file."""
    peak_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # kilobytes on Linux
    return {"cpu_s": time.process_time(), "rss_mb": round(peak_kb / 1024.0, 1)}


def thread_cpu_s() -> dict[str, float]:
    """CPU seconds by thread kind (Linux ``/proc/self/task``): ``main``, ``python`` (the other
    Python threads, e.g. the refit worker: Python 3.11 leaves them the process's name) and each
    named native pool (zenoh's runtimes, e.g. ``rx``, ``tx``, ``net``), digits stripped."""
    import psutil  # here: read once, at exit, and not every process's start needs it

    tasks = Path("/proc/self/task")  # thread names: psutil gives only the times
    if not tasks.is_dir():
        return {}
    pid = os.getpid()
    own = (tasks / str(pid) / "comm").read_text().strip()
    out: dict[str, float] = {}
    for t in psutil.Process().threads():
        try:
            comm = (tasks / str(t.id) / "comm").read_text().strip()
        except OSError:  # the thread ended meanwhile
            continue
        kind = "main" if t.id == pid else "python" if comm == own else comm.rstrip("0123456789-_:")
        out[kind] = out.get(kind, 0.0) + t.user_time + t.system_time
    return {k: round(v, 3) for k, v in sorted(out.items())}


def write_stats(path: str | None, stats: dict[str, Any]) -> None:
    if path:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = p.with_suffix(".tmp")
        tmp.write_text(json.dumps(stats, indent=1, sort_keys=True))
        tmp.replace(p)


class Liveliness:
    """Tracks which ``(role, id)`` tokens are alive under a key space."""

    def __init__(self, session: zenoh.Session, keys: KeySpace) -> None:
        self._lock = threading.Lock()
        self._alive: set[tuple[str, str]] = set()
        self.events: list[tuple[str, str, bool]] = []
        self._version = 0  # liveliness changes seen: alive() is asked every loop turn, they are rare
        self._cache: dict[str, tuple[int, frozenset[str]]] = {}
        self.keys = keys
        self._sub = session.liveliness().declare_subscriber(keys.alive_all(), self._on, history=True)

    def _on(self, sample: zenoh.Sample) -> None:
        try:
            role, ident = self.keys.role_of_alive(str(sample.key_expr))
        except MessageError:
            return
        alive = sample.kind == zenoh.SampleKind.PUT
        with self._lock:
            (self._alive.add if alive else self._alive.discard)((role, ident))
            self.events.append((role, ident, alive))
            self._version += 1

    def alive(self, role: str) -> frozenset[str]:
        hit = self._cache.get(role)
        if hit is not None and hit[0] == self._version:
            return hit[1]
        with self._lock:
            out = self._cache[role] = (self._version, frozenset(i for r, i in self._alive if r == role))
        return out[1]

    def drain_events(self) -> list[tuple[str, str, bool]]:
        with self._lock:
            ev, self.events = self.events, []
        return ev

    def close(self) -> None:
        self._sub.undeclare()


WORLD_RETURN_S = 600.0  # how long the agents and the logger wait for a world that crashed
_log = logging.getLogger("swarm")


class WorldWatch:
    """For the agents and the logger: the run ends when the world has sent its end-of-run mark
    (``ended``, set by the caller) and left. A world that leaves without the mark crashed: keep
    running and wait for it to come back, up to ``timeout_s``."""

    def __init__(self, timeout_s: float) -> None:
        self.timeout_s = timeout_s
        self.ended = False
        self.gone_at: float | None = None

    def on_alive(self, up: bool) -> None:
        if up and self.gone_at is not None:
            _log.info("world back after %.1f s", time.monotonic() - self.gone_at)
        self.gone_at = None if up else time.monotonic()
        if not up:
            _log.info("world left%s", ": finishing what is queued, then stopping" if self.ended
                     else " without its end-of-run mark: waiting for it to come back")

    @property
    def finished(self) -> bool:
        return self.ended and self.gone_at is not None

    def gave_up(self) -> bool:
        if self.ended or self.gone_at is None or time.monotonic() - self.gone_at < self.timeout_s:
            return False
        _log.error("world: expected it back within %.0f s of leaving without its end-of-run mark; "
                  "it did not come back", self.timeout_s)
        return True
