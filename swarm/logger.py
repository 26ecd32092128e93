"""``swarm logger --out DIR``: records truth, sensing and estimates (SPEC section 5 files).

Writes ``truth.csv``, ``sense.csv``, ``estimates.csv``, ``ap_estimates.csv``, ``timing.csv`` and
``recording.rrd`` (the logger's part; agents' parts are merged in by ``swarm run``). Stops when
the last tick's truth and every robot's last estimate are in, when the world leaves, or on
SIGTERM; in every case it flushes the CSV files and closes the recording with its footer.
"""

from __future__ import annotations

import logging
import math
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rerun as rr

from swarm.frames import to_world
from swarm.inbox import Inbox
from swarm.keys import KeySpace
from swarm.messages import Estimate, Sense, Truth
from swarm.proc import Liveliness, install_stop_handlers, write_stats
from swarm.recording import color, ellipse95, log_static_world, open_recording
from swarm.runfiles import CsvSet
from swarm.scenario import Scenario
from swarm.transport import Endpoints, open_session

log = logging.getLogger("logger")


@dataclass(frozen=True)
class LoggerOptions:
    recording_id: str | None = None
    rrd_name: str = "recording.rrd"
    stats_file: str | None = None
    world_grace_s: float = 2.0


class Recorder:
    """Turns validated messages into CSV rows and rerun entities."""

    def __init__(self, sc: Scenario, out: Path, rec: rr.RecordingStream) -> None:
        self.sc = sc
        self.csv = CsvSet(out)
        self.rec = rec
        self.start: dict[str, np.ndarray] = {}
        self.truth: dict[int, Truth] = {}
        self.paths: dict[str, list[tuple[float, float]]] = {}
        self.est_seen: set[tuple[str, int]] = set()
        self.sense_seen: set[tuple[str, int]] = set()
        self.truth_ticks: set[int] = set()
        self.last_tick = -1
        ap = {a.id: a.position for a in sc.access_points}
        log_static_world(rec, (sc.arena.x, sc.arena.y), ap)
        self.ap_world = {k: np.array(v) for k, v in ap.items()}

    def on_truth(self, m: Truth) -> None:
        if m.tick in self.truth_ticks:
            return
        self.truth_ticks.add(m.tick)
        self.truth[m.tick] = m
        self.last_tick = max(self.last_tick, m.tick)
        self.rec.set_time("tick", sequence=m.tick)
        self.csv.truth(m)
        for rid, p in m.robots.items():
            if rid not in self.start:
                self.start[rid] = np.array([p.x, p.y, p.theta])
                self.rec.log("events", rr.TextLog(f"{rid} starts at ({p.x:.2f}, {p.y:.2f})"))
            path = self.paths.setdefault(rid, [])
            path.append((p.x, p.y))
            i = int(rid[1:])
            self.rec.log(f"world/robots/{rid}/pose", rr.Points2D([(p.x, p.y)], radii=[0.055],
                                                                 colors=[color(i)], labels=[rid]))
            if m.tick % 5 == 0:
                self.rec.log(f"world/robots/{rid}/path", rr.LineStrips2D([path], colors=[color(i)]))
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
        self.rec.set_time("tick", sequence=m.tick)
        self.csv.estimate(m)
        self.rec.log(f"timing/hgp_ms/{m.robot}", rr.Scalars(m.timing.hgp_ms))
        self.rec.log(f"timing/cycle_ms/{m.robot}", rr.Scalars(m.timing.cycle_ms))
        start = self.start.get(m.robot)
        truth = self.truth.get(m.tick)
        for ap, e in m.ap.items():
            if start is not None:
                w = to_world(start, (e.x, e.y))
                self.rec.log(f"world/robots/{m.robot}/ap_estimate/{ap}",
                             rr.Points2D([w], radii=[0.025], colors=[color(int(m.robot[1:]))]))
                self.rec.log(f"world/robots/{m.robot}/ap_estimate/{ap}/ellipse",
                             rr.LineStrips2D([ellipse95(start, (e.x, e.y), np.array(e.cov_matrix()))],
                                             colors=[color(int(m.robot[1:]))]))
                if ap in self.ap_world:
                    err = math.dist(w, self.ap_world[ap])
                    self.rec.log(f"metrics/ap_error/{m.robot}/{ap}", rr.Scalars(err))
        for tgt, n in m.neighbors.items():
            if start is not None:
                w = to_world(start, (n.x, n.y))
                self.rec.log(f"world/robots/{m.robot}/sees/{tgt}",
                             rr.Points2D([w], radii=[0.02], colors=[color(int(tgt[1:]))]))
                self.rec.log(f"world/robots/{m.robot}/sees/{tgt}/ellipse",
                             rr.LineStrips2D([ellipse95(start, (n.x, n.y), np.array(n.cov))],
                                             colors=[color(int(tgt[1:]))]))
                if truth is not None and tgt in truth.robots:
                    t = truth.robots[tgt]
                    self.rec.log(f"metrics/rel_error/{m.robot}-{tgt}",
                                 rr.Scalars(math.dist(w, (t.x, t.y))))

    def done(self) -> bool:
        last = self.sc.ticks - 1
        # the last tick's truth, sense and estimates come on three subscriptions in any order
        return last in self.truth_ticks and all((r, last) in self.est_seen and (r, last) in self.sense_seen
                                                for r in self.sc.robots.ids)

    def close(self) -> None:
        self.csv.close()


def main(sc: Scenario, out: Path, ep: Endpoints, opts: LoggerOptions) -> int:
    stop = install_stop_handlers()
    out.mkdir(parents=True, exist_ok=True)
    keys = KeySpace(sc.name)
    inbox = Inbox(keys)
    rec = open_recording(str(out / opts.rrd_name), opts.recording_id or str(uuid.uuid4()))
    recorder = Recorder(sc, out, rec)
    world_gone_at: float | None = None
    try:
        with open_session(ep) as session:
            subs = [session.declare_subscriber(keys.truth, inbox.callback("truth")),
                    session.declare_subscriber(f"{keys.ns}/world/*/sense", inbox.callback("sense")),
                    session.declare_subscriber(keys.all_estimates, inbox.callback("estimate"))]
            alive = Liveliness(session, keys)
            token = session.liveliness().declare_token(keys.alive("logger", "l0"))
            log.info("logger up, writing %s", out)
            while not stop.is_set() and not recorder.done():
                for role, ident, up in alive.drain_events():
                    if role in ("agent", "world"):
                        rec.log("events", rr.TextLog(f"{role} {ident} {'joined' if up else 'left'}"))
                    if role == "world" and not up:
                        world_gone_at = time.monotonic()
                if world_gone_at is not None and time.monotonic() - world_gone_at > opts.world_grace_s:
                    log.info("world left; stopping")
                    break
                got = inbox.take(timeout=0.05)
                if got is None:
                    continue
                channel, msg = got
                if channel == "truth":
                    recorder.on_truth(msg)  # type: ignore[arg-type]
                elif channel == "sense":
                    recorder.on_sense(msg)  # type: ignore[arg-type]
                else:
                    recorder.on_estimate(msg)  # type: ignore[arg-type]
            if inbox.rejected_total:
                rec.log("events", rr.TextLog(f"rejected messages: {dict(inbox.rejected)}",
                                             level=rr.TextLogLevel.WARN))
            token.undeclare()
            for s in subs:
                s.undeclare()
            alive.close()
    finally:
        recorder.close()
        rec.flush()
        rec.disconnect()  # writes the footer: the file is complete
        write_stats(opts.stats_file, {"received": inbox.received, "rejected": inbox.rejected_total,
                                      "sent": 0, "last_tick": recorder.last_tick,
                                      "complete": recorder.done()})
    log.info("logger done (last tick %d)", recorder.last_tick)
    return 0
