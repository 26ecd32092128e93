"""The one place where inbound zenoh samples are validated.

zenoh callbacks only enqueue raw ``(channel, key, bytes)``; the process's main loop calls
:meth:`Inbox.take` which decodes, checks that the body's robot matches the key, counts and
rate-limit-logs rejects. A rejected message never raises out of here.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections import Counter
from dataclasses import dataclass
from typing import Any

from swarm.errors import MessageError
from swarm.keys import KeySpace
from swarm.messages import Cmd, End, Estimate, Gossip, MapSummary, Message, Sense, Truth, decode

log = logging.getLogger(__name__)

# channel name -> (message type, key kind whose robot must equal body.robot, or None)
CHANNELS: dict[str, tuple[type, str | None]] = {
    "sense": (Sense, "sense"),
    "truth": (Truth, None),
    "cmd": (Cmd, "cmd"),
    "gossip": (Gossip, "gossip"),
    "estimate": (Estimate, "estimate"),
    "end": (End, None),
    "map": (MapSummary, "map"),
}


@dataclass(frozen=True)
class Raw:
    channel: str
    key: str
    payload: bytes
    source: bytes | None = None  # the sender's zenoh session id, from the sample's attachment


def _source(sample: Any) -> bytes | None:
    att = getattr(sample, "attachment", None)
    return att.to_bytes() if att is not None else None


# Without TLS nothing proves who sent a message, but two zenoh sessions speaking for one robot at
# the same time are visible: each agent attaches its session id to its gossip.
SOURCE_TRACKED = ("gossip",)
SOURCE_WINDOW_S = 5.0


class RateLimitedLog:
    """Log at most ``burst`` lines per ``period`` seconds; count the rest."""

    def __init__(self, logger: logging.Logger, period: float = 5.0, burst: int = 5) -> None:
        self._log = logger
        self._period = period
        self._burst = burst
        self._window = 0.0
        self._count = 0
        self.suppressed = 0

    def warning(self, msg: str, *args: Any) -> None:
        now = time.monotonic()
        if now - self._window > self._period:
            if self.suppressed:
                self._log.warning("%d similar messages suppressed", self.suppressed)
            self._window, self._count, self.suppressed = now, 0, 0
        if self._count < self._burst:
            self._count += 1
            self._log.warning(msg, *args)
        else:
            self.suppressed += 1


def _hex(source: bytes | None) -> str:
    return source.hex()[:12] if source else "none"


class Inbox:
    """Thread-safe queue of raw samples plus validation and counters."""

    def __init__(self, keys: KeySpace, maxsize: int = 100_000) -> None:
        self.keys = keys
        # a SimpleQueue (C, no condition variable): the main loop waits on it every turn, and
        # queue.Queue's locking was a twentieth of a 50-robot agent's main thread
        self._q: queue.SimpleQueue[Raw] = queue.SimpleQueue()
        self._maxsize = maxsize  # 0: unbounded
        self._lock = threading.Lock()
        self.received = 0
        self.rejected: Counter[str] = Counter()
        self._warn = RateLimitedLog(log)
        self._pulls: list[tuple[str, Any, bool]] = []
        self._sources: dict[str, tuple[bytes | None, float]] = {}
        self.second_sources: Counter[str] = Counter()
        self.superseded = 0

    def callback(self, channel: str):
        """A zenoh subscriber callback that only enqueues (never blocks zenoh's thread long)."""

        def on_sample(sample: Any) -> None:
            if self._maxsize and self._q.qsize() >= self._maxsize:
                with self._lock:
                    self.rejected["overflow"] += 1
                return
            self._q.put(Raw(channel, str(sample.key_expr), sample.payload.to_bytes(), _source(sample)))

        return on_sample

    def validate(self, raw: Raw) -> Message | None:
        """Decode and check one raw sample; None (counted and logged) when rejected."""
        self.received += 1
        kind, key_kind = CHANNELS[raw.channel]
        try:
            msg = decode(raw.payload, kind)
            if key_kind is not None:
                robot = self.keys.robot_of(raw.key, key_kind)
                if msg.robot != robot:
                    raise MessageError(
                        f"{raw.channel}.robot: expected {robot} (from key), got {msg.robot}"
                    )
        except MessageError as exc:
            self.rejected[raw.channel] += 1
            self._warn.warning("rejected %s on %s: %s", raw.channel, raw.key, exc)
            return None
        if raw.channel in SOURCE_TRACKED:
            self._check_source(msg.robot, raw.source)
        return msg

    def _check_source(self, robot: str, source: bytes | None) -> None:
        """Count (and rate-limit-log) a robot heard from two sessions within ``SOURCE_WINDOW_S``
        (a restarted agent's new session, after a silence, is not a second source)."""
        now = time.monotonic()
        seen = self._sources.get(robot)
        if seen is not None and seen[0] != source and now - seen[1] < SOURCE_WINDOW_S:
            self.second_sources[robot] += 1
            self._warn.warning("%s: gossip from a second source (session %s, was %s): another node speaks "
                               "for this robot", robot, _hex(source), _hex(seen[0]))
        if seen is None or seen[0] == source or now - seen[1] >= SOURCE_WINDOW_S:
            self._sources[robot] = (source, now)

    def take(self, timeout: float | None) -> tuple[str, Message] | None:
        """Next valid message as ``(channel, message)``, or None on timeout/rejection."""
        try:
            raw = self._q.get(timeout=timeout)
        except queue.Empty:
            return None
        msg = self.validate(raw)
        return None if msg is None else (raw.channel, msg)

    def pull(self, channel: str, subscriber: Any, latest_only: bool = False) -> None:
        """Also read ``channel`` from a subscriber declared with a zenoh FIFO handler: its samples
        wait in zenoh until :meth:`take_ready` pulls them, with no Python thread woken per sample
        (a callback costs two thread switches a message, which a busy 2-core machine feels).
        ``latest_only``: of the samples pulled in one turn, only each key's last is validated
        (the others are counted in ``superseded``)."""
        self._pulls.append((channel, subscriber, latest_only))

    def take_ready(self, limit: int) -> list[tuple[str, Message]]:
        """Up to ``limit`` valid messages already queued or pulled, without waiting."""
        raws: list[Raw] = []
        q = self._q
        while len(raws) < limit and not q.empty():
            raws.append(q.get_nowait())  # the main loop is the only consumer: it is there
        for channel, sub, latest_only in self._pulls:
            got: list[Raw] = []
            while len(raws) + len(got) < limit:
                sample = sub.try_recv()
                if sample is None:
                    break
                got.append(Raw(channel, str(sample.key_expr), sample.payload.to_bytes(), _source(sample)))
            if latest_only:
                newest = {r.key: r for r in got}  # a publisher's samples arrive in order
                self.superseded += len(got) - len(newest)
                got = list(newest.values())
            raws += got
        out: list[tuple[str, Message]] = []
        for raw in raws:
            msg = self.validate(raw)
            if msg is not None:
                out.append((raw.channel, msg))
        return out

    @property
    def pending(self) -> int:
        """Raw samples queued, not yet taken."""
        return self._q.qsize()

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())
