"""``swarm agent --robot rX``: one robot's HGP-RL agent behind zenoh.

The process is a thin loop around :class:`agents.core.AgentCore`: zenoh callbacks enqueue raw
samples, the main thread validates them in :class:`swarm.inbox.Inbox` and drives the core. In
lockstep the estimate of tick k waits (up to ``peer_deadline_s``) for every live peer's gossip of
tick k; in real time it uses the newest gossip and reports its age.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

from threadpoolctl import threadpool_limits

from agents.core import AgentCore
from agents.viz import AgentViz
from swarm.inbox import Inbox
from swarm.keys import KeySpace
from swarm.messages import Gossip, Sense, encode
from swarm.proc import Liveliness, install_stop_handlers, write_stats
from swarm.scenario import Scenario
from swarm.transport import Endpoints, declare_pub, open_session

log = logging.getLogger("agent")


@dataclass(frozen=True)
class AgentOptions:
    peer_deadline_s: float = 5.0
    background_refit: bool = True
    stats_file: str | None = None
    rrd: str | None = None
    recording_id: str | None = None
    map_every: int = 30  # ticks between GP-map images in the agent's recording part


def main(sc: Scenario, robot: str, ep: Endpoints, opts: AgentOptions) -> int:
    # one BLAS thread for the whole process (refit worker included), whoever started it: N agents
    # share the cores, and threaded BLAS in each oversubscribes them
    threadpool_limits(limits=1)
    stop = install_stop_handlers()
    keys = KeySpace(sc.name)
    core = AgentCore(robot, sc, background=opts.background_refit)
    inbox = Inbox(keys)
    expected = set(sc.robots.ids) - {robot}
    stats = {"sent": 0, "gossip_bytes": 0, "gossip_count": 0, "deadline_misses": 0, "ticks": 0}
    pending: int | None = None
    last_counted_seq = 0
    viz = AgentViz(robot, opts.rrd, opts.recording_id) if opts.rrd else None
    deadline = 0.0
    with open_session(ep) as session:
        pub_gossip = declare_pub(session, keys.gossip(robot))
        pub_est = declare_pub(session, keys.estimate(robot))
        pub_cmd = declare_pub(session, keys.cmd(robot))
        subs = [session.declare_subscriber(keys.sense(robot), inbox.callback("sense")),
                session.declare_subscriber(keys.all_gossip, inbox.callback("gossip"))]
        alive = Liveliness(session, keys)
        token = session.liveliness().declare_token(keys.alive("agent", robot))
        log.info("agent %s up (%s, %s mean, %s kernel)", robot, sc.agent.behavior,
                 sc.agent.gp.mean, sc.agent.gp.kernel)
        seen_world = False
        while not stop.is_set():
            live_agents = alive.alive("agent")
            for role, ident, up in alive.drain_events():
                if role == "agent" and ident != robot:
                    core.set_alive(ident, up)
                    log.info("peer %s %s", ident, "joined" if up else "left (stale)")
                if role == "world":
                    seen_world = seen_world or up
                    if not up:
                        log.info("world left: stopping")
                        stop.set()
            got = inbox.take(timeout=0.02)
            if got is not None:
                channel, msg = got
                if channel == "sense":
                    assert isinstance(msg, Sense)
                    gossip = core.on_sense(msg)
                    if gossip is not None:
                        payload = encode(gossip)
                        pub_gossip.put(payload)
                        stats["sent"] += 1
                        if gossip.seq > last_counted_seq:
                            last_counted_seq = gossip.seq
                            stats["gossip_bytes"] += len(payload)
                            stats["gossip_count"] += 1
                            if viz is not None and msg.tick % opts.map_every == 0:
                                viz.log(msg.tick, core)
                        if core._result is not None and core.tick == msg.tick:
                            pub_cmd.put(encode(core._result[1]))  # a re-sent tick: re-send cmd
                        else:
                            pending, deadline = msg.tick, time.monotonic() + opts.peer_deadline_s
                elif channel == "gossip":
                    assert isinstance(msg, Gossip)
                    core.on_gossip(msg)
            if pending is not None:
                expect = expected & live_agents if core.lockstep else set()
                waiting = core.waiting_for(pending, expect) if core.lockstep else set()
                timed_out = time.monotonic() > deadline
                if not waiting or timed_out:
                    if waiting:
                        stats["deadline_misses"] += 1
                        log.warning("tick %d: no gossip from %s before the deadline", pending,
                                    sorted(waiting))
                    est, cmd = core.finish(pending)
                    pub_est.put(encode(est))
                    pub_cmd.put(encode(cmd))
                    stats["sent"] += 2
                    stats["ticks"] += 1
                    pending = None
        stats.update(received=inbox.received, rejected=inbox.rejected_total, ignored=core.ignored,
                     refits=core.estimator.refits, samples=core.estimator.samples)
        stats["cpu_s"] = time.process_time()  # this process's CPU seconds (all threads)
        write_stats(opts.stats_file, stats)
        log.info("agent %s done: %s", robot, stats)
        token.undeclare()
        for s in subs:
            s.undeclare()
        alive.close()
        core.close()
    if viz is not None:
        viz.close()
    return 0
