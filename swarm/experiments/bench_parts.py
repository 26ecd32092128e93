"""``swarm bench core``, part two: CPU of one agent's cycle per tick, part by part, at M samples.

An in-process lockstep run of the paper scenario gives robot r0 ``M`` samples and real gossip
from its peers; N-1 peers are made by relabelling that gossip. Each part is then timed on copies
of that state (median CPU ms of one thread, one BLAS thread): the sample update and AP fix
(``on_sense`` without refits), decoding N-1 gossips, taking them in, Eq. 11 and the estimate
(``finish``), encoding the three outgoing messages; and one refit of the AP posterior (worker
CPU), with its share per tick in lockstep (every ``posterior_every`` samples) and in real time
(spaced to ``REALTIME_REFIT_MS_PER_SAMPLE``).
"""

from __future__ import annotations

import copy
import math
import statistics
import time
from collections.abc import Callable
from pathlib import Path

from msgspec.structs import replace
from threadpoolctl import threadpool_limits

from agents.core import AgentCore
from agents.realtime import REALTIME_REFIT_MS_PER_SAMPLE
from swarm.messages import Gossip, Sense, decode, encode
from swarm.scenario import load_scenario

SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "paper_3robots.yaml"
PEERS = (3, 10, 25, 50)
PARTS = ("sense_ms", "decode_ms", "gossip_in_ms", "finish_ms", "encode_ms")


def _cpu_ms(fn: Callable[[], object], setup: Callable[[], object] | None, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        if setup is not None:
            setup()
        t = time.thread_time()
        fn()
        times.append((time.thread_time() - t) * 1e3)
    return statistics.median(times)


def _state(samples: int) -> tuple[AgentCore, Sense, list[Gossip]]:
    """r0's core after ``samples`` ticks of the paper scenario, its next sense, its peers' gossip."""
    from swarm.experiments.offline import simulate

    sc = load_scenario(SCENARIO, [f"ticks={samples + 1}"])
    kept: list[AgentCore] = []
    peers: list[Gossip] = []

    def grab(tick: int, cores: dict[str, AgentCore]) -> None:
        if tick == samples - 1:
            kept.append(_copy(cores["r0"]))
            peers.extend(g for r in ("r1", "r2") if (g := cores[r]._gossip) is not None)

    captured: list[Sense] = []
    orig = AgentCore.on_sense

    def spy(self: AgentCore, s: Sense) -> Gossip | None:
        if self.robot == "r0" and s.tick == samples:
            captured.append(s)
        return orig(self, s)

    # a spy on the class: simulate() builds the cores itself
    AgentCore.on_sense = spy  # type: ignore[method-assign]  # the spy, for this one run
    try:
        simulate(sc, on_tick=grab)
    finally:
        AgentCore.on_sense = orig  # type: ignore[method-assign]  # and back
    return kept[0], captured[0], peers


def _copy(core: AgentCore) -> AgentCore:
    """A deep copy without the pending refit jobs (futures hold locks)."""
    jobs, core.estimator._jobs = core.estimator._jobs, {}
    try:
        return copy.deepcopy(core)
    finally:
        core.estimator._jobs = jobs


def _peers(gossip: list[Gossip], n: int) -> list[bytes]:
    """N-1 peers' gossip of one tick, relabelled from the real ones."""
    out = []
    for k in range(1, n):
        g = gossip[k % len(gossip)]
        out.append(encode(replace(g, robot=f"r{k}")))
    return out


def _parts_row(base: AgentCore, sense: Sense, gossip: list[Gossip], n: int, repeat: int) -> dict[str, float]:
    """CPU ms of each part of one agent-tick with ``n - 1`` peers, each on a fresh copy of ``base``."""
    raws = _peers(gossip, n)
    decoded = [decode(r, Gossip) for r in raws]
    box: dict[str, AgentCore] = {}

    def fresh() -> None:
        box["c"] = _copy(base)

    def ready() -> None:
        fresh()
        box["c"].on_sense(sense)
        for g in decoded:
            box["c"].on_gossip(replace(g, tick=sense.tick, seq=g.seq + 1))

    def gossip_in() -> None:
        for g in decoded:
            box["c"].on_gossip(replace(g, seq=g.seq + 1))

    row = {
        "sense_ms": _cpu_ms(lambda: box["c"].on_sense(sense), fresh, repeat),
        "decode_ms": _cpu_ms(lambda: [decode(r, Gossip) for r in raws], None, repeat),
        "gossip_in_ms": _cpu_ms(gossip_in, fresh, repeat),
        "finish_ms": _cpu_ms(lambda: box["c"].finish(sense.tick), ready, repeat),
    }
    ready()
    est, cmd = box["c"].finish(sense.tick)
    sent = box["c"]._gossip
    assert sent is not None  # on_sense made it
    row["encode_ms"] = _cpu_ms(lambda: (encode(sent), encode(est), encode(cmd)), None, repeat)
    row["cycle_ms"] = sum(row[p] for p in PARTS)
    return row


def bench_parts(samples: int = 300, repeat: int = 15, peers: tuple[int, ...] = PEERS) -> dict[str, dict[str, float]]:
    with threadpool_limits(1):
        base, sense, gossip = _state(samples)
        base.estimator._schedule = lambda: None  # type: ignore[method-assign]  # refits timed apart
        out: dict[str, dict[str, float]] = {}
        for n in peers:
            out[f"N{n}"] = _parts_row(base, sense, gossip, n, repeat)
        refit = _refit_ms(base, max(3, repeat // 3))
        every = base.estimator.cfg.posterior_every
        for row in out.values():
            row["refit_ms"] = refit
            row["refit_per_tick_lockstep_ms"] = refit / every
            row["refit_per_tick_realtime_ms"] = refit / max(every, math.ceil(refit / REALTIME_REFIT_MS_PER_SAMPLE))
    return out


def _refit_ms(core: AgentCore, repeat: int) -> float:
    """CPU of one posterior update with a hyperparameter refit, as the worker runs it."""
    est = core.estimator
    ap = est.ap_ids[0]
    times = []
    for _ in range(repeat):
        fn, args = est._job(ap, est.gps[ap], est.samples, True)
        t = time.thread_time()
        fn(*args)  # type: ignore[operator]  # _job gives (callable, args) typed as objects: a worker job
        times.append((time.thread_time() - t) * 1e3)
    return statistics.median(times)


def format_parts(res: dict[str, dict[str, float]]) -> str:
    cols = [*PARTS, "cycle_ms", "refit_ms", "refit_per_tick_lockstep_ms", "refit_per_tick_realtime_ms"]
    lines = ["| robots | " + " | ".join(cols) + " |", "|---" * (len(cols) + 1) + "|"]
    for n, row in res.items():
        lines.append(f"| {n[1:]} | " + " | ".join(f"{row[c]:.3f}" for c in cols) + " |")
    return "\n".join(lines)
