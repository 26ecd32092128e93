"""``swarm agent --robot rX``: one robot's HGP-RL agent behind zenoh.

The process is a thin loop around :class:`agents.core.AgentCore`: zenoh callbacks enqueue raw
samples, the main thread validates them in :class:`swarm.inbox.Inbox` and drives the core. In
lockstep the estimate of tick k waits (up to ``peer_deadline_s``) for every live peer's gossip of
tick k; in real time it uses the newest gossip and reports its age, and when it is behind it
learns from every queued sample but estimates only the newest tick (counted in ``skipped_ticks``).
"""

from __future__ import annotations

import logging
import os
import sys
import time
from collections.abc import Callable, Mapping
from collections.abc import Set as AbstractSet
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from threadpoolctl import threadpool_limits

from agents.checkpoint import Journal, load
from agents.core import AgentCore
from agents.realtime import Budgets
from swarm.certs import revoked_robots
from swarm.faults import silent
from swarm.heap import keep_large_blocks
from swarm.history import HEAL_ATTEMPTS, HEAL_RETRY_S, History, estimate_history
from swarm.inbox import Inbox, Raw
from swarm.keys import KeySpace
from swarm.messages import Cmd, Estimate, Gossip, MapSummary, Message, Pose, Sense, encode
from swarm.proc import (
    WORLD_RETURN_S,
    Liveliness,
    WorldWatch,
    install_stop_handlers,
    process_usage,
    thread_cpu_s,
    write_stats,
)
from swarm.scenario import Scenario
from swarm.status import serve
from swarm.transport import Endpoints, declare_pub, declare_pulled, open_session, query_all

if TYPE_CHECKING:
    import zenoh

    from agents.viz import AgentViz
    from swarm.ros2.feed import SenseFeed
    from swarm.ros2.node import EstimatePublisher

log = logging.getLogger("agent")
GIL_SWITCH_S = 0.001
BATCH_MAX = 256  # messages taken from the inbox per loop turn
LOCKSTEP_POLL_S = 0.001
IDLE_POLL_S = 0.1  # senses and the end mark wake the loop at once; gossip and maps wait in zenoh
FEED_POLL_S = 0.02  # a ROS 2 feed's messages do not wake the loop: look at it this often


@dataclass(frozen=True)
class AgentOptions:
    peer_deadline_s: float = 5.0
    background_refit: bool = True
    stats_file: str | None = None
    rrd: str | None = None
    recording_id: str | None = None
    map_every: int = 30  # ticks between GP-map images in the agent's recording part
    budgets: Budgets = field(default_factory=Budgets)  # real time: what the agent may spend (swarm run: its share)
    checkpoint: str | None = None  # the journal file; an existing one means a restart: resume from it
    viewer_url: str | None = None  # stream the maps live to this rerun viewer too
    world_timeout_s: float = WORLD_RETURN_S  # how long to wait for a world that died to come back
    sense: str = "world"  # or "ros2": odometry and RSSI from ROS 2 topics (swarm.ros2.feed)
    odom_topic: str | None = None  # --sense ros2: default /<robot>/odom
    rssi_prefix: str | None = None  # --sense ros2: default /<robot>/rssi
    heading_topic: str | None = None  # --sense ros2: the compass (default: the odometry's yaw)
    sched_batch: bool = False  # run as a batch task (SCHED_BATCH): swarm run, many agents beside the clock


class CpuParts:
    """Main-thread CPU per part of the cycle, accumulated (ms): the live counterpart of
    ``swarm bench core``'s parts. ``mark(part)`` charges the CPU since the previous mark."""

    def __init__(self) -> None:
        self.ms: dict[str, float] = {}
        self._t = time.thread_time()

    def mark(self, part: str | None) -> None:
        now = time.thread_time()
        if part is not None:
            self.ms[part] = self.ms.get(part, 0.0) + (now - self._t) * 1e3
        self._t = now


class AgentLoop:
    """The process's state between zenoh and the core: what to publish, what is pending."""

    def __init__(self, core: AgentCore, pubs: Mapping[str, Any], opts: AgentOptions,
                 viz: AgentViz | None, estimates: History | None = None,
                 fetch: Callable[[int], list[Sense]] | None = None) -> None:
        self.core = core
        self.fetch = fetch  # the world's history of this robot's senses from a tick on
        self.estimates = estimates  # what a restarted logger may ask for again
        self.pubs = pubs
        self.opts = opts
        self.viz = viz
        self.pending: int | None = None
        self.deadline = 0.0
        self.last_counted_seq = 0
        self.viz_tick = -1
        self.last_odom: Pose | None = None
        self.ros2: EstimatePublisher | None = None  # ros2.enabled: the estimates as ROS 2 topics too
        self.source: bytes | None = None
        self.cpu_at_first_sense: float | None = None  # start-up (imports, session) excluded
        self.main_cpu_at_first_sense = 0.0
        self.cpu = CpuParts()
        self.put_wall_s = 0.0
        self.stats = {"sent": 0, "gossip_bytes": 0, "gossip_count": 0, "map_bytes": 0, "map_count": 0,
                      "deadline_misses": 0, "ticks": 0}

    def put(self, name: str, msg: Gossip | Estimate | Cmd | MapSummary) -> int:
        self.cpu.mark(None)
        payload = encode(msg)
        t_put = time.perf_counter()
        # gossip carries this session's id: receivers notice two sessions speaking for one robot
        self.pubs[name].put(payload, attachment=self.source if name == "gossip" else None)
        # wall time inside put: a receiver's full queue holds the sender here (blocking congestion control)
        self.put_wall_s += time.perf_counter() - t_put
        if name == "estimate" and self.estimates is not None:
            self.estimates.add(self.core.robot, msg.tick, payload)
        self.cpu.mark("publish")
        self.stats["sent"] += 1
        return len(payload)

    def on_messages(self, msgs: list[tuple[str, Message]]) -> None:
        """Gossip first (cheap), then the senses: all in order in lockstep; in real time every
        sample is learnt but only the newest tick is estimated. (Each channel's inbox decodes its
        one message type: the isinstance tests are the channel tests.)"""
        senses = [m for _, m in msgs if isinstance(m, Sense)]
        if senses:
            self.heal(min(m.tick for m in senses))
        self.cpu.mark(None)
        for _, m in msgs:
            if isinstance(m, Gossip):
                self.core.on_gossip(m)
            elif isinstance(m, MapSummary):
                self.core.on_map(m)
        self.cpu.mark("gossip_in")
        if not self.core.lockstep and len(senses) > 1:
            senses.sort(key=lambda m: m.tick)
            for old in senses[:-1]:
                self.core.absorb(old)
            self.cpu.mark("sense")
            senses = senses[-1:]
        for m in senses:
            self.on_sense(m)

    def heal(self, first: int) -> None:
        """Senses come in tick order over a reliable link, so a gap before tick ``first`` (ticks
        the world published, not the ones its fault model withheld) means a link was down, e.g. a
        router restarting: learn them from the world's history before going on."""
        if self.fetch is None or self.core.tick < 0 or first <= self.core.tick + 1:
            return  # the usual case, checked before any work: no gap
        sc, gap = self.core.sc, range(self.core.tick + 1, first)
        want = sum(not silent(sc, self.core.index, t) for t in gap)
        if want == 0:
            return
        healed: list[Sense] = []
        for _ in range(HEAL_ATTEMPTS):  # the world's queryable may reach us a moment after its senses
            healed = [m for m in self.fetch(gap.start) if m.tick < first]
            if len(healed) >= want:
                break
            time.sleep(HEAL_RETRY_S)
        for m in sorted(healed, key=lambda m: m.tick):
            self.core.absorb(m, recovered=True)
        log.log(logging.INFO if len(healed) >= want else logging.WARNING,
                "ticks %d-%d missing: %d of %d samples learnt from the world's history",
                gap.start, gap.stop - 1, len(healed), want)

    def on_sense(self, msg: Sense) -> None:
        if self.cpu_at_first_sense is None:
            self.cpu_at_first_sense = time.process_time()
            self.main_cpu_at_first_sense = time.thread_time()
        self.cpu.mark(None)
        self.last_odom = msg.odom
        gossip = self.core.on_sense(msg)
        self.cpu.mark("sense")
        if gossip is None:
            return
        summary = self.core.map_message(msg.tick)  # before the gossip: peers use it MAP_LAG_TICKS later
        if summary is not None:
            self.stats["map_bytes"] += self.put("map", summary)
            self.stats["map_count"] += 1
        for out in self.core.outgoing(msg.tick):  # faults and the real-time budget decide what goes out
            size = self.put("gossip", out)
            if out.seq > self.last_counted_seq:
                self.last_counted_seq = out.seq
                self.stats["gossip_bytes"] += size
                self.stats["gossip_count"] += 1
        if self.viz is not None and msg.tick % self.opts.map_every == 0 and msg.tick > self.viz_tick:
            self.viz_tick = msg.tick
            self.viz.log(msg.tick, self.core)
        if self.core._result is not None and self.core.tick == msg.tick:
            self.put("cmd", self.core._result[1])  # a re-sent tick: re-send cmd
        else:
            self.pending, self.deadline = msg.tick, time.monotonic() + self.opts.peer_deadline_s

    def maybe_finish(self, live_agents: AbstractSet[str], expected: set[str]) -> None:
        if self.pending is None:
            return
        waiting = self.core.waiting_for(self.pending, expected & live_agents) if self.core.lockstep else set()
        timed_out = time.monotonic() > self.deadline
        if waiting and not timed_out:
            return
        if waiting:
            self.stats["deadline_misses"] += 1
            log.warning("tick %d: no gossip from %s before the deadline", self.pending, sorted(waiting))
        self.cpu.mark(None)
        est, cmd = self.core.finish(self.pending)
        self.cpu.mark("finish")
        self.put("estimate", est)
        self.put("cmd", cmd)
        if self.ros2 is not None:
            self.ros2.publish(est, self.last_odom)
            self.cpu.mark("ros2")
        self.stats["ticks"] += 1
        self.pending = None


def main(sc: Scenario, robot: str, ep: Endpoints, opts: AgentOptions) -> int:
    # one BLAS thread for the whole process (refit worker included), whoever started it: N agents
    # share the cores, and threaded BLAS in each oversubscribes them
    threadpool_limits(limits=1)
    keep_large_blocks()  # the refits' arrays reused, not mapped afresh each time
    if opts.sched_batch:
        batch_scheduling()
    # the refit worker hands the GIL back often, so a cycle never waits a whole default 5 ms slice
    sys.setswitchinterval(GIL_SWITCH_S)
    stop = install_stop_handlers()
    keys = KeySpace(sc.ns_name)
    core = AgentCore(robot, sc, background=opts.background_refit, budgets=opts.budgets)
    restarted = opts.checkpoint is not None and Path(opts.checkpoint).exists()
    resumed = resume(core, opts.checkpoint) if restarted else 0
    if opts.checkpoint is not None:
        core.journal = Journal(opts.checkpoint)
    inbox = Inbox(keys)
    expected = set(sc.robots.ids) - {robot} - revoked_robots(ep.tls)  # the router refuses revoked ones
    viz = None
    if opts.rrd:
        from agents.viz import AgentViz  # rerun only where it is used
        viz = AgentViz(robot, opts.rrd, opts.recording_id or sc.recording_id, opts.viewer_url)
    with open_session(ep) as session:
        pubs = {"gossip": declare_pub(session, keys.gossip(robot)),
                "estimate": declare_pub(session, keys.estimate(robot)),
                "cmd": declare_pub(session, keys.cmd(robot)),
                "map": declare_pub(session, keys.map(robot))}
        estimates = estimate_history(keys, robot, sc.restart.history_ticks)
        feed = ros2_feed(session, sc, robot, opts) if opts.sense == "ros2" else None
        loop = AgentLoop(core, pubs, opts, viz, estimates,
                         None if feed else lambda since: fetch_senses(inbox, session, keys, robot, since))
        loop.source = str(session.info.zid()).encode()
        if sc.ros2.enabled:
            from swarm.ros2.node import EstimatePublisher

            loop.ros2 = EstimatePublisher(session, sc, robot)
        # a sense wakes the loop; the peers' gossip waits in zenoh until the loop pulls it
        gossip_sub = declare_pulled(session, keys.all_gossip, remote_only=True)
        map_sub = declare_pulled(session, keys.all_maps, remote_only=True)
        subs = [gossip_sub, map_sub, session.declare_subscriber(keys.end, inbox.callback("end"))]
        if feed is None:  # a ROS-fed agent hears no world
            subs.append(session.declare_subscriber(keys.sense(robot), inbox.callback("sense")))
        # real time uses each peer's newest gossip only: older queued ones are not even decoded
        inbox.pull("gossip", gossip_sub, latest_only=not core.lockstep)
        inbox.pull("map", map_sub)
        alive = Liveliness(session, keys)
        if restarted and feed is None:  # what the world published while this robot's agent was down
            recover(core, inbox, session, keys, robot)
        # alive only now: a lockstep world waits for live agents, and this one is ready
        token = session.liveliness().declare_token(keys.alive("agent", robot))
        status = serve(session, keys, "agent", robot, lambda: core.tick)
        est_queryable = session.declare_queryable(keys.estimate_history(robot), estimates.on_query)
        log.info("agent %s up (%s, %s mean, %s kernel)", robot, sc.agent.behavior,
                 sc.agent.gp.mean, sc.agent.gp.kernel)
        world = WorldWatch(opts.world_timeout_s)
        exit_code = 0
        while not stop.is_set():
            live_agents = alive.alive("agent")
            for role, ident, up in alive.drain_events():
                if role == "agent" and ident != robot:
                    core.set_alive(ident, up)
                    log.info("peer %s %s", ident, "joined" if up else "left (stale)")
                if role == "world":
                    world.on_alive(up)
            # lockstep, waiting for the peers' gossip of a tick: poll it briskly
            busy = loop.pending is not None or (feed is not None and feed.pending > 0)
            got = inbox.take(timeout=LOCKSTEP_POLL_S if busy else IDLE_POLL_S if feed is None else FEED_POLL_S)
            loop.cpu.mark(None)
            msgs = ([got] if got is not None else []) + inbox.take_ready(BATCH_MAX)
            if feed is not None:
                msgs += [("sense", m) for m in feed_take(feed, loop)]
            loop.cpu.mark("receive")
            world.ended |= any(c == "end" for c, _ in msgs)
            loop.on_messages(msgs)
            loop.maybe_finish(live_agents, expected)
            if world.gave_up():
                exit_code = 1
                break
            if feed is not None and loop.pending is None and core.tick >= sc.ticks - 1:
                break  # a ROS-fed agent has no world to end the run: it ends after the scenario's ticks
            if world.finished and not msgs and inbox.pending == 0:
                if loop.pending is not None:
                    loop.deadline = 0.0  # no more gossip will come for it
                    loop.maybe_finish(live_agents, expected)
                break
        run_cpu = time.process_time() - (loop.cpu_at_first_sense or time.process_time())
        main_cpu = time.thread_time() - loop.main_cpu_at_first_sense if loop.cpu_at_first_sense else 0.0
        stats = loop.stats | {"cpu_run_s": round(run_cpu, 4), "cpu_run_main_s": round(main_cpu, 4),
                              "put_wall_s": round(loop.put_wall_s, 4), "sched": scheduling(),
                              "received": inbox.received, "second_sources": sum(inbox.second_sources.values()),
                              "rejected": inbox.rejected_total, "ignored": core.ignored, "skipped_ticks": core.skipped,
                              "refits": core.estimator.refits, "samples": core.estimator.samples,
                              "resumed_samples": resumed, "recovered_samples": core.recovered,
                              "gossip_dropped": core.gossip_dropped, "estimate_queries": estimates.answered,
                              "suspect_peers": sorted(core.trust.suspects), "trust_failures": core.trust.failed,
                              **refit_cpu(core.estimator.refit_cpu_ms), **process_usage(),
                              "cpu_threads_s": thread_cpu_s(),
                              "cpu_parts_ms": {k: round(v, 3) for k, v in loop.cpu.ms.items()}}
        if feed is not None:
            stats |= {"ros2_received": feed.received, "ros2_rejected": dict(feed.rejected)}
            feed.close()
        if loop.ros2 is not None:
            stats["ros2_sent"] = loop.ros2.node.sent
            loop.ros2.close()
        write_stats(opts.stats_file, stats)
        log.info("agent %s done: %s", robot, stats)
        token.undeclare()
        status.undeclare()
        est_queryable.undeclare()
        for s in subs:
            s.undeclare()
        alive.close()
        core.close()
    if core.journal is not None:
        core.journal.close()
    if viz is not None:
        viz.close()
    return exit_code


def batch_scheduling() -> None:
    """This process (and the threads it starts from now on) as a Linux batch task: it never
    preempts a task on waking, so the world, whose clock 50 agents waking together on each tick
    used to hold back, runs first (50 robots: mean overruns 1.3 % -> 0.7 %, RESULTS 15). No
    privilege is needed; elsewhere it does nothing."""
    if hasattr(os, "SCHED_BATCH"):
        os.sched_setscheduler(0, os.SCHED_BATCH, os.sched_param(0))


def scheduling() -> str:
    """This thread's scheduling policy, for the stats file (``batch`` with ``--sched-batch``)."""
    if not hasattr(os, "sched_getscheduler"):
        return "unknown"
    return "batch" if os.sched_getscheduler(0) == os.SCHED_BATCH else "other"


def ros2_feed(session: zenoh.Session, sc: Scenario, robot: str, opts: AgentOptions) -> SenseFeed:
    """``--sense ros2``: the robot's odometry and RSSI topics (SPEC section 7's defaults)."""
    from swarm.ros2.feed import SenseFeed
    from swarm.ros2.names import default_odom_topic, default_rssi_prefix

    return SenseFeed(session, sc, robot, opts.odom_topic or default_odom_topic(robot),
                     opts.rssi_prefix or default_rssi_prefix(robot), opts.heading_topic)


def feed_take(feed: SenseFeed, loop: AgentLoop) -> list[Sense]:
    """Senses from ROS 2: in lockstep one tick at a time (the next only once the last is
    estimated, as the world would pace it), in real time all that came."""
    if loop.ros2 is not None and feed.origin_ns is not None:
        loop.ros2.origin_ns = feed.origin_ns  # stamps out as the robot's own clock
    if not loop.core.lockstep:
        return feed.take(None)
    return feed.take(1) if loop.pending is None else []


def refit_cpu(ms: list[float]) -> dict[str, float]:
    """Worker CPU of the refits, for the stats file."""
    return {"refit_cpu_ms_total": round(sum(ms), 3), "refit_cpu_ms_mean": round(sum(ms) / len(ms), 3) if ms else 0.0}


def resume(core: AgentCore, path: str | None) -> int:
    """A restarted agent: learn again everything its checkpoint holds; the samples resumed."""
    ckpt = load(path) if path else None
    if ckpt is None:
        log.info("restarted without a checkpoint (the agent died before its first sample)")
        return 0
    core.restore(ckpt)
    log.info("resumed from %s: %d samples up to tick %d, seq %d, %d torn lines skipped",
             path, len(ckpt.senses), ckpt.last_tick, ckpt.seq, ckpt.torn)
    return len(ckpt.senses)


def fetch_senses(inbox: Inbox, session: zenoh.Session, keys: KeySpace, robot: str, since: int) -> list[Sense]:
    """The world's history of ``robot``'s senses from tick ``since`` on, validated as if live."""
    got = query_all(session, f"{keys.history(robot)}?since={since}")
    return [m for _, p in got if isinstance(m := inbox.validate(Raw("sense", keys.sense(robot), p)), Sense)]


def recover(core: AgentCore, inbox: Inbox, session: zenoh.Session, keys: KeySpace, robot: str) -> None:
    """Fetch from the world's history the senses published after the checkpoint's last tick and
    learn them (the live subscription is already declared, so nothing falls between the two)."""
    senses = fetch_senses(inbox, session, keys, robot, core.tick + 1)
    for s in sorted(senses, key=lambda m: m.tick):
        core.absorb(s, recovered=True)
    log.info("recovered %d samples from the world's history (now at tick %d)", core.recovered, core.tick)
