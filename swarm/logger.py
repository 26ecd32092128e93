"""``swarm logger --out DIR``: records truth, sensing and estimates (SPEC section 5 files).

Writes ``truth.csv``, ``sense.csv``, ``estimates.csv``, ``ap_estimates.csv``, ``timing.csv`` and
``recording.rrd`` (the logger's part; agents' parts are merged in by ``swarm run``). It drains
everything up to the world's end-of-run mark (``NS/world/end``, sent after the last tick's truth
and senses) however far behind it is, then waits for every live agent's estimate of the last
tick. It also stops when the world leaves without a mark, or on SIGTERM; in every case it writes
the CSV files in canonical order and closes the recording with its footer.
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

from swarm.frames import frame_to_world, to_world
from swarm.inbox import Inbox
from swarm.keys import KeySpace
from swarm.messages import End, Estimate, Sense, Truth
from swarm.proc import Liveliness, install_stop_handlers, process_usage, write_stats
from swarm.recording import color, ellipse95, ellipses95, log_static_world, open_recording
from swarm.runfiles import CsvSet
from swarm.scenario import Scenario
from swarm.transport import Endpoints, declare_pulled, open_session

log = logging.getLogger("logger")
PULL_BATCH = 2000  # messages taken per turn
PULL_IDLE_S = 0.01  # nothing queued: look again after this
VIS_ROBOTS_PER_TICK = 3
PATH_EVERY_TICKS = 5
ELLIPSE_EVERY_TICKS = 3  # neighbours' 95 % ellipses: N(N-1) polylines a tick would swamp the file


@dataclass(frozen=True)
class LoggerOptions:
    recording_id: str | None = None
    rrd_name: str = "recording.rrd"
    stats_file: str | None = None
    world_grace_s: float = 2.0
    # after the end mark and every live agent's last estimate: this long without a message
    # (an agent's last estimate and its leaving travel on different zenoh channels)
    quiet_s: float = 0.5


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
        self.end: End | None = None
        # the recording shows every tick of a small swarm, every k-th of a big one (the CSV files
        # always hold everything): rerun costs the logger about 0.1 ms per entity logged
        self.vis_every = max(1, math.ceil(sc.robots.count / VIS_ROBOTS_PER_TICK))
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
                self._static_style(rid)
            if m.tick % self.vis_every:
                continue
            path = self.paths.setdefault(rid, [])
            path.append((p.x, p.y))
            i = int(rid[1:])
            self.rec.log(f"world/robots/{rid}/pose", rr.Points2D([(p.x, p.y)]))
            if m.tick % (PATH_EVERY_TICKS * self.vis_every) == 0:
                self.rec.log(f"world/robots/{rid}/path", rr.LineStrips2D([path], colors=[color(i)]))
        self.csv.flush()

    def _static_style(self, rid: str) -> None:
        """Colours, sizes and labels once (static): per-tick logs then carry positions only,
        which costs rerun a third as much."""
        c = [color(int(rid[1:]))]
        self.rec.log(f"world/robots/{rid}/pose", rr.Points2D.from_fields(radii=[0.055], colors=c, labels=[rid]),
                     static=True)
        for ap in self.ap_world:
            self.rec.log(f"world/robots/{rid}/ap_estimate/{ap}", rr.Points2D.from_fields(radii=[0.025], colors=c),
                         static=True)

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
        if m.tick % self.vis_every:
            return
        self.rec.log(f"timing/hgp_ms/{m.robot}", rr.Scalars(m.timing.hgp_ms))
        self.rec.log(f"timing/cycle_ms/{m.robot}", rr.Scalars(m.timing.cycle_ms))
        start = self.start.get(m.robot)
        truth = self.truth.get(m.tick)
        for ap, e in m.ap.items():
            if start is not None:
                w = to_world(start, (e.x, e.y))
                self.rec.log(f"world/robots/{m.robot}/ap_estimate/{ap}", rr.Points2D([w]))
                self.rec.log(f"world/robots/{m.robot}/ap_estimate/{ap}/ellipse",
                             rr.LineStrips2D([ellipse95(start, (e.x, e.y), np.array(e.cov_matrix()))],
                                             colors=[color(int(m.robot[1:]))]))
                if ap in self.ap_world:
                    err = math.dist(w, self.ap_world[ap])
                    self.rec.log(f"metrics/ap_error/{m.robot}/{ap}", rr.Scalars(err))
        self._log_neighbors(m, start, truth)

    def _log_neighbors(self, m: Estimate, start: np.ndarray | None, truth: Truth | None) -> None:
        """All of one observer's neighbour estimates as one batch per entity (per-pair entities
        cost N^2 log calls a tick, which a 50-robot run cannot afford)."""
        if start is None or not m.neighbors:
            return
        tgts = sorted(m.neighbors, key=lambda r: int(r[1:]))
        own = np.array([(m.neighbors[t].x, m.neighbors[t].y) for t in tgts])
        pts = frame_to_world(start, own)
        cols = [color(int(t[1:])) for t in tgts]
        base = f"world/robots/{m.robot}/sees"
        self.rec.log(base, rr.Points2D(pts, radii=[0.02], colors=cols, labels=tgts))
        if m.tick % (ELLIPSE_EVERY_TICKS * self.vis_every) == 0:
            covs = np.array([m.neighbors[t].cov for t in tgts])
            self.rec.log(f"{base}/ellipses", rr.LineStrips2D(ellipses95(start, own, covs), colors=cols))
        if truth is not None:
            e2 = [math.dist(w, (truth.robots[t].x, truth.robots[t].y)) ** 2
                  for t, w in zip(tgts, pts.tolist(), strict=True) if t in truth.robots]
            if e2:
                self.rec.log(f"metrics/rel_error/{m.robot}", rr.Scalars(math.sqrt(sum(e2) / len(e2))))

    def on_end(self, m: End) -> None:
        self.end = m

    def waiting_for(self, alive_agents: set[str]) -> set[str]:
        """After the end mark: the live agents whose estimate of the last tick is not in yet."""
        if self.end is None:
            return set(self.sc.robots.ids)
        last = self.end.ticks_completed - 1
        return {r for r in alive_agents & set(self.sc.robots.ids) if (r, last) not in self.est_seen}

    def close(self) -> None:
        self.csv.close()


def main(sc: Scenario, out: Path, ep: Endpoints, opts: LoggerOptions) -> int:
    stop = install_stop_handlers()
    out.mkdir(parents=True, exist_ok=True)
    keys = KeySpace(sc.name)
    inbox = Inbox(keys, maxsize=0)  # unbounded: a slow logger falls behind, it never drops
    rec = open_recording(str(out / opts.rrd_name), opts.recording_id or str(uuid.uuid4()))
    recorder = Recorder(sc, out, rec)
    handlers = {"truth": recorder.on_truth, "sense": recorder.on_sense, "estimate": recorder.on_estimate,
                "end": recorder.on_end}
    world_gone_at: float | None = None
    last_msg = time.monotonic()
    try:
        with open_session(ep) as session:
            # everything waits in zenoh's FIFOs and is pulled in batches: no thread woken per
            # message (a big swarm sends the logger thousands a second)
            pulled = {"truth": keys.truth, "sense": f"{keys.ns}/world/*/sense", "end": keys.end,
                      "estimate": keys.all_estimates}
            subs = []
            for channel, key in pulled.items():
                subs.append(declare_pulled(session, key))
                inbox.pull(channel, subs[-1])
            alive = Liveliness(session, keys)
            token = session.liveliness().declare_token(keys.alive("logger", "l0"))
            log.info("logger up, writing %s", out)
            while not stop.is_set():
                for role, ident, up in alive.drain_events():
                    if role in ("agent", "world"):
                        rec.log("events", rr.TextLog(f"{role} {ident} {'joined' if up else 'left'}"))
                    if role == "world":
                        world_gone_at = None if up else time.monotonic()
                got = inbox.take_ready(PULL_BATCH)
                for channel, msg in got:
                    handlers[channel](msg)  # type: ignore[operator]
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
                if (recorder.end is None and world_gone_at is not None
                        and time.monotonic() - world_gone_at > opts.world_grace_s and quiet > opts.quiet_s):
                    log.warning("world left without its end-of-run mark; stopping at tick %d", recorder.last_tick)
                    break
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
                                      "complete": recorder.end is not None, **process_usage()})
    log.info("logger done (last tick %d)", recorder.last_tick)
    return 0
