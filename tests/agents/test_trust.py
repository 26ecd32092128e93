"""The agent core's side of robust fusion: a replay is refused and named, a byzantine robot's
gossip is altered as it leaves (faults.byzantine), honest gossip names nobody."""

from __future__ import annotations

import math

import pytest

from agents.core import AgentCore
from swarm.experiments.offline import simulate
from swarm.faults import REPLAY_LAG_TICKS
from swarm.messages import ApEstimate, ChannelSummary, Gossip, Pose, Sense
from swarm.scenario import load_scenario
from tests.conftest import SCENARIOS


def _gossip(robot: str, seq: int, tick: int) -> Gossip:
    return Gossip(v=1, robot=robot, seq=seq, tick=tick, ap={"ap0": ApEstimate(x=1.0, y=2.0, var=0.1)},
                  pose=Pose(x=0.0, y=0.0, theta=0.0), frame_heading=0.0,
                  channel={"ap0": ChannelSummary(d0=-20.0, eta=3.0, info=(1.0, 0.0, 10.0))})


def test_a_fresh_seq_on_an_older_tick_is_a_replay_refused_and_named() -> None:
    core = AgentCore("r0", load_scenario(SCENARIOS / "byzantine.yaml"))
    assert core.on_gossip(_gossip("r4", 1, 10)) and core.on_gossip(_gossip("r4", 2, 11))
    assert not core.on_gossip(_gossip("r4", 3, 5))  # recorded traffic sent again under a new seq
    assert core.peers["r4"].latest is not None and core.peers["r4"].latest.tick == 11
    assert core.trust.suspects == {"r4": "replay"}
    assert core.on_gossip(_gossip("r3", 1, 4)) and core.on_gossip(_gossip("r3", 2, 4))  # a re-send of a tick: fine
    assert core.trust.suspects == {"r4": "replay"}
    core.close()


def _voter(robot: str, tick: int, room: bool | None, seq: int | None = None) -> Gossip:
    channel = None if room is None else {"ap0": ChannelSummary(room=True) if room else
                                         ChannelSummary(d0=-20.0, eta=3.0, info=(1.0, 0.0, 10.0))}
    return Gossip(v=1, robot=robot, seq=tick if seq is None else seq, tick=tick,
                  ap={"ap0": ApEstimate(x=1.0, y=2.0, var=0.1)},
                  pose=Pose(x=0.0, y=0.0, theta=0.0), frame_heading=0.0, channel=channel)


def test_the_room_scale_verdict_is_half_the_swarm_and_a_suspect_has_no_vote() -> None:
    """Five robots. r0 has no fit of its own (no verdict): two of its four peers saying "building"
    are half, one is not; with a clear "no" of its own r0 makes five verdicts, and two are not
    enough. A peer without a channel entry has said "no"; nobody at all is a "no"."""
    core = AgentCore("r0", load_scenario(SCENARIOS / "byzantine.yaml"))
    assert not core._swarm_room("ap0")  # no peer yet
    for rid, room in (("r1", True), ("r2", False), ("r3", None), ("r4", False)):
        core.on_gossip(_voter(rid, 10, room))
    assert not core._swarm_room("ap0")
    core.on_gossip(_voter("r4", 11, True))
    assert core._swarm_room("ap0")
    core.estimator.room_verdict = lambda ap: False  # type: ignore[method-assign]  # its own fit: iid
    assert not core._swarm_room("ap0")
    del core.estimator.room_verdict  # its own fit cannot tell again
    assert not core.on_gossip(_voter("r4", 5, True, seq=12))  # a replay: r4 is a suspect now ...
    assert core.trust.suspects == {"r4": "replay"} and not core._swarm_room("ap0")  # ... without a vote
    core.close()


def _run_liar(sets: list[str], ticks: int) -> list[list[Gossip]]:
    sc = load_scenario(SCENARIOS / "byzantine.yaml", sets)
    core = AgentCore("r4", sc)
    out = []
    for t in range(ticks):
        # a loop past an AP at (0.5, 0.3) of its own frame, readings from the log-distance law
        x, y = 1.2 * math.sin(0.05 * t), 0.9 * (1.0 - math.cos(0.07 * t))
        rssi = -20.0 - 30.0 * math.log10(max(math.hypot(x - 0.5, y - 0.3), 0.1)) + 1.5 * math.sin(1.7 * t)
        core.on_sense(Sense(v=1, robot="r4", tick=t, t=t * sc.dt, odom=Pose(x=x, y=y, theta=0.0),
                            compass=0.0, rssi={"ap0": rssi}))
        out.append(core.outgoing(t))
        core.finish(t)
    core.close()
    return out


def test_a_byzantine_robot_replays_its_old_gossip_under_a_fresh_seq() -> None:
    out = _run_liar(["faults.byzantine.robot=r4", "faults.byzantine.replay=true"], REPLAY_LAG_TICKS + 3)
    assert all(len(o) == 1 for o in out[:REPLAY_LAG_TICKS])
    genuine, replay = out[REPLAY_LAG_TICKS]
    assert replay.tick == 0 and replay.seq > genuine.seq and genuine.tick == REPLAY_LAG_TICKS
    seqs = [g.seq for o in out for g in o]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)


def test_a_byzantine_robot_shifts_its_ap_estimates_as_they_leave() -> None:
    honest = _run_liar([], 60)
    liar = _run_liar(["faults.byzantine.robot=r4", "faults.byzantine.ap_offset_m=3.0",
                      "faults.byzantine.d0_offset_db=20.0"], 60)
    pairs = [(h[0], g[0]) for h, g in zip(honest, liar, strict=True) if h[0].ap]
    assert pairs
    for h, g in pairs:
        assert abs(g.ap["ap0"].x - h.ap["ap0"].x - 3.0) < 1e-3 and g.ap["ap0"].y == h.ap["ap0"].y
        if h.channel:
            assert abs(g.channel["ap0"].d0 - h.channel["ap0"].d0 - 20.0) < 1e-2  # type: ignore[index]


def _named(lie: str, seed: int = 3, ticks: int = 200, *more: str) -> dict[str, list[str]]:
    """Who named whom in a seeded offline run of scenarios/byzantine.yaml with r4 lying."""
    sc = load_scenario(SCENARIOS / "byzantine.yaml", [f"seed={seed}", f"ticks={ticks}", "faults.byzantine.robot=r4", lie,
                                                      *more])
    return simulate(sc).suspects


def test_a_d0_liar_is_named_by_every_honest_robot_and_nobody_else_is() -> None:
    assert _named("faults.byzantine.d0_offset_db=20.0") == {"r0": ["r4"], "r1": ["r4"], "r2": ["r4"], "r3": ["r4"],
                                                           "r4": []}


# 4: only the AP-claim checks can tell (its level gap is 5 dB); 10: the liar's claims are never
# confident enough for the misfit check, only its own map's posterior tells, and since the claim's
# own covariance (0.5-0.75 m std) counts in that test, only once its map is sharp: after tick 200
@pytest.mark.parametrize(("seed", "ticks"), [(3, 200), (4, 200), (10, 300)])
def test_an_ap_liar_is_named_by_every_honest_robot_and_nobody_else_is(seed: int, ticks: int) -> None:
    assert _named("faults.byzantine.ap_offset_m=3.0", seed, ticks) == {"r0": ["r4"], "r1": ["r4"], "r2": ["r4"],
                                                                "r3": ["r4"], "r4": []}


def test_a_robot_withholding_its_channel_sends_none_and_is_not_named() -> None:
    honest = _run_liar([], 60)
    out = _run_liar(["faults.byzantine.robot=r4", "faults.byzantine.withhold_channel=true"], 60)
    assert any(g.channel for o in honest for g in o)  # there was something to withhold
    assert all(g.channel is None for o in out for g in o)
    assert [g.ap for o in out for g in o] == [g.ap for o in honest for g in o]  # the rest as it was


# seed 1: r4's own AP posterior never gets tight enough (0.3 m std) for an honest robot to share
# its channel, so the plain d0 lie never leaves it; the eager one is named by every honest robot at
# tick 59 here, and over the same window the plain one by nobody
EAGER_TICKS = 100


def test_an_eager_d0_liar_lies_where_an_honest_robot_would_share_nothing_and_is_named() -> None:
    lie = "faults.byzantine.d0_offset_db=20.0"
    assert _named(lie, 1, EAGER_TICKS) == {r: [] for r in ("r0", "r1", "r2", "r3", "r4")}
    assert _named(lie, 1, EAGER_TICKS, "faults.byzantine.eager_channel=true") == {
        "r0": ["r4"], "r1": ["r4"], "r2": ["r4"], "r3": ["r4"], "r4": []}
