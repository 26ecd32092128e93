"""Bounded windows of the payloads a process published, answering ``?since=<tick>`` queries.

A process that was down asks for what it missed: a restarted agent its senses
(``NS/world/<robot>/history``), a restarted logger the senses, the truth
(``NS/world/truth_history``) and every agent's estimates (``NS/agent/<robot>/estimates``). The
payloads are the very bytes that were published, so a recovered message is a re-sent one.
Appended by a process's loop, read by zenoh's callback thread: a lock between the two.
"""

from __future__ import annotations

import collections
import threading
from collections.abc import Callable

import zenoh

from swarm.errors import MessageError
from swarm.keys import KeySpace
from swarm.transport import JSON

# A process that sees a gap asks again until it is filled: a router coming back re-declares the
# world's queryable a moment after its publications flow again.
HEAL_ATTEMPTS, HEAL_RETRY_S = 10, 0.2


class History:
    """The last ``ticks`` payloads of each series (a robot id, or ``truth``).

    ``series_of`` names the series a query's key asks for (raising :class:`MessageError` for a
    malformed key) and ``key_of`` the key a series' replies carry."""

    def __init__(self, ticks: int, series_of: Callable[[str], str], key_of: Callable[[str], str],
                 usage: str) -> None:
        self._lock = threading.Lock()
        self._series: dict[str, collections.deque[tuple[int, bytes]]] = {}
        self._ticks = ticks
        self._series_of, self._key_of, self._usage = series_of, key_of, usage
        self.answered = 0

    def add(self, series: str, tick: int, payload: bytes) -> None:
        with self._lock:
            q = self._series.setdefault(series, collections.deque(maxlen=max(self._ticks, 1)))
            if self._ticks > 0:
                q.append((tick, payload))

    def since(self, series: str, tick: int) -> list[bytes]:
        with self._lock:
            return [p for t, p in self._series.get(series, ()) if t >= tick]

    def on_query(self, query: zenoh.Query) -> None:
        key = str(query.key_expr)
        try:
            # a wildcard (a restarted logger asking for every robot) gets every series
            wanted = self.series() if "*" in key else [self._series_of(key)]
            since = int(query.parameters.get("since") or 0)
        except (MessageError, ValueError) as exc:
            query.reply_err(f"expected {self._usage}: {exc}")
            return
        for series in wanted:
            for payload in self.since(series, since):
                query.reply(self._key_of(series), payload, encoding=JSON)
        self.answered += 1

    def series(self) -> list[str]:
        with self._lock:
            return sorted(self._series)


def sense_history(keys: KeySpace, ticks: int) -> History:
    """The world's senses per robot: ``NS/world/<robot>/history``."""
    return History(ticks, lambda k: keys.robot_of(k, "history"), keys.history,
                   f"{keys.ns}/world/<robot>/history?since=<tick>")


TRUTH = "truth"


def truth_history(keys: KeySpace, ticks: int) -> History:
    """The world's truth messages: ``NS/world/truth_history``."""
    return History(ticks, lambda k: TRUTH, lambda s: keys.truth_history, f"{keys.truth_history}?since=<tick>")


def estimate_history(keys: KeySpace, robot: str, ticks: int) -> History:
    """One agent's own estimates: ``NS/agent/<robot>/estimates``."""
    return History(ticks, lambda k: robot, keys.estimate_history, f"{keys.estimate_history(robot)}?since=<tick>")
