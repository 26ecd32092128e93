"""``swarm world``: the simulation core behind zenoh (SPEC sections 3-4).

Lockstep: publish ``truth`` and every ``sense`` of tick k, then wait until every live agent's
``cmd`` for tick k arrived (re-sending ``sense`` to the late ones every ``resend_s``), or until
``deadline_s`` passes (one miss per missing agent, which then moves with a zero command).
Realtime: tick every ``dt / speed`` seconds of wall time with each robot's latest command, and
count overruns. Both clocks start only when every agent (and, with ``--wait-logger``, the logger)
is alive, and end with the end-of-run mark on ``NS/world/end``; with ``--wait-logger`` the world
then stays up until the logger has drained everything and left. A ``cmd`` that is stale, for an
unknown robot, or far beyond the limits is rejected and counted, never applied.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from threadpoolctl import threadpool_limits

from sim_world.core import WorldState
from sim_world.journal import StateJournal, load_states
from sim_world.wire import CommandBook
from sim_world.world import World
from swarm.certs import revoked_robots
from swarm.history import TRUTH, History, sense_history, truth_history
from swarm.inbox import Inbox
from swarm.keys import KeySpace
from swarm.messages import Cmd, End, encode
from swarm.proc import Liveliness, install_stop_handlers, process_usage, write_stats
from swarm.scenario import Scenario
from swarm.status import serve
from swarm.transport import Endpoints, declare_pub, declare_pulled, open_session

log = logging.getLogger("world")
CMD_BATCH = 10_000
LOCKSTEP_POLL_S = 0.0005  # waiting for the agents' commands of a tick
REALTIME_POLL_S = 0.05  # real time: commands are read at each tick's start


@dataclass(frozen=True)
class WorldOptions:
    deadline_s: float = 10.0
    resend_s: float = 2.0
    start_timeout_s: float = 60.0
    wait_logger: bool = False
    logger_drain_s: float = 600.0  # after the end mark, how long to wait for the logger to leave
    logger_return_s: float = 60.0  # lockstep with wait_logger: how long a tick waits for a logger that left
    stats_file: str | None = None
    checkpoint: str | None = None  # the state journal; an existing one means a restart: resume from it


END_RESEND_S = 0.5  # the end mark again this often while the world waits for the logger
LOGGER_REJOIN_S = 10.0  # how long a logger not there at the end mark may take to come back
LOGGER_POLL_S = 0.05


def _wait_logger_drained(alive: Liveliness, stop: threading.Event, limit_s: float, send_end: Callable[[], None],
                         rejoin_s: float = LOGGER_REJOIN_S, clock: Callable[[], float] = time.monotonic,
                         sleep: Callable[[float], None] = time.sleep) -> int:
    """Stay up (the agents stop when the world leaves) until the logger has drained and left,
    sending the end mark again every END_RESEND_S meanwhile. A logger not there at the end mark
    is waited for up to ``rejoin_s``: its session dropped and is coming back (seen twice in
    50-robot runs, cause unknown: RESULTS 0, session 29; a world that left at once left it
    waiting 600 s for an end mark it had missed). Returns how often the mark went again."""
    t0 = last = clock()
    resent = 0
    seen = False  # the logger was there after the end mark
    while not stop.is_set():
        now = clock()
        if alive.alive("logger"):
            seen = True
            if now - t0 >= limit_s:
                log.warning("the logger is still draining after %.0f s; leaving", limit_s)
                break
        elif seen or now - t0 >= rejoin_s:
            break  # it drained and left, or it never came back
        if now - last >= END_RESEND_S:
            send_end()
            resent, last = resent + 1, now
        sleep(LOGGER_POLL_S)
    if not seen and not stop.is_set():
        log.warning("no logger within %.0f s of the end mark; leaving", rejoin_s)
    return resent


class LoggerWait:
    """Lockstep with ``wait_logger``: a tick waits while the logger is down (it is being
    restarted: nothing published meanwhile would be recorded), up to ``limit_s`` each time."""

    def __init__(self, alive: Liveliness, enabled: bool, limit_s: float) -> None:
        self.alive, self.enabled, self.limit_s = alive, enabled, limit_s
        self.gone_at: float | None = None

    def present(self, tick: int) -> bool:
        if not self.enabled or self.alive.alive("logger"):
            self.gone_at = None
            return True
        if self.gone_at is None:
            self.gone_at = time.monotonic()
            log.warning("tick %d: the logger left; waiting up to %.0f s for it", tick, self.limit_s)
        return time.monotonic() - self.gone_at > self.limit_s


def main(sc: Scenario, ep: Endpoints, opts: WorldOptions) -> int:
    threadpool_limits(limits=1)  # one BLAS thread, whoever started this process
    stop = install_stop_handlers()
    keys = KeySpace(sc.ns_name)
    world = World(sc)
    p = world.p
    resumed = load_states(opts.checkpoint, sc.restart.history_ticks + 1) if opts.checkpoint else []
    resumed = [world.resume(st) for st in resumed]
    state = resumed[-1] if resumed else world.initial()
    journal = StateJournal(opts.checkpoint) if opts.checkpoint else None
    resumed_at = state.tick if resumed else None
    inbox = Inbox(keys)
    book = CommandBook(p)
    lockstep = sc.clock == "lockstep"
    stats: dict[str, Any] = {"sent": 0, "deadline_misses": 0, "overruns": 0, "put_wall_s": 0.0, "resends": 0,
             "senses_dropped": 0, "ticks_completed": state.tick, "resumed_at_tick": resumed_at}
    with open_session(ep) as session:
        sense_pubs = {rid: declare_pub(session, keys.sense(rid)) for rid in p.robot_ids}
        truth_pub = declare_pub(session, keys.truth)
        end_pub = declare_pub(session, keys.end)
        sub = declare_pulled(session, keys.all_cmds)  # pulled when the world looks: no thread per cmd
        inbox.pull("cmd", sub)
        # a restarted agent fetches the senses it missed while it was down, a restarted logger
        # the senses and the truth
        history = sense_history(keys, sc.restart.history_ticks)
        truths = truth_history(keys, sc.restart.history_ticks)
        refill(history, truths, resumed[:-1], world)
        if resumed:
            log.info("resumed from %s at tick %d", opts.checkpoint, state.tick)
        queryables = [session.declare_queryable(keys.all_history, history.on_query),
                      session.declare_queryable(keys.truth_history, truths.on_query)]
        alive = Liveliness(session, keys)
        token = session.liveliness().declare_token(keys.alive("world", "w0"))
        status = serve(session, keys, "world", "w0", lambda: stats["ticks_completed"])
        logger = LoggerWait(alive, opts.wait_logger, opts.logger_return_s)
        # wait for every agent (and the logger when asked) before tick 0
        t0 = time.monotonic()
        want = set(p.robot_ids) - revoked_robots(ep.tls)  # a revoked robot's agent is refused by the router
        if want != set(p.robot_ids):
            log.warning("not waiting for revoked agents %s", sorted(set(p.robot_ids) - want))
        while not stop.is_set():
            missing = want - alive.alive("agent")
            if not missing and (not opts.wait_logger or alive.alive("logger")):
                break
            if time.monotonic() - t0 > opts.start_timeout_s:
                log.error("start: expected agents %s and a logger within %.0f s, still missing %s",
                          sorted(want), opts.start_timeout_s, sorted(missing))
                write_stats(opts.stats_file, stats)
                return 1
            time.sleep(0.02)
        time.sleep(0.3)  # let subscriptions declared with the tokens propagate across the mesh
        log.info("all %d agents alive; starting %s (%s)", len(want), sc.name, sc.clock)
        period = sc.dt / sc.speed
        next_t = t_run = time.monotonic()
        first_tick = state.tick
        for tick in range(first_tick, sc.ticks):
            if stop.is_set():
                break
            if journal is not None:
                journal.write(state)  # before anything of this tick leaves
            book.reset(tick, keep_latest=not lockstep)
            truth_pl = encode(world.truth(state))
            truths.add(TRUTH, tick, truth_pl)
            senses = world.senses(state)
            stats["senses_dropped"] += world.dropped(state.tick, len(senses))
            payloads = {m.robot: encode(m) for m in senses}
            for rid, pl in payloads.items():
                history.add(rid, tick, pl)
            # the wall time inside put: zenoh's blocking congestion control holds the clock here
            # while a receiver's queue is full (and a busy machine, while the world waits for a core)
            t_put = time.perf_counter()
            truth_pub.put(truth_pl)
            for rid, pl in payloads.items():
                sense_pubs[rid].put(pl)
            stats["put_wall_s"] += time.perf_counter() - t_put
            stats["sent"] += 1 + len(payloads)
            if lockstep:
                deadline = time.monotonic() + opts.deadline_s
                last_send = time.monotonic()
                while not stop.is_set():
                    # a robot whose sense was lost sends nothing; on the first tick every robot
                    # seen at the start is waited for (up to the deadline), even if its liveliness
                    # token flickers under load: the tick is then stepped with its command
                    live = (alive.alive("agent") | (want if tick == first_tick else set())) & set(payloads)
                    if live <= book.have and logger.present(tick):
                        break
                    now = time.monotonic()
                    if now > deadline:
                        late = sorted(live - book.have)
                        stats["deadline_misses"] += len(late)
                        log.warning("tick %d: deadline missed by %s", tick, late)
                        break
                    if now - last_send > opts.resend_s:
                        for rid in live - book.have:
                            sense_pubs[rid].put(payloads[rid])
                            stats["resends"] += 1
                        last_send = now
                    got = inbox.take_ready(CMD_BATCH)
                    for _, cmd in got:
                        if isinstance(cmd, Cmd):  # the inbox holds only the command channel
                            book.offer(cmd, lockstep=True)
                    if not got:
                        stop.wait(LOCKSTEP_POLL_S)
            else:
                next_t += period
                while not stop.is_set():
                    remaining = next_t - time.monotonic()
                    if remaining <= 0:
                        break
                    stop.wait(min(remaining, REALTIME_POLL_S))
                for _, cmd in inbox.take_ready(CMD_BATCH):  # the newest command of each robot wins
                    if isinstance(cmd, Cmd):
                        book.offer(cmd, lockstep=False)
                if time.monotonic() - next_t > period:
                    stats["overruns"] += 1
                    next_t = time.monotonic()
            if tick < sc.ticks - 1:
                state = world.step(state, book.cmds)
            stats["ticks_completed"] = tick + 1
        stats["wall_s"] = round(time.monotonic() - t_run, 3)  # tick 0 to the last tick
        stats["put_wall_s"] = round(stats["put_wall_s"], 3)
        end = encode(End(v=1, ticks_completed=stats["ticks_completed"]))
        end_pub.put(end)
        stats["sent"] += 1
        if opts.wait_logger:
            stats["end_resends"] = _wait_logger_drained(alive, stop, opts.logger_drain_s, lambda: end_pub.put(end))
        stats.update(received=inbox.received, rejected=inbox.rejected_total + book.rejected,
                     duplicates=book.duplicates, history_queries=history.answered + truths.answered, **process_usage())
        log.info("done: %s", stats)
        write_stats(opts.stats_file, stats)
        token.undeclare()
        sub.undeclare()
        for q in queryables:
            q.undeclare()
        status.undeclare()
        alive.close()
    if journal is not None:
        journal.close()
    return 0 if stats["ticks_completed"] == sc.ticks else 130


def refill(history: History, truths: History, states: list[WorldState], world: World) -> None:
    """A restarted world's sense and truth histories, recomputed from the journaled states (both
    are pure functions of the state, faults of the seed): a later restart still finds them."""
    for st in states:
        truths.add(TRUTH, st.tick, encode(world.truth(st)))
        for m in world.senses(st):
            history.add(m.robot, st.tick, encode(m))
