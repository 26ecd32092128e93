"""The lockstep run in one process: the world core and every agent core, no transport.

Messages still go through :func:`swarm.messages.encode` / :func:`~swarm.messages.decode`, in the
order the distributed runtime uses (sense -> gossip to every peer -> estimate and cmd), so with
the same seed this gives the same estimates as ``swarm run`` in lockstep: the tests use it as an
oracle for the distributed runtime, and it drives the agent core under a fake clock.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from threadpoolctl import threadpool_limits

from agents.core import AgentCore
from sim_world.wire import CommandBook
from sim_world.world import World
from swarm.heap import keep_large_blocks
from swarm.messages import Cmd, Estimate, Gossip, MapSummary, Sense, Truth, decode, encode
from swarm.runfiles import CsvSet
from swarm.scenario import Scenario

ClockFactory = Callable[[str], Callable[[], float]]


@dataclass(frozen=True)
class OfflineRun:
    """Every message of the run, in tick order."""

    truth: list[Truth]
    estimates: list[Estimate]
    commands: list[Cmd]
    gossip_bytes: list[int]
    rejected_cmds: int
    suspects: dict[str, list[str]]  # observer -> the peers it named (robust fusion)


def _wire(msg: Sense | Gossip | Estimate | Cmd | Truth | MapSummary) -> bytes:
    return encode(msg)


def simulate(sc: Scenario, out: Path | None = None, clock: ClockFactory | None = None,
             on_tick: Callable[[int, dict[str, AgentCore]], None] | None = None) -> OfflineRun:
    """Run ``sc`` in lockstep in this process; write the SPEC CSV files to ``out`` when given.

    ``clock(robot)`` gives each agent's clock (default ``time.perf_counter``); a fake clock makes
    the timing fields deterministic too.
    """
    with threadpool_limits(1):  # as every agent process: same BLAS, same rounding, same estimates
        return _simulate(sc, out, clock, on_tick)


def _simulate(sc: Scenario, out: Path | None, clock: ClockFactory | None,
              on_tick: Callable[[int, dict[str, AgentCore]], None] | None) -> OfflineRun:
    world = World(sc)
    p = world.p
    state = world.initial()
    cores = {rid: AgentCore(rid, sc, clock=clock(rid) if clock else time.perf_counter) for rid in p.robot_ids}
    book = CommandBook(p)
    files = CsvSet(out) if out is not None else None
    truths: list[Truth] = []
    estimates: list[Estimate] = []
    commands: list[Cmd] = []
    gossip_bytes: list[int] = []
    try:
        for tick in range(sc.ticks):
            book.reset(tick, keep_latest=False)
            truth = decode(_wire(world.truth(state)), Truth)
            truths.append(truth)
            gossips: list[bytes] = []
            maps: list[bytes] = []
            sensed: list[str] = []
            for s in world.senses(state):
                sense = decode(_wire(s), Sense)
                if files:
                    files.sense(sense)
                cores[sense.robot].on_sense(sense)
                sensed.append(sense.robot)
                m = cores[sense.robot].map_message(tick)
                if m is not None:
                    maps.append(_wire(m))
                # what the agent publishes (faults applied)
                gossips += [_wire(g) for g in cores[sense.robot].outgoing(tick)]
            gossip_bytes += [len(g) for g in gossips]
            for raw in maps:
                mm = decode(raw, MapSummary)
                for rid, core in cores.items():
                    if rid != mm.robot:
                        core.on_map(mm)
            for raw in gossips:
                g = decode(raw, Gossip)
                for rid, core in cores.items():
                    if rid != g.robot:
                        core.on_gossip(g)
            done: list[Estimate] = []
            for rid in sensed:  # a robot whose sense was lost does nothing this tick
                est, cmd = cores[rid].finish(tick)
                done.append(decode(_wire(est), Estimate))
                cmd = decode(_wire(cmd), Cmd)
                commands.append(cmd)
                book.offer(cmd, lockstep=True)
            estimates += done
            if files:
                files.truth(truth)
                for e in done:
                    files.estimate(e)
            if on_tick is not None:
                on_tick(tick, cores)
            if tick < sc.ticks - 1:
                state = world.step(state, book.cmds)
    finally:
        for core in cores.values():
            core.close()
        if files:
            files.close()
    return OfflineRun(truths, estimates, commands, gossip_bytes, book.rejected,
                      {rid: sorted(c.trust.suspects) for rid, c in cores.items()})


def run_folder(sc: Scenario, out: Path) -> dict[str, object]:
    """One in-process lockstep run into ``out``: the SPEC CSV files, ``scenario.yaml`` and
    ``summary.json`` (the accuracy keys of :func:`swarm.evaluation.evaluate`)."""
    import json

    from swarm.evaluation import evaluate, suspect_peers

    out.mkdir(parents=True, exist_ok=True)
    (out / "scenario.yaml").write_text(sc.to_yaml())
    t0 = time.perf_counter()
    run = simulate(sc, out)
    summary = evaluate(out, sc) | {"wall_s": time.perf_counter() - t0,
                                   "gossip_bytes_mean": sum(run.gossip_bytes) / max(1, len(run.gossip_bytes)),
                                   "suspect_peers": suspect_peers(run.suspects)}
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary


def main() -> int:
    """``python -m swarm.experiments.offline SCENARIO OUT [KEY=VALUE ...]`` (used by the benches)."""
    import sys

    from swarm.scenario import load_scenario

    scenario, out, *sets = sys.argv[1:]
    keep_large_blocks()
    run_folder(load_scenario(scenario, sets), Path(out))
    return 0


if __name__ == "__main__":
    from swarm.lifeline import die_with_parent

    die_with_parent()
    raise SystemExit(main())
