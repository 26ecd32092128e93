"""The agent's cycle as a pure core: plain messages in, plain messages out, a fake clock."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from msgspec.structs import replace

from agents.core import MAP_RECEIVE_PER_S, AgentCore
from agents.realtime import Budgets
from swarm.messages import ApEstimate, Gossip, MapSummary, Pose, Sense, encode
from swarm.scenario import Scenario, load_scenario
from tests.conftest import SCENARIOS

AP = np.array([0.8, 0.3])  # the AP in r0's own frame in these tests


def fake_clock(step_s: float = 0.0005) -> Callable[[], float]:
    """Each call advances time by ``step_s``: timings become exact, deterministic numbers."""
    t = [0.0]

    def now() -> float:
        t[0] += step_s
        return t[0]

    return now


def _scenario(*sets: str) -> Scenario:
    return load_scenario(SCENARIOS / "paper_3robots.yaml", ["agent.warmup_samples=10", *sets])


def _sense(tick: int, rng: np.random.Generator, robot: str = "r0") -> Sense:
    # a spiral path around the AP; RSSI from Eq. 12 without shadowing, small noise
    a = 0.35 * tick
    x, y = 0.5 * math.cos(a) * (1 + 0.01 * tick), 0.5 * math.sin(a)
    d = max(math.hypot(x - AP[0], y - AP[1]), 0.05)
    rssi = -20.0 - 30.0 * math.log10(d) + float(rng.normal(0.0, 0.5))
    return Sense(v=1, robot=robot, tick=tick, t=tick * 0.033, odom=Pose(x=x, y=y, theta=a),
                 compass=a + 0.25, rssi={"ap0": rssi})


def _gossip(robot: str, seq: int, tick: int, ap: tuple[float, float] = (1.0, 1.0)) -> Gossip:
    return Gossip(v=1, robot=robot, seq=seq, tick=tick, ap={"ap0": ApEstimate(x=ap[0], y=ap[1], var=0.01)},
                  pose=Pose(x=0.2, y=-0.1, theta=0.3), frame_heading=0.25)


def test_cycle_before_and_after_warmup_with_fake_clock() -> None:
    core = AgentCore("r0", _scenario(), clock=fake_clock())
    rng = np.random.default_rng(0)
    g = core.on_sense(_sense(0, rng))
    assert g is not None and g.ap == {} and g.seq == 1  # no estimate yet: an empty map, not None
    est, cmd = core.finish(0)
    assert est.neighbors == {} and est.samples == 1 and cmd.tick == 0
    # the fake clock advances 0.5 ms per call: hgp_ms is one step, cycle_ms counts every call since sense
    assert est.timing.hgp_ms == pytest.approx(0.5)
    assert est.timing.cycle_ms > est.timing.hgp_ms
    for k in range(1, 60):
        g = core.on_sense(_sense(k, rng))
        core.finish(k)
    assert g is not None and set(g.ap) == {"ap0"}
    assert math.hypot(g.ap["ap0"].x - AP[0], g.ap["ap0"].y - AP[1]) < 0.15
    assert g.frame_heading == pytest.approx(0.25, abs=1e-4)  # compass - odom.theta
    assert g.channel is not None and "ap0" in g.channel  # located: it shares its channel evidence
    assert len(encode(g)) <= 300  # the gossip budget of one AP (cov and channel included)
    core.close()


def test_resent_sense_is_idempotent_and_old_ones_ignored() -> None:
    core = AgentCore("r0", _scenario(), clock=fake_clock())
    rng = np.random.default_rng(1)
    for k in range(12):
        g = core.on_sense(_sense(k, rng))
    again = core.on_sense(_sense(11, np.random.default_rng(99)))
    assert again is g  # the world re-sent tick 11: same gossip, same seq
    assert core.finish(11) is core.finish(11)
    assert core.on_sense(_sense(3, rng)) is None and core.ignored == 1
    assert core.estimator.samples == 12
    core.close()


def test_gossip_latest_by_seq_and_eq11_neighbor() -> None:
    core = AgentCore("r0", _scenario(), clock=fake_clock())
    rng = np.random.default_rng(2)
    for k in range(40):
        core.on_sense(_sense(k, rng))
        core.finish(k)
    core.on_sense(_sense(40, rng))
    assert core.on_gossip(_gossip("r1", seq=5, tick=40))
    assert not core.on_gossip(_gossip("r1", seq=5, tick=40))  # duplicate
    assert not core.on_gossip(_gossip("r1", seq=4, tick=39))  # out of order
    assert not core.on_gossip(_gossip("r0", seq=9, tick=40))  # our own echo
    assert core.ignored == 2
    est, _ = core.finish(40)
    n = est.neighbors["r1"]
    # Eq. 11 by hand: p = p_i^AP + R(frame_i -> frame_j) (p_j - p_j^AP); both frames have heading 0.25
    fix = core.fixes["ap0"]
    # on the wire to 0.1 mm (and the rounding is all that differs)
    assert (n.x, n.y) == pytest.approx((fix.x + 0.2 - 1.0, fix.y - 0.1 - 1.0), abs=0.5e-4 + 1e-12)
    assert (n.x, n.y) == (round(n.x, 4), round(n.y, 4))
    assert n.age_ticks == 0
    cov = np.array(n.cov)
    assert np.array_equal(cov, cov.T) and np.all(np.linalg.eigvalsh(cov) > 0)
    # before rounding: variances rounded up, the covariance toward zero, to whole square micrometres
    (exx, exy), (_, eyy) = core._eq11_out["r1"].cov
    assert 0.0 <= cov[0, 0] - exx < 1e-6 and 0.0 <= cov[1, 1] - eyy < 1e-6 and 0.0 <= abs(exy) - abs(cov[0, 1]) < 1e-6
    assert all(len(repr(v)) <= 10 for row in n.cov for v in row)  # short decimals for the CSV
    core.on_sense(_sense(41, rng))
    core.on_sense(_sense(42, rng))  # two ticks on, no new gossip: the same fix, widened for its age
    aged = core.finish(42)[0].neighbors["r1"]
    assert aged.age_ticks == 2 and (aged.x, aged.y) == (n.x, n.y)
    grow = (2 * core.sc.robots.max_speed * core.sc.dt) ** 2 / 4.0
    assert aged.cov[0][0] == pytest.approx(n.cov[0][0] + grow, abs=0.5e-6) and aged.cov[0][1] == n.cov[0][1]
    assert np.all(np.linalg.eigvalsh(np.array(aged.cov)) > np.linalg.eigvalsh(cov))
    core.close()


def test_lockstep_waits_for_live_peers_only_and_picks_up_late_joiners() -> None:
    core = AgentCore("r0", _scenario(), clock=fake_clock())
    rng = np.random.default_rng(3)
    core.on_sense(_sense(0, rng))
    assert core.waiting_for(0, {"r1", "r2"}) == {"r1", "r2"}
    core.on_gossip(_gossip("r1", 1, 0))
    assert core.waiting_for(0, {"r1", "r2"}) == {"r2"}
    core.set_alive("r2", False)  # its liveliness token went away: stale, never blocks
    assert core.waiting_for(0, {"r1", "r2"}) == set()
    core.finish(0)
    core.on_sense(_sense(1, rng))
    assert core.waiting_for(1) == {"r1"}
    core.on_gossip(_gossip("r3", 1, 1))  # a robot nobody expected joins late
    core.on_gossip(_gossip("r1", 2, 1))
    assert core.waiting_for(1) == set()
    assert set(core.peers) == {"r1", "r2", "r3"} and not core.peers["r2"].alive
    core.close()


def test_lockstep_uses_the_peers_gossip_of_the_same_tick() -> None:
    core = AgentCore("r0", _scenario(), clock=fake_clock())
    rng = np.random.default_rng(4)
    for k in range(30):
        core.on_sense(_sense(k, rng))
        core.finish(k)
    core.on_gossip(_gossip("r1", 10, 29, ap=(1.0, 1.0)))
    core.on_sense(_sense(30, rng))
    core.on_gossip(_gossip("r1", 11, 30, ap=(2.0, 2.0)))
    core.on_gossip(_gossip("r1", 12, 31, ap=(3.0, 3.0)))  # a fast peer is already one tick ahead
    est, _ = core.finish(30)
    fix = core.fixes["ap0"]
    assert est.neighbors["r1"].x == pytest.approx(fix.x + 0.2 - 2.0, abs=0.5e-4 + 1e-12)  # 0.1 mm on the wire
    core.close()


def test_same_messages_same_outputs() -> None:
    """Two cores fed the same messages give identical estimates, commands and gossip."""

    def run() -> list[bytes]:
        core = AgentCore("r0", _scenario("agent.gp.retrain_every=5"), clock=fake_clock())
        rng = np.random.default_rng(5)
        out = []
        for k in range(50):
            g = core.on_sense(_sense(k, rng))
            core.on_gossip(_gossip("r1", k + 1, k))
            est, cmd = core.finish(k)
            out += [encode(g), encode(est), encode(cmd)]  # type: ignore[arg-type]
        core.close()
        return out

    assert run() == run()


@pytest.mark.parametrize("background", [False, True])
def test_background_refit_applies_at_a_fixed_sample(background: bool) -> None:
    """A worker-thread refit gives the same estimates as an inline one: applied at a fixed sample."""
    sc = _scenario("agent.gp.retrain_every=5")
    ref = AgentCore("r0", sc, clock=fake_clock())
    other = AgentCore("r0", sc, clock=fake_clock(), background=background)
    rng_a, rng_b = np.random.default_rng(6), np.random.default_rng(6)
    for k in range(45):
        ga, gb = ref.on_sense(_sense(k, rng_a)), other.on_sense(_sense(k, rng_b))
        assert ga == gb, k
    assert ref.estimator.refits == other.estimator.refits > 3
    ref.close()
    other.close()


@pytest.mark.serial  # reads measured CPU time
def test_realtime_core_learns_from_skipped_ticks_and_gossips_every_kth() -> None:
    """Behind in real time: older senses are learnt (samples grow) but not estimated (counted)."""
    sc = _scenario("clock=realtime")
    core = AgentCore("r0", sc, clock=fake_clock())
    rng = np.random.default_rng(1)
    senses = [_sense(k, rng) for k in range(6)]
    assert core.absorb(senses[0]) and core.absorb(senses[1])
    assert not core.absorb(senses[1])  # a stale tick is ignored, not learnt twice
    g = core.on_sense(senses[2])
    assert g is not None and g.tick == 2 and core.estimator.samples == 3 and core.skipped == 2
    # 3 robots at 30 Hz take in 60 gossips/s: under the budget, so every tick is gossiped
    assert core.gossip_every == 1 and all(core.gossip_due(t) for t in range(5))
    big = AgentCore("r3", _scenario("clock=realtime", "robots.count=50", "dt=0.1"), clock=fake_clock())
    assert big.gossip_every == 5  # 49 peers at 10 Hz: 490/s against a budget of 100/s
    assert [t for t in range(10) if big.gossip_due(t)] == [2, 7]  # staggered by robot index
    lock = AgentCore("r3", _scenario("robots.count=50", "dt=0.1"), clock=fake_clock())
    assert lock.gossip_every == 1  # lockstep: every tick, the paper's semantics
    # 50 agents on one 2-core machine (swarm run): 50 gossips a second each, every 10th tick
    shared = Budgets.for_machine(50, 10.0, 2)
    assert shared.gossip_per_s == 50.0
    one_host = AgentCore("r3", _scenario("clock=realtime", "robots.count=50", "dt=0.1"), clock=fake_clock(),
                         budgets=shared)
    assert one_host.gossip_every == 10 and [t for t in range(20) if one_host.gossip_due(t)] == [7, 17]
    assert one_host.estimator.first_fit_spread == shared.first_fit_spread


def test_real_time_robots_take_turns_at_the_ap_claim_check() -> None:
    """Once a second each, in windows staggered by robot index (not all 50 on the same tick), and
    once per window for a robot that skips ticks."""
    sc = _scenario("clock=realtime", "robots.count=50", "dt=0.1")
    r0, r3, late = (AgentCore(r, sc, clock=fake_clock()) for r in ("r0", "r3", "r3"))
    assert [t for t in range(30) if r0.judge_turn(t)] == [0, 10, 20]
    assert [t for t in range(30) if r3.judge_turn(t)] == [0, 7, 17, 27]
    assert [t for t in range(1, 30, 2) if late.judge_turn(t)] == [1, 7, 17, 27]


@pytest.mark.parametrize(("robots", "every"), [(3, 50), (11, 50), (12, 100), (50, 250)])
def test_map_summaries_taken_in_at_most_two_a_second(robots: int, every: int) -> None:
    """Each robot publishes one map summary a period; above 11 robots the period grows so an
    agent takes in at most MAP_RECEIVE_PER_S (2) a second from all its peers, staggered over the
    period, each map holding the bytes of the longer period (within the sender's budget)."""
    sc = _scenario(f"robots.count={robots}", "dt=0.1", "ticks=1000")  # period_s 5: 50 ticks
    cores = [AgentCore(f"r{i}", sc, clock=fake_clock()) for i in range(robots)]
    assert {c.map_every for c in cores} == {every}
    period_s = every * sc.dt
    published = sorted(t for c in cores[1:] for t in range(every, 3 * every) if c.map_due(c.index, t))
    assert len(published) == 2 * (robots - 1)  # r0's peers, once a period each
    assert (robots - 1) / period_s <= MAP_RECEIVE_PER_S or robots <= 11
    if robots == 50:  # 5 ticks apart: no second of run time takes in more than 2
        assert max(sum(1 for t in published if s <= t < s + 10) for s in range(every, 2 * every)) <= 2
    budget = min(sc.agent.alignment.bytes_per_s, 40_000 / (robots - 1))  # bytes/s a sender may send
    sent = cores[0].map_cells_max * (16 + 12 * len(sc.access_points)) / period_s
    assert 0.95 * budget <= sent <= budget


@pytest.mark.serial  # reads measured CPU time
def test_realtime_finish_looks_only_at_what_changed_and_equals_a_full_pass() -> None:
    """Real time at large N a peer gossips every k-th tick, and Eq. 11, the map alignment and
    the AP-claim check are redone only for the peers whose inputs changed (``incremental``). The
    estimates must be those of a full pass over every peer every tick: r0 twice, both ways, with
    11 peers whose paths cross its own (their maps overlap r0's), gossiping every 2nd tick."""
    sets = ["clock=realtime", "robots.count=12", "dt=0.1", "agent.alignment.period_s=1.0"]
    sc = _scenario(*sets)
    quiet = _scenario(*sets, "agent.warmup_samples=100000")  # the peers only map: no fits
    cores = {inc: AgentCore("r0", sc, clock=fake_clock()) for inc in (False, True)}
    for inc, c in cores.items():
        c.incremental = inc
        c.estimator.refit_budget_ms = math.inf  # refits spaced by samples, not by CPU time
    peers = {f"r{k}": AgentCore(f"r{k}", quiet, clock=fake_clock()) for k in range(1, 12)}
    assert cores[True].gossip_every == 2  # 11 peers at 10 Hz against 100 gossips a second
    rng = np.random.default_rng(4)
    seq = dict.fromkeys(peers, 0)
    late: list[MapSummary] = []  # maps arrive a tick after they are made (a peer's map and gossip
    # are due at the same ticks: on time, a new map would always come with a new fix)
    out: dict[bool, list[tuple[object, object]]] = {False: [], True: []}
    for tick in range(160):
        s0 = _sense(tick, rng)
        for c in cores.values():
            c.on_sense(s0)
            c.map_message(tick)  # its own map, as published: what the peers' maps align with
        for k, (rid, p) in enumerate(peers.items(), start=1):
            # the peer's own spiral, phase-shifted: its RSSI from the same law (a shared frame)
            s = replace(_sense(tick + 7 * k, rng, rid), tick=tick)
            p.on_sense(s)
            if (m := p.map_message(tick)) is not None:
                late.append(m)
            if p.gossip_due(tick):
                seq[rid] += 1
                g = replace(_gossip(rid, seq[rid], tick, ap=(0.8 + 0.01 * k, 0.3)), pose=s.odom)
            for c in cores.values():
                if p.gossip_due(tick):
                    c.on_gossip(g)
        for m in [m for m in late if m.tick < tick]:
            late.remove(m)
            for c in cores.values():
                c.on_map(m)
        for inc, c in cores.items():
            est, _ = c.finish(tick)
            out[inc].append((est.ap, est.neighbors))
    # equal to the last bits but for the frame heading's: a kept result holds the heading its
    # Eq. 11 fix was computed with (within HEADING_TOL_RAD), as the Eq. 11 memo always has
    assert [ap for ap, _ in out[True]] == [ap for ap, _ in out[False]]
    for (_, a), (_, b) in zip(out[True], out[False], strict=True):
        assert a.keys() == b.keys()
        for rid in a:
            assert a[rid].age_ticks == b[rid].age_ticks
            assert (a[rid].x, a[rid].y, *a[rid].cov[0], *a[rid].cov[1]) == pytest.approx(
                (b[rid].x, b[rid].y, *b[rid].cov[0], *b[rid].cov[1]), rel=1e-12, abs=1e-12)
    inc = cores[True]
    assert any(a.grid is not None for a in inc._aligned.values()), "no map overlap: alignment untested"
    assert len(out[True][-1][1]) == len(peers)
