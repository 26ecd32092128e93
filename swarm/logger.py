"""``swarm logger --out DIR``: records truth, sensing and estimates (SPEC section 5 files).

Writes ``truth.csv``, ``sense.csv``, ``estimates.csv``, ``ap_estimates.csv``, ``timing.csv`` and
``recording.rrd`` (the logger's part; agents' parts are merged in by ``swarm run``). It drains
everything up to the world's end-of-run mark (``NS/world/end``, sent after the last tick's truth
and senses) however far behind it is, then waits for every live agent's estimate of the last
tick. It also stops when the world leaves without a mark, or on SIGTERM; in every case it writes
the CSV files in canonical order and closes the recording with its footer. A world that leaves
without the mark crashed: the logger waits for it to come back. ``--append`` (a restarted logger)
adds to the files a dead logger left, a torn last row included (canonical order drops it), and
first asks the world and the agents for everything they still hold (:mod:`swarm.history`): what
was published while it was down, and what the dead logger had not yet written. Rows it already
had come again as exact duplicates, which canonical order drops too.
"""

from __future__ import annotations

import logging
import math
import os
import time
from collections.abc import Callable
from collections.abc import Set as AbstractSet
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import rerun as rr
from threadpoolctl import threadpool_limits

from swarm.errors import MessageError
from swarm.faults import silent
from swarm.history import HEAL_ATTEMPTS, HEAL_RETRY_S
from swarm.inbox import Inbox, Raw
from swarm.keys import KeySpace
from swarm.messages import End, Estimate, Sense, Truth, largest_bytes
from swarm.proc import WORLD_RETURN_S, Liveliness, WorldWatch, install_stop_handlers, process_usage, write_stats
from swarm.recording import SwarmView, log_static_world, open_recording
from swarm.runfiles import CsvSet
from swarm.scenario import Scenario
from swarm.status import serve
from swarm.transport import FIFO_CAPACITY, Endpoints, declare_pulled, open_session, query_all

if TYPE_CHECKING:
    import zenoh

log = logging.getLogger("logger")
LOGGER_NICE = 10
PULL_BATCH = 2000  # messages taken per turn
# what may wait for the logger, per channel, counted in the channel's longest message of the run
# (messages.largest_bytes): each channel's zenoh FIFO holds that many bytes' worth. Full, it
# holds the senders back (blocking congestion control: they wait, nothing is dropped); the turns
# that found a full batch waiting are counted (``backlogged_turns``)
BACKLOG_BYTES_PER_CHANNEL = 64 * 1024 * 1024
MIN_FIFO = 256  # samples: even a channel of huge messages keeps a few ticks' worth
PULL_IDLE_S = 0.01  # nothing queued: look again after this
VIS_ROBOTS_PER_TICK = 5
GAP_LAG_TICKS = 100  # a gap in the truth: fetch from this many ticks before it (agents' estimates lag)


@dataclass(frozen=True)
class LoggerOptions:
    recording_id: str | None = None
    rrd_name: str = "recording.rrd"
    stats_file: str | None = None
    world_timeout_s: float = WORLD_RETURN_S  # a world that left without its end mark crashed: wait this long
    append: bool = False  # a restarted logger: add to the run folder's files
    viewer_url: str | None = None  # stream the recording live to this rerun viewer too
    # after the end mark and every live agent's last estimate: this long without a message
    # (an agent's last estimate and its leaving travel on different zenoh channels)
    quiet_s: float = 0.5


class Recorder:
    """Turns validated messages into CSV rows (everything) and the recording (:class:`SwarmView`)."""

    def __init__(self, sc: Scenario, out: Path, rec: rr.RecordingStream, append: bool = False) -> None:
        self.sc = sc
        self.csv = CsvSet(out, append=append)
        self.rec = rec
        self.est_seen: set[tuple[str, int]] = set()
        self.sense_seen: set[tuple[str, int]] = set()
        self.truth_ticks: set[int] = set()
        self.last_tick = -1
        self.gap_from: int | None = None
        self.end: End | None = None
        ap = {a.id: a.position for a in sc.access_points}
        log_static_world(rec, (sc.arena.x, sc.arena.y), ap,
                         [(w.start, w.end, w.loss_db) for w in sc.radio.walls])
        # the recording draws every tick of a small swarm, every k-th of a big one (the CSV files
        # always hold everything)
        every = max(1, math.ceil(sc.robots.count / VIS_ROBOTS_PER_TICK))
        self.view = SwarmView(rec, sc.robots.ids, {k: np.array(v) for k, v in ap.items()}, every)

    def on_truth(self, m: Truth) -> None:
        if m.tick in self.truth_ticks:
            return
        if not self.truth_ticks:
            for rid, p in m.robots.items():
                self.rec.set_time("tick", sequence=m.tick)
                self.rec.log("events", rr.TextLog(f"{rid} starts at ({p.x:.2f}, {p.y:.2f})"))
        if self.last_tick >= 0 and m.tick > self.last_tick + 1:
            self.gap_from = self.last_tick + 1  # a link was down: the main loop fetches the gap
        self.truth_ticks.add(m.tick)
        self.last_tick = max(self.last_tick, m.tick)
        self.csv.truth(m)
        self.view.on_truth(m.tick, {r: (p.x, p.y, p.theta) for r, p in m.robots.items()})
        self.csv.flush()

    def on_sense(self, m: Sense) -> None:
        key = (m.robot, m.tick)
        if key in self.sense_seen:
            return  # the world re-sent this tick
        self.sense_seen.add(key)
        self.csv.sense(m)

    def on_estimate(self, m: Estimate) -> None:
        key = (m.robot, m.tick)
        if key in self.est_seen:
            return  # a re-send of the same tick
        self.est_seen.add(key)
        self.csv.estimate(m)
        self.view.on_estimate(m)

    def on_end(self, m: End) -> None:
        self.end = m

    def waiting_for(self, alive_agents: AbstractSet[str]) -> set[str]:
        """After the end mark: the live agents whose estimate of the last tick is not in yet."""
        if self.end is None:
            return set(self.sc.robots.ids)
        last = self.end.ticks_completed - 1
        # a robot whose last sense the fault model dropped never estimates the last tick
        return {r for r in alive_agents & set(self.sc.robots.ids) if (r, last) not in self.est_seen
                and not silent(self.sc, int(r[1:]), last)}

    def close(self) -> None:
        self.view.close()
        self.csv.close()


def recover(session: zenoh.Session, keys: KeySpace, inbox: Inbox, handlers: dict[str, Callable[[Any], None]],
            since: int = 0) -> dict[str, int]:
    """Record everything the histories still hold from tick ``since`` on (a restarted logger: all
    of it), validated as if it came live (the reply's key names the robot, checked against the
    body); counts per channel."""
    asks: list[tuple[str, str, Callable[[str], str]]] = [
        (keys.truth_history, "truth", lambda k: keys.truth),
        (keys.all_history, "sense", lambda k: keys.sense(keys.robot_of(k, "history"))),
        (keys.all_estimate_history, "estimate", lambda k: keys.estimate(keys.robot_of(k, "estimates"))),
    ]
    counts = {}
    for selector, channel, live_key in asks:
        msgs: list[Truth | Sense | Estimate] = []  # the history channels asked for above
        for key, payload in query_all(session, f"{selector}?since={since}"):
            try:
                raw = Raw(channel, live_key(key), payload)
            except MessageError:
                inbox.rejected["history key"] += 1
                continue
            if isinstance(m := inbox.validate(raw), Truth | Sense | Estimate):
                msgs.append(m)
        for m in sorted(msgs, key=lambda m: m.tick):
            handlers[channel](m)
        counts[channel] = len(msgs)
    return counts


def heal_gap(recorder: Recorder, fetch: Callable[[int], dict[str, int]], recovered: dict[str, int]) -> None:
    """A gap in the truth (a link or the router was down): fetch the histories from a little before
    it (estimates trail the truth), again until the gap's first tick is in (the world's queryable
    may reach us a moment after its messages); counts added to ``recovered``."""
    gap, recorder.gap_from = recorder.gap_from, None
    assert gap is not None
    for _ in range(HEAL_ATTEMPTS):
        for k, n in fetch(max(0, gap - GAP_LAG_TICKS)).items():
            recovered[k] = recovered.get(k, 0) + n
        if gap in recorder.truth_ticks:
            break
        time.sleep(HEAL_RETRY_S)
    log.log(logging.INFO if gap in recorder.truth_ticks else logging.WARNING,
            "ticks from %d missing: %s, recovered so far %s", gap,
            "healed" if gap in recorder.truth_ticks else "not in the histories", recovered)


def backlog_capacity(sc: Scenario) -> dict[str, tuple[int, int]]:
    """Per channel the logger pulls: (FIFO capacity in samples, its longest message in bytes),
    the capacity holding BACKLOG_BYTES_PER_CHANNEL of those."""
    aps = [ap.id for ap in sc.access_points]
    out = {}
    for channel in ("truth", "sense", "end", "estimate"):
        size = largest_bytes(channel, list(sc.robots.ids), aps)
        out[channel] = (max(MIN_FIFO, min(FIFO_CAPACITY, BACKLOG_BYTES_PER_CHANNEL // size)), size)
    return out


def main(sc: Scenario, out: Path, ep: Endpoints, opts: LoggerOptions) -> int:
    threadpool_limits(limits=1)  # one BLAS thread, whoever started this process
    stop = install_stop_handlers()
    # the logger may lag (it drains everything up to the end mark): the clock and the agents
    # come first on a busy machine
    os.nice(LOGGER_NICE)
    out.mkdir(parents=True, exist_ok=True)
    keys = KeySpace(sc.ns_name)
    inbox = Inbox(keys, maxsize=0)  # unbounded: a slow logger falls behind, it never drops
    rec = open_recording(str(out / opts.rrd_name), opts.recording_id or sc.recording_id, viewer_url=opts.viewer_url)
    recorder = Recorder(sc, out, rec, append=opts.append)
    handlers: dict[str, Callable[[Any], None]] = {
        "truth": recorder.on_truth, "sense": recorder.on_sense, "estimate": recorder.on_estimate,
        "end": recorder.on_end}
    world = WorldWatch(opts.world_timeout_s)
    recovered: dict[str, int] = {}
    last_msg = time.monotonic()
    backlogged = 0
    capacity = backlog_capacity(sc)
    try:
        with open_session(ep) as session:
            # everything waits in zenoh's FIFOs and is pulled in batches: no thread woken per
            # message (a big swarm sends the logger thousands a second)
            pulled = {"truth": keys.truth, "sense": f"{keys.ns}/world/*/sense", "end": keys.end,
                      "estimate": keys.all_estimates}
            subs = []
            for channel, key in pulled.items():
                subs.append(declare_pulled(session, key, capacity=capacity[channel][0]))
                inbox.pull(channel, subs[-1])
            alive = Liveliness(session, keys)
            token = session.liveliness().declare_token(keys.alive("logger", "l0"))
            status = serve(session, keys, "logger", "l0", lambda: recorder.last_tick)
            if opts.append:  # subscribed first: nothing falls between the histories and the live messages
                recovered = recover(session, keys, inbox, handlers)
                log.info("recovered %s messages from the histories", recovered)
            log.info("logger up, writing %s", out)
            while not stop.is_set():
                for role, ident, up in alive.drain_events():
                    if role in ("agent", "world"):
                        rec.log("events", rr.TextLog(f"{role} {ident} {'joined' if up else 'left'}"))
                    if role == "world":
                        world.on_alive(up)
                got = inbox.take_ready(PULL_BATCH)
                backlogged += len(got) == PULL_BATCH
                for channel, msg in got:
                    handlers[channel](msg)
                if recorder.gap_from is not None:
                    heal_gap(recorder, lambda since: recover(session, keys, inbox, handlers, since), recovered)
                if got:
                    last_msg = time.monotonic()
                    continue
                stop.wait(PULL_IDLE_S)
                quiet = time.monotonic() - last_msg
                if recorder.end is not None and (not recorder.waiting_for(alive.alive("agent"))
                                                 and quiet > opts.quiet_s):
                    log.info("end of run (%d ticks) and everything before it written",
                             recorder.end.ticks_completed)
                    break
                world.ended = recorder.end is not None
                if quiet > opts.quiet_s and world.gave_up():
                    log.warning("stopping at tick %d", recorder.last_tick)
                    break
            if inbox.rejected_total:
                rec.log("events", rr.TextLog(f"rejected messages: {dict(inbox.rejected)}",
                                             level=rr.TextLogLevel.WARN))
            token.undeclare()
            status.undeclare()
            for s in subs:
                s.undeclare()
            alive.close()
    finally:
        recorder.close()
        rec.flush()
        rec.disconnect()  # writes the footer: the file is complete
        write_stats(opts.stats_file, {"received": inbox.received, "rejected": inbox.rejected_total,
                                      "sent": 0, "last_tick": recorder.last_tick,
                                      "complete": recorder.end is not None, "recovered": recovered,
                                      "backlogged_turns": backlogged,
                                      "backlog_bound_bytes": {c: n * b for c, (n, b) in capacity.items()},
                                      **process_usage()})
    log.info("logger done (last tick %d)", recorder.last_tick)
    return 0
