"""The agent's cycle as a pure core driven by plain messages (no zenoh), with an injectable clock.

Per tick: ``on_sense`` (add the sample, HGP search, build the gossip) -> peers' ``on_gossip`` ->
``finish`` (Eq. 11 for every peer with gossip, the estimate, the behaviour's command). The process
(:mod:`agents.process`) only moves messages between zenoh and this object.
"""

from __future__ import annotations

import math
import time
from collections import Counter, deque
from collections.abc import Callable, Iterable
from concurrent.futures import Future
from dataclasses import dataclass, field

import numpy as np

from agents.behaviors import (
    STALL_TICKS,
    MotionLimits,
    WalkState,
    explore,
    meeting,
    random_walk,
    rendezvous,
    source_seek,
)
from agents.checkpoint import Checkpoint, Journal
from agents.estimation.alignment import CELL_M, Alignment, CellMap, aligned_fix, alignment, cell_map
from agents.estimation.ap_posterior import BASE_PRIOR, Gaussian2, arena_prior
from agents.estimation.channel import fused_prior
from agents.estimation.relative import Cov2, FrameView, RelativeFix, locate_neighbors, rot
from agents.estimation.trust import (
    CLAIM_MAX_VAR,
    CLAIM_MIN_JUDGED,
    MIN_JUDGED,
    claim_chi2,
    claim_outliers,
    level_contradicts,
    map_level,
    map_misfit,
    map_posterior,
    misfit_outliers,
)
from agents.estimator import ApFix, EstimatorConfig, RobotEstimator
from agents.explore import Belief, Blocked, plan_goal
from agents.realtime import Budgets, TickBucket
from agents.trust import TrustBook
from swarm.faults import REPLAY_LAG_TICKS, gossip_at, replayed, silent, tampered
from swarm.messages import (
    ApEstimate,
    ChannelSummary,
    Cmd,
    Estimate,
    Gossip,
    MapSummary,
    Neighbor,
    Pose,
    Sense,
    Timing,
    sym2,
)
from swarm.scenario import Scenario

HISTORY_TICKS = 64  # gossip kept per peer, to answer lockstep ticks exactly
CHANNEL_SHARE_MAX_VAR = 0.3**2  # m^2 per axis: AP posterior tight enough to summarise the channel
DETOUR_TICKS = 90  # rendezvous: explore this long when the way to the meeting point is blocked
STALL_MOVE_M = 0.01  # driving without moving this far for STALL_TICKS is being blocked
BLOCKED_MEMORY = 16  # explore: the last blocked ways remembered (the walls a robot has bumped into)
RENDEZVOUS_EXPLORE_SAMPLES = 150  # about 5 s of exploring before heading for the others
EXPLORE_LAG_TICKS = 3  # lockstep: a goal asked of the worker at tick t is taken at t + 3 (deterministic)
PSD_ROUND_TRIES = 50  # shrinks of a rounded covariance's off-diagonal before it is dropped
WIRE_M_DECIMALS = 4  # positions on the wire: 0.1 mm
WIRE_PER_M = 10.0**WIRE_M_DECIMALS
UM2 = 1e6  # a neighbour's covariance on the wire is in whole square micrometres (m^2 times this)
MAP_LAG_TICKS = 3  # lockstep: a map summary published at tick t is used from tick t + 3 (deterministic)
MAP_CELL_BYTES = 16  # JSON bytes of a map cell's position, plus MAP_AP_BYTES per AP
MAP_AP_BYTES = 12
MAP_KEEP = 4  # map summaries kept per peer
# Eq. 11 is reused while the frame heading moved less than this (1 mm per metre of offset; fixes
# are centimetres wide) and its variance by less than 5 % (or 1e-8 rad^2)
HEADING_TOL_RAD = 1e-3
HEADING_VAR_TOL_REL = 0.05
HEADING_VAR_TOL_ABS = 1e-8
MISFIT_ETA_DECIMALS = 4  # a claim's misfit is reused while the judge's path loss exponent agrees to 1e-4
# real time: the AP-claim check runs at most this often (a new map summary arrives almost every
# tick at 50 robots, and each judgement walks every peer's claims); lockstep judges every new map.
# Once a second, not twice: at 50 robots and 10 Hz the check then costs 0.08 ms an agent-tick, not 0.11
JUDGE_PER_S = 1.0
# real time: wall seconds per second of run time for the posteriors of peers' maps (one of a
# 145-cell map, 50 robots' budget, takes about 10 ms): at scale a peer's map is judged that way
# every few minutes (0.05 ms of the 2.5 ms an agent-tick may cost), in lockstep every time
MAP_POST_S_PER_S = 0.0005
MAP_POST_BURST_S = 0.05  # the budget saved up at most
OFFSET_KEY_DECIMALS = 9  # an Eq. 11 offset's posterior is reused while its inputs agree to 1e-9
# map alignment grids redrawn per second of run time at most (a token bucket of ALIGN_BURST, stalest
# first): every map summary makes N - 1 grids stale, and a redraw is milliseconds
ALIGN_PER_S = 4.0
ALIGN_BURST = 2.0
# beyond this many peers the rate falls as 1 / (N - 1) (each peer's grid redrawn as often as at
# ALIGN_FULL_PEERS + 1 robots in all): at 50 robots the redraws were a third of the agent's main
# thread, and the alignment changed nothing there (lockstep, RESULTS section 15)
ALIGN_FULL_PEERS = 10
# map summary bytes an agent takes in per second from all its peers: above about 10 robots each
# sender's budget shrinks below ``agent.alignment.bytes_per_s`` (map traffic grows as N^2)
MAP_RECEIVE_BYTES_PER_S = 40_000.0
# map summaries an agent takes in per second of run time from all its peers, at most: above 11
# robots each sender's period grows (and its map with it, within the byte budget). At 50 robots
# most summaries taken in every 5 s were never used (the alignment redraws 0.8 grids a second
# there) and decoding and judging them was 12 % of an agent's CPU (RESULTS 0, session 29)
MAP_RECEIVE_PER_S = 2.0


@dataclass(frozen=True)
class Aligned:
    """A peer's map alignment: the maps it was drawn from, its grid (None: no overlap), when."""

    peer_map_tick: int
    own_map_tick: int
    grid: Alignment | None
    tick: int


# an alignment still to do this tick: (frame rotation angle, R p_j, Eq. 11 offset, the peer's map)
_AlignTodo = tuple[float, tuple[float, float], tuple[float, float], tuple[int, CellMap]]


@dataclass
class PeerState:
    latest: Gossip | None = None
    by_tick: dict[int, Gossip] = field(default_factory=dict)
    alive: bool = True


@dataclass
class HeadingFilter:
    """Circular mean of ``compass - odom.theta``: the odometry frame's heading (constant)."""

    s: float = 0.0
    c: float = 0.0
    n: int = 0
    mean: float = field(default=0.0, init=False)  # atan2(s, c), kept: every peer's fix asks for it every tick

    def add(self, value: float) -> None:
        self.s += math.sin(value)
        self.c += math.cos(value)
        self.n += 1
        self.mean = math.atan2(self.s, self.c)

    @property
    def var(self) -> float:
        """Variance of the mean (rad^2) from the circular spread of the readings."""
        if self.n < 2:
            return 0.0
        r = min(math.hypot(self.s, self.c) / self.n, 1.0)
        return max(-2.0 * math.log(max(r, 1e-12)), 0.0) / self.n


class AgentCore:
    """Everything one robot's agent knows and does; state is small and message-driven."""

    def __init__(self, robot: str, scenario: Scenario, *, background: bool = False,
                 clock: Callable[[], float] = time.perf_counter, budgets: Budgets | None = None) -> None:
        self.robot = robot
        self.sc = scenario
        self.index = int(robot[1:])
        self.clock = clock
        self.lockstep = scenario.clock == "lockstep"
        self.estimator = RobotEstimator(EstimatorConfig.from_scenario(scenario.agent, scenario.arena),
                                        [ap.id for ap in scenario.access_points],
                                        seed=scenario.seed * 1000 + self.index, background=background,
                                        deterministic=self.lockstep)
        self.estimator.channel_prior = self._channel_prior
        self.estimator.swarm_room = self._swarm_room
        budgets = budgets or Budgets()  # an agent alone on its machine
        self.estimator.refit_budget_ms = budgets.refit_ms_per_sample
        self.estimator.first_fit_spread = budgets.first_fit_spread
        self.motion_rng = np.random.default_rng([scenario.seed, 2, self.index])
        self.limits = MotionLimits(max_speed=scenario.robots.max_speed)
        self.walk = WalkState()
        self.heading = HeadingFilter()
        self.peers: dict[str, PeerState] = {}
        self.seq = 0
        self.tick = -1
        self.pose = (0.0, 0.0, 0.0)
        self.fixes: dict[str, ApFix] = {}
        self._t_sense = 0.0
        self._hgp_ms = 0.0
        self._gossip: Gossip | None = None
        self._result: tuple[Estimate, Cmd] | None = None
        self._wire_cache: dict[str, tuple[ApFix, ApEstimate, ChannelSummary | None]] = {}
        # per peer: (fix, its position and covariance rounded for the wire)
        self._neighbor_wire: dict[str, tuple[RelativeFix, float, float, int, float, int]] = {}
        self._widen_um2: dict[int, int] = {}  # age in ticks -> what it adds to each variance (um^2)
        self._made: dict[int, Gossip] = {}  # own gossip by tick
        # real time: each agent gossips every k-th tick (staggered by robot), k chosen so every
        # agent takes in at most its gossip budget a second: gossip traffic grows as N^2, and a
        # peer's pose k ticks old costs k * max_speed * dt of error at most
        rate = scenario.speed / scenario.dt
        self.gossip_every = 1 if self.lockstep else max(
            1, math.ceil((scenario.robots.count - 1) * rate / budgets.gossip_per_s))
        self._plan: tuple[int, Future[tuple[float, float]]] | None = None  # explore: (tick asked, the worker's job)
        self._blocked: deque[Blocked] = deque(maxlen=BLOCKED_MEMORY)  # explore: the ways driven in vain
        self._push: tuple[float, float, int] | None = None  # (x, y) driving forward from, ticks since
        self._detour_until = -1  # rendezvous: explore until this tick (the way was blocked)
        self._held = False  # rendezvous: met and blocked on the way in: standing still while met
        self.ignored = 0  # duplicate / out-of-order messages
        self.skipped = 0  # real-time ticks learnt from but not estimated (the agent was behind)
        self.recovered = 0  # samples fetched from the world's history after a restart
        self.gossip_dropped = 0  # gossip the fault model (faults.gossip_drop) did not send
        self.journal: Journal | None = None  # the checkpoint, when the process keeps one
        al = scenario.agent.alignment
        # ticks between map summaries: period_s, times map_stretch at large N (robots staggered
        # map_stretch ticks apart, so the stretched period is spread over the swarm as before)
        peers = max(1, scenario.robots.count - 1)
        self.map_stretch = max(1, math.ceil(peers / (MAP_RECEIVE_PER_S * al.period_s)))
        self.map_every = max(1, math.ceil(al.period_s / scenario.dt)) * self.map_stretch
        n_aps = len(scenario.access_points)
        send_bytes_per_s = min(al.bytes_per_s, MAP_RECEIVE_BYTES_PER_S / peers)
        self.map_cells_max = max(1, int(send_bytes_per_s * al.period_s * self.map_stretch
                                        / (MAP_CELL_BYTES + MAP_AP_BYTES * n_aps)))
        self.own_map: CellMap | None = None  # as last published (peers align against this one)
        self.own_map_tick = -1
        self.peer_maps: dict[str, list[tuple[int, CellMap]]] = {}  # per peer: (tick, map), oldest first
        self._aligned: dict[str, Aligned] = {}
        # the redraw budget (ALIGN_PER_S, shared out when there are many peers)
        self._align_bucket = TickBucket(
            ALIGN_PER_S * min(1.0, ALIGN_FULL_PEERS / max(1, scenario.robots.count - 1)), ALIGN_BURST, scenario.dt)
        # (own fixes, heading, the gossip each peer's kept fix in _eq11_out was computed from)
        self._eq11_memo: tuple[tuple[ApFix, ...], tuple[float, ...], dict[str, Gossip]] = ((), (), {})
        self._align_memo: dict[str, tuple[RelativeFix, Aligned, RelativeFix]] = {}  # per peer: (fix, grid, result)
        # real time, between ticks: each peer's fix is recomputed only where an input changed (a
        # peer gossips every k-th tick at large N, and 49 peers walked every tick were most of
        # finish): Eq. 11's and the alignment's results are kept, with what changed since
        self.incremental = not self.lockstep
        self._eq11_out: dict[str, RelativeFix] = {}
        self._align_out: dict[str, RelativeFix] = {}
        self._align_own_tick = -1  # the own map the kept alignments were drawn against
        # the peers waiting for a grid redraw: their todo and queue entries and their result
        # meanwhile (at 50 robots most peers wait, each redrawn about once a minute)
        self._align_wait: dict[str, tuple[_AlignTodo, tuple[int, int, str], RelativeFix]] = {}
        self._maps_new: set[str] = set()  # peers with a new map summary since the last finish
        self._map_version = 0  # map summaries taken in (the AP-claim check runs when it moves)
        self._judge_version: tuple[int, int, int] = (-1, -1, -1)
        self._judge_tick = -(10**9)  # the last tick judged (real time)
        self._judge_every = max(1, round(1.0 / (JUDGE_PER_S * scenario.dt)))
        self._peer_order: list[str] = []  # self.peers sorted by robot index
        self._offset_post: dict[str, tuple[Alignment, tuple[float, ...], tuple[np.ndarray, np.ndarray]]] = {}
        self._map_ticks: dict[tuple[int, int], int | None] = {}  # (robot, period start) -> its map's tick
        self.first_tick = -1  # the first tick this process sensed (it heard no map before it)
        self.trust = TrustBook(robot)
        self._judged: tuple[tuple[str, int], ...] = ()  # the peers' map ticks last judged
        self._claim_failed_on: dict[str, int] = {}  # the map tick of each peer's last failed AP claims
        self._misfits: dict[tuple[str, str], tuple[tuple[float, ...], CellMap, float | None]] = {}
        self._map_posts: dict[tuple[str, str], tuple[CellMap, float, Gaussian2 | None]] = {}
        self._map_post_bucket = TickBucket(MAP_POST_S_PER_S, MAP_POST_BURST_S, scenario.dt)  # wall seconds
        self.byzantine = (scenario.faults.byzantine if scenario.faults.byzantine is not None
                          and scenario.faults.byzantine.robot == robot else None)  # this agent lies (a test)
        ax, ay = scenario.arena.x, scenario.arena.y
        self.suspect_var = ((ax[1] - ax[0]) ** 2 + (ay[1] - ay[0]) ** 2) / 4.0  # (half the diagonal)^2

    # ---------------------------------------------------------------- sensing
    def on_sense(self, s: Sense) -> Gossip | None:
        """Process tick ``s.tick``; returns the gossip to publish (the same one on a re-send)."""
        if s.tick == self.tick and self._gossip is not None:
            return self._gossip  # world re-sent this tick: idempotent
        if s.tick < self.tick:
            self.ignored += 1
            return None
        fresh = s.tick > self.tick
        self._t_sense = self.clock()
        if fresh:
            self._learn(s)
        # else: a tick learnt without an estimate (absorbed, or recovered after a restart) asked
        # for again (the lockstep world re-sends it): estimate it, learning nothing twice
        t0 = self.clock()
        self.fixes = self.estimator.locate((s.odom.x, s.odom.y))
        self._hgp_ms = (self.clock() - t0) * 1e3
        self.seq += 1
        pose = Pose(x=round(s.odom.x, 4), y=round(s.odom.y, 4), theta=round(s.odom.theta, 5))
        self._gossip = Gossip(v=1, robot=self.robot, seq=self.seq, tick=s.tick, ap=self._ap_dict(),
                              pose=pose, frame_heading=round(self.heading.mean, 5),
                              channel=self._channel_dict())
        self._made[s.tick] = self._gossip  # kept while a delayed send may still want it
        keep = max(self.sc.faults.gossip_delay_ticks, REPLAY_LAG_TICKS if self.byzantine else 0)
        for t in [t for t in self._made if t < s.tick - keep]:
            del self._made[t]
        if self.journal is not None:  # before the gossip leaves: a checkpoint's seq is never behind
            self.journal.tick(s if fresh else None, self.seq)
            self.journal.hyper(self.estimator.hyper, self.estimator.models)
        return self._gossip

    def gossip_due(self, tick: int) -> bool:
        """Whether this tick's gossip is sent (always in lockstep)."""
        return (tick + self.index) % self.gossip_every == 0

    def outgoing(self, tick: int) -> list[Gossip]:
        """The gossip to publish at ``tick``: this tick's, or with ``faults.gossip_delay_ticks`` an
        older one; none when the fault model drops it or the real-time budget skips the tick. A
        byzantine robot's (``faults.byzantine``) is altered as it leaves, a replay follows it."""
        if not self.gossip_due(tick):
            return []
        made = gossip_at(self.sc, self.index, tick)
        if made is None:
            self.gossip_dropped += 1
            return []
        g = self._made.get(made)
        if g is None:
            return []
        if self.byzantine is None:
            return [g]
        out = [tampered(self.byzantine, g)]
        if (old := replayed(self.byzantine, self._made, made, self.seq + 1)) is not None:
            self.seq += 1
            out.append(old)
        return out

    def absorb(self, s: Sense, recovered: bool = False) -> bool:
        """Real time, behind: learn from tick ``s.tick``'s sample but neither estimate nor gossip
        it (a newer sense is already queued: estimating a stale tick helps nobody). ``recovered``:
        a sample fetched from the world's history after a restart (counted apart)."""
        if s.tick <= self.tick:
            self.ignored += 1
            return False
        self._learn(s)
        self._gossip = None
        if recovered:
            self.recovered += 1
        else:
            self.skipped += 1
        if self.journal is not None:
            self.journal.tick(s, self.seq)
        return True

    def restore(self, ckpt: Checkpoint) -> None:
        """Resume a restarted agent from its checkpoint: every sample learnt again in tick order,
        without refits on the way, then one refit with the saved hyperparameters; gossip goes on
        above the last ``seq`` sent, so peers take it as new."""
        for s in sorted(ckpt.senses, key=lambda m: m.tick):
            if s.tick > self.tick:
                self._learn(s, schedule=False)
        self.seq = max(self.seq, ckpt.seq)
        self.estimator.restore(ckpt.hyper, ckpt.models)
        self.fixes = self.estimator.locate(self.pose[:2])
        self._gossip = None

    def _learn(self, s: Sense, schedule: bool = True) -> None:
        if self.first_tick < 0 and schedule:
            self.first_tick = s.tick
        self.tick = s.tick
        self._result = None
        self.pose = (s.odom.x, s.odom.y, s.odom.theta)
        self.heading.add(s.compass - s.odom.theta)
        self.estimator.frame_heading = self.heading.mean
        self.estimator.add((s.odom.x, s.odom.y), dict(s.rssi), schedule=schedule)

    def _ap_dict(self) -> dict[str, ApEstimate]:
        # 0.1 mm and 4 significant digits of (co)variance: far below the estimator's accuracy,
        # and it keeps a one-AP gossip under 300 bytes
        return {a: self._rounded(a, f)[0] for a, f in self.fixes.items() if f.ready}

    def _channel_dict(self) -> dict[str, ChannelSummary] | None:
        """This robot's own evidence about each AP's channel (never the fused prior)."""
        out = {a: c for a, f in self.fixes.items() if f.ready and (c := self._rounded(a, f)[1]) is not None}
        return out or None

    def _rounded(self, ap: str, f: ApFix) -> tuple[ApEstimate, ChannelSummary | None]:
        """The wire form of one AP fix, computed once per fix (a fix changes only at a refit)."""
        hit = self._wire_cache.get(ap)
        if hit is not None and hit[0] is f:
            return hit[1], hit[2]
        est = ApEstimate(x=round(f.x, WIRE_M_DECIMALS), y=round(f.y, WIRE_M_DECIMALS), var=_sig(f.var),
                         cov=_psd_round(f.cov) if f.cov is not None else None)
        channel = None
        # a Gaussian summary of the channel is honest only once the AP is roughly located:
        # marginalised over a box-wide posterior of c, (d0, eta) are far from Gaussian (the model's
        # own posterior says so: the discrepancy widens where c is, not what d0 and eta are given c)
        room = self.estimator.room_verdict(ap) is True
        eager = self.byzantine is not None and self.byzantine.eager_channel  # a test liar's
        if f.posterior is not None and (f.posterior.model_var < CHANNEL_SHARE_MAX_VAR or eager):
            own = f.posterior.own_beta
            info = np.linalg.inv(own.cov)
            channel = ChannelSummary(d0=round(float(own.mean[0]), 3), eta=round(float(own.mean[1]), 4),
                                     info=_psd_round((info[0, 0], info[0, 1], info[1, 1])), room=room)
        elif room:  # the verdict alone: a robot whose field is a building's says so before it locates the AP
            channel = ChannelSummary(room=True)
        self._wire_cache[ap] = (f, est, channel)
        return est, channel

    def _channel_prior(self, ap: str) -> Gaussian2:
        """The base prior times the latest own-evidence summary for ``ap`` of every peer whose
        summary agrees with its own map (robust fusion)."""
        peers = {}
        for rid in sorted(self.peers):
            g = self.peers[rid].latest
            if g is not None and g.channel and (c := g.channel.get(ap)) is not None and c.located:
                assert c.d0 is not None and c.eta is not None and c.info is not None  # located
                summary = Gaussian2(np.array([c.d0, c.eta]), np.linalg.inv(np.array(sym2(c.info))))
                if (level := self._own_map_level(rid, g, ap, c.eta)) is not None \
                        and level_contradicts(level, c.d0, float(summary.cov[0, 0])):
                    self.trust.fail(rid, "channel", f"{ap} summary d0 {c.d0:.1f} dB, its own map says {level:.1f}")
                    continue
                peers[rid] = summary
        # no consensus screen: on ble-tracks honest summaries sit 16-31 chi-square from the
        # others' (real radio), and leaving them out cost the honest swarm 14 % relative RMSE
        return fused_prior(list(peers.values())) if peers else BASE_PRIOR

    def _swarm_room(self, ap: str) -> bool:
        """Whether at least half of the robots with a verdict on ``ap``'s field say it is a
        room-scale one (room-scale discrepancy; it matters only where this robot's own fit says no
        or cannot tell, since its own "building" opens the term anyway). The verdicts: every peer
        that has fitted the AP ("building" if it says so, else "no") and this robot when its own
        fit has no field of room length ("no"). A robot that keeps to one room fits its walls as a
        weak fine-scale field and cannot tell; its peers in other rooms see them. Suspects have no
        vote; nobody saying "building" is a "no"."""
        voters = [g for rid, p in self.peers.items() if rid not in self.trust.suspects
                  and (g := p.latest) is not None and ap in g.ap]
        votes = sum(1 for g in voters if g.channel and ap in g.channel and g.channel[ap].room)
        counted = len(voters) + (self.estimator.room_verdict(ap) is False)
        return votes > 0 and 2 * votes >= counted

    def _own_map_level(self, rid: str, g: Gossip, ap: str, eta: float) -> float | None:
        """The d0 peer ``rid``'s own map implies at its own claim for ``ap`` (None: no map or claim),
        or where its own map puts the AP once its claims are named as contradicting its map."""
        pm = self._peer_map(rid, self.tick)
        if pm is None or ap not in pm[1].aps or ap not in g.ap:
            return None
        cm, k = pm[1], pm[1].aps.index(ap)
        at = np.array([g.ap[ap].x, g.ap[ap].y])
        # a peer named for AP claims its own map contradicts: the level where its map puts the AP
        # (a shifted claim alone must not cost the swarm its channel evidence)
        if self.trust.named(rid, "ap_claim") and (post := self._map_post(rid, ap, cm, g.frame_heading)) is not None:
            at = post.mean
        return map_level(cm.P, cm.M[:, k], cm.N[:, k], at, eta)

    # ---------------------------------------------------------------- map summaries
    def _map_tick_of_period(self, robot_index: int, period_start: int) -> int | None:
        """The tick robot ``robot_index`` publishes the map summary of the period starting at
        ``period_start`` (its first tick with a sense there: robots of a recording are often
        silent), None when it senses at none of them."""
        key = (robot_index, period_start)
        if key not in self._map_ticks:
            end = min(period_start + self.map_every, self.sc.ticks)
            self._map_ticks[key] = next((t for t in range(max(period_start, 0), end)
                                         if not silent(self.sc, robot_index, t)), None)
        return self._map_ticks[key]

    def _period_of(self, robot_index: int, tick: int) -> int:
        """The start of the map period holding ``tick`` (periods staggered by robot)."""
        return tick - (tick + robot_index * self.map_stretch) % self.map_every

    def map_due(self, robot_index: int, tick: int) -> bool:
        """Whether robot ``robot_index`` publishes a map summary at ``tick``."""
        return (self.sc.agent.alignment.enabled
                and self._map_tick_of_period(robot_index, self._period_of(robot_index, tick)) == tick)

    def map_message(self, tick: int) -> MapSummary | None:
        """This tick's map summary to publish (after :meth:`on_sense`), or None when not due. The
        cells with the most readings are kept, up to the byte budget."""
        if not self.map_due(self.index, tick) or tick != self.tick:
            return None
        cm = self.current_map()
        if cm.cells > self.map_cells_max:
            keep = np.sort(np.argsort(-cm.N.sum(1), kind="stable")[: self.map_cells_max])
            cm = CellMap(cm.aps, cm.P[keep], cm.M[keep], cm.N[keep])
        self.own_map, self.own_map_tick = cm, tick
        return MapSummary(v=1, robot=self.robot, tick=tick, cell_m=CELL_M, aps=list(cm.aps),
                          x=[round(float(v), 3) for v in cm.P[:, 0]], y=[round(float(v), 3) for v in cm.P[:, 1]],
                          m=[[None if not math.isfinite(v) else round(float(v), 1) for v in row] for row in cm.M],
                          n=[[round(float(v), 2) for v in row] for row in cm.N])

    def current_map(self) -> CellMap:
        """This robot's map summary from every sample it keeps (before the byte budget)."""
        return cell_map({a: self.estimator.samples_of(a) for a in self.estimator.ap_ids})

    def on_map(self, m: MapSummary) -> None:
        """Keep a peer's map summaries in tick order (the newest few: lockstep picks by tick)."""
        if m.robot == self.robot:
            return
        shape = (len(m.x), len(m.aps))  # validated: one row of len(aps) per cell
        M = np.array(m.m, dtype=float).reshape(shape)  # null (not heard there) becomes NaN
        cm = CellMap(tuple(m.aps), np.column_stack([m.x, m.y]).reshape(-1, 2), M, np.array(m.n, float).reshape(shape))
        maps = self.peer_maps.setdefault(m.robot, [])
        if any(t == m.tick for t, _ in maps):
            return  # a re-send
        maps.append((m.tick, cm))
        maps.sort(key=lambda v: v[0])
        del maps[:-MAP_KEEP]
        self._maps_new.add(m.robot)
        self._map_version += 1

    def _map_tick_for(self, robot_index: int, tick: int) -> int | None:
        """The tick of the newest map summary robot ``robot_index`` published that tick ``tick``
        may use (lockstep: at least MAP_LAG_TICKS old), None: none yet."""
        last = tick - MAP_LAG_TICKS
        if not self.sc.agent.alignment.enabled or last < 0:
            return None
        d = self._period_of(robot_index, last)
        while d > -self.map_every:
            t = self._map_tick_of_period(robot_index, d)
            if t is not None and t <= last:
                return t
            d -= self.map_every
        return None

    def _peer_map(self, rid: str, tick: int) -> tuple[int, CellMap] | None:
        maps = self.peer_maps.get(rid, [])
        if not self.lockstep:
            return maps[-1] if maps else None
        want = self._map_tick_for(_robot_index(rid), tick)
        return next(((t, m) for t, m in maps if t == want), None)

    def _align_all(self, fixes: dict[str, RelativeFix], changed: set[str] | None, gossip: dict[str, Gossip],
                   tick: int) -> dict[str, RelativeFix]:
        """Each ``fix`` times the maps' evidence about the peer's frame offset (its start in this
        robot's frame): Eq. 11's offset is ``p - R p_j``; the offset's posterior moves the fix. At
        most ALIGN_PER_S grids are redrawn a second (none yet first, then the oldest); a grid
        drawn from older maps keeps serving while it covers the Eq. 11 mean, else the fix stands.
        ``changed``: the peers whose fix is new since the last call (None: any may be). With
        ``incremental`` only they and the peers with a new map are looked at; the others keep
        their result, and those waiting for a redraw their place in the queue (every input of
        theirs is the same, so a full pass would give the same)."""
        if self.own_map is None:
            return fixes
        out, wait = self._align_out, self._align_wait
        if not self.incremental or changed is None or self._align_own_tick != self.own_map_tick:
            out.clear()
            wait.clear()
            looked: Iterable[str] = fixes
        else:
            for rid in [r for r in out if r not in fixes]:
                del out[rid]
                wait.pop(rid, None)
            looked = sorted((changed | self._maps_new) & fixes.keys(), key=_robot_index)
        self._align_own_tick = self.own_map_tick
        self._maps_new.clear()
        # plain floats, since this runs for every peer whose gossip is new (arrays only where a
        # grid is redrawn)
        todo: dict[str, _AlignTodo] = {}
        stale: list[tuple[int, int, str]] = []
        heading = self.heading.mean
        for rid in looked:
            wait.pop(rid, None)
            fix = out[rid] = fixes[rid]
            peer = self._peer_map(rid, tick)
            if peer is None:
                continue
            hit, memo = self._aligned.get(rid), self._align_memo.get(rid)
            if (memo is not None and memo[0] is fix and hit is not None and memo[1] is hit
                    and (hit.peer_map_tick, hit.own_map_tick) == (peer[0], self.own_map_tick)):
                out[rid] = memo[2]  # the same fix on the same grid
                continue
            g = gossip[rid]
            phi = g.frame_heading - heading
            co, si = math.cos(phi), math.sin(phi)
            pj = (co * g.pose.x - si * g.pose.y, si * g.pose.x + co * g.pose.y)
            mean = (fix.position[0] - pj[0], fix.position[1] - pj[1])
            todo[rid] = (phi, pj, mean, peer)
            if hit is None or (hit.peer_map_tick, hit.own_map_tick) != (peer[0], self.own_map_tick) or (
                    hit.grid is not None and not hit.grid.covers(mean)):
                stale.append((-1 if hit is None else hit.tick, _robot_index(rid), rid))
        tokens = self._align_bucket.refill(tick)
        if int(tokens) >= 1:  # a redraw is due: the waiting ones queue as they were
            for rid, (entry, queued, _) in wait.items():
                todo[rid] = entry
                stale.append(queued)
        stale.sort()
        redraw = min(len(stale), int(tokens))
        self._align_bucket.left -= redraw
        for _, _, rid in stale[:redraw]:
            phi, _, mean, (peer_tick, cm) = todo[rid]
            grid = alignment(self.own_map, cm, np.array(mean), np.array(fixes[rid].cov), rot(phi))
            self._aligned[rid] = Aligned(peer_tick, self.own_map_tick, grid, tick)
        waiting = {rid for _, _, rid in stale[redraw:]}
        for rid, entry in todo.items():
            if rid in waiting and rid in wait:
                continue  # still waiting, as before: the same result
            hit = self._aligned.get(rid)
            if hit is not None and hit.grid is not None and hit.grid.covers(entry[2]):
                post = self._offset_posterior(rid, hit.grid, entry[2], fixes[rid].cov)
                out[rid] = aligned_fix(hit.grid, fixes[rid], np.array(entry[1]), post)
            if hit is not None and rid not in waiting:
                self._align_memo[rid] = (fixes[rid], hit, out[rid])
                wait.pop(rid, None)
            else:  # a grid still to redraw: in the queue until it is
                wait[rid] = (entry, (-1 if hit is None else hit.tick, _robot_index(rid), rid), out[rid])
        return out

    def _offset_posterior(self, rid: str, grid: Alignment, mean: tuple[float, float],
                          cov: tuple[tuple[float, float], tuple[float, float]]) -> tuple[np.ndarray, np.ndarray]:
        """``grid.posterior(mean, cov)``, remembered per peer: the Eq. 11 offset changes only when
        an AP estimate does, not with every step of the peer."""
        key = tuple(round(v, OFFSET_KEY_DECIMALS) for v in (*mean, *cov[0], *cov[1]))
        hit = self._offset_post.get(rid)
        if hit is None or hit[0] is not grid or hit[1] != key:
            hit = self._offset_post[rid] = (grid, key, grid.posterior(np.array(mean), np.array(cov)))
        return hit[2]

    # ---------------------------------------------------------------- peers
    def on_gossip(self, g: Gossip) -> bool:
        """Keep the newest gossip per peer by ``seq``; duplicates and old ones are ignored."""
        if g.robot == self.robot:
            return False
        peer = self.peers.setdefault(g.robot, PeerState())
        peer.alive = True
        if peer.latest is not None and g.seq <= peer.latest.seq:
            self.ignored += 1
            return False
        if peer.latest is not None and g.tick < peer.latest.tick:
            # a fresh seq on an older tick: a replay (a restarted agent resumes above both)
            self.trust.fail(g.robot, "replay", f"seq {g.seq} for tick {g.tick} after tick {peer.latest.tick}")
            return False
        peer.latest = g
        peer.by_tick[g.tick] = g
        if len(peer.by_tick) > HISTORY_TICKS:
            for t in sorted(peer.by_tick)[: len(peer.by_tick) - HISTORY_TICKS]:
                del peer.by_tick[t]
        return True

    def set_alive(self, robot: str, alive: bool) -> None:
        if robot != self.robot:
            self.peers.setdefault(robot, PeerState()).alive = alive

    def waiting_for(self, tick: int, expected: set[str] | None = None) -> set[str]:
        """Live peers (or the ``expected`` ones) whose gossip for ``tick`` has not arrived."""
        names = set(expected or ()) | {r for r, p in self.peers.items() if p.alive}
        names.discard(self.robot)
        out = set()
        for r in names:
            if r in self.peers and not self.peers[r].alive:
                continue
            # the fault model says which gossip r sends at this tick (none: do not wait for it)
            made = gossip_at(self.sc, _robot_index(r), tick)
            if made is not None and not (r in self.peers and made in self.peers[r].by_tick):
                out.add(r)
            mt = self._map_tick_for(_robot_index(r), tick)
            # the map summary this tick aligns with (not one published before this process began
            # to listen: a restarted agent goes on without it)
            if mt is not None and mt >= self.first_tick and not any(t == mt for t, _ in self.peer_maps.get(r, [])):
                out.add(r)
        return out

    def _gossip_for(self, tick: int) -> dict[str, Gossip]:
        """Each peer's gossip for ``tick`` (:meth:`_peer_gossip`), in robot order. Real time reads
        each peer's newest inline: 49 method calls a tick at 50 robots were a tenth of finish."""
        peers = self.peers
        if self.lockstep:
            return {rid: g for rid in self._peer_order if (g := self._peer_gossip(tick, peers[rid])) is not None}
        out: dict[str, Gossip] = {}
        for rid in self._peer_order:
            p = peers[rid]
            g = p.latest
            if g is None or g.tick > tick:
                g = self._peer_gossip(tick, p)
                if g is None:
                    continue
            out[rid] = g
        return out

    def _peer_gossip(self, tick: int, peer: PeerState) -> Gossip | None:
        if self.lockstep and tick in peer.by_tick:
            return peer.by_tick[tick]
        if peer.latest is not None and peer.latest.tick <= tick:
            return peer.latest  # real time: the newest (gossip arrives in tick order)
        older = [t for t in peer.by_tick if t <= tick]
        return peer.by_tick[max(older)] if older else None

    # ---------------------------------------------------------------- output
    def finish(self, tick: int) -> tuple[Estimate, Cmd]:
        """Relative positions of every peer (Eq. 11), the estimate and the motion command."""
        if self._result is not None:
            return self._result
        me = FrameView({a: ((f.x, f.y), f.cov2) for a, f in self.fixes.items() if f.ready},
                       self.pose[:2], self.heading.mean, self.heading.var)
        if len(self._peer_order) != len(self.peers):
            self._peer_order = sorted(self.peers, key=_robot_index)
        gossip = self._gossip_for(tick)
        fixes, changed = self._eq11(me, gossip)
        fixes = self._align_all(fixes, changed, gossip, tick)
        self._judge_ap_claims(gossip, tick)
        neighbors = self._neighbors(fixes, gossip, tick)
        linear, angular = self._behave(neighbors)
        cycle_ms = (self.clock() - self._t_sense) * 1e3
        est = Estimate(v=1, robot=self.robot, tick=tick, ap=self._ap_dict(), neighbors=neighbors,
                       timing=Timing(hgp_ms=self._hgp_ms, cycle_ms=max(cycle_ms, 0.0)),
                       samples=self.estimator.samples)
        cmd = Cmd(v=1, robot=self.robot, tick=tick, linear=linear, angular=angular)
        self._result = (est, cmd)
        return self._result

    def _eq11(self, me: FrameView, gossip: dict[str, Gossip]) -> tuple[dict[str, RelativeFix], set[str] | None]:
        """Eq. 11 for every peer, computed again only for the peers whose gossip is new (in real
        time at large N a peer gossips every k-th tick) unless this robot's own AP fixes or
        heading changed: the same inputs give the same fix. Returns the fixes (kept between
        calls: read them only) and the peers whose fix is new (None: every peer's may be)."""
        if not me.ap:
            self._eq11_memo, self._eq11_out = ((), (), {}), {}
            return self._eq11_out, None
        fixes = tuple(self.fixes.values())
        head: tuple[float, ...] = (self.heading.mean, self.heading.var)
        memo_fixes, memo_head, memo = self._eq11_memo
        out = self._eq11_out
        changed: set[str] | None
        if not _same_heading(head, memo_head) or len(fixes) != len(memo_fixes) or any(
                a is not b for a, b in zip(fixes, memo_fixes, strict=True)):
            memo, changed = {}, None
            out.clear()
        else:
            head = memo_head  # the heading the memo's fixes were computed with
            changed = set()
        new = {rid: g for rid, g in gossip.items() if memo.get(rid) is not g}
        if new:
            views = {rid: FrameView({a: ((e.x, e.y), e.cov_matrix()) for a, e in g.ap.items()},
                                    (g.pose.x, g.pose.y), g.frame_heading) for rid, g in new.items()}
            got = locate_neighbors(me, views)
            memo.update(new)
            for rid in new:
                if (fix := got.get(rid)) is None:  # no AP in common
                    out.pop(rid, None)
                else:
                    out[rid] = fix
            if changed is not None:
                changed |= new.keys()
        if len(memo) > len(gossip):  # a peer without gossip for this tick (lockstep, after a restart)
            memo = {rid: m for rid, m in memo.items() if rid in gossip}
            for rid in [r for r in out if r not in gossip]:
                del out[rid]
            changed = None
        self._eq11_memo = (fixes, head, memo)
        return out, changed

    def judge_turn(self, tick: int) -> bool:
        """Real time: whether this robot takes its turn at the AP-claim check at ``tick`` (and
        takes it): once a window of ``_judge_every`` ticks, the windows staggered by robot index
        as gossip is. On the same tick, 50 agents spent their map-posterior budgets together and
        held every cycle back (cycle p90 55-80 ms on ticks 30, 40, ..., 70; 1-10 ms between)."""
        every = self._judge_every
        if (tick + self.index) // every <= (self._judge_tick + self.index) // every:
            return False
        self._judge_tick = tick
        return True

    def _judge_ap_claims(self, gossip: dict[str, Gossip], tick: int) -> None:
        """Each robot's AP claims against its own map summary, once per new map (robust fusion):
        by the misfit of its cells about the law from the claim (confident claims only) and by the
        claim's chi-square against the posterior its map implies (every claim), each against the
        median robot's. A peer failing either at most of the APs judged fails the check (real
        radio breaks the law near one AP or another for everybody; a liar's claims fail at every
        AP it shifts)."""
        if not self.lockstep and not self.judge_turn(tick):
            return  # judged a moment ago: what is new waits for the next turn
        if self.incremental:  # the key below moves only with a new map summary or peer
            version = (self._map_version, len(gossip), self.own_map_tick)
            if version == self._judge_version:
                return
            self._judge_version = version
        maps = {rid: pm for rid in gossip if (pm := self._peer_map(rid, tick)) is not None}
        key = tuple(sorted((rid, t) for rid, (t, _) in maps.items()))
        if not maps or key == self._judged or self.own_map is None:
            return
        self._judged = key
        judged: Counter[str] = Counter()
        failed: dict[str, list[str]] = {}
        heads = {rid: gossip[rid].frame_heading for rid in maps} | {self.robot: self.heading.mean}
        for ap in self.estimator.ap_ids:
            f = self.fixes.get(ap)
            if f is None or not f.ready:
                continue
            eta = float((f.posterior.own_beta if f.posterior is not None else BASE_PRIOR).mean[1])
            # only confident claims are judged: a robot that says it does not know is not lying
            claims = {self.robot: (self.own_map, np.array([f.x, f.y]))} if f.var <= CLAIM_MAX_VAR else {}
            claims |= {rid: (cm, np.array([e.x, e.y])) for rid, (_, cm) in maps.items()
                       if (e := gossip[rid].ap.get(ap)) is not None and e.var <= CLAIM_MAX_VAR}
            misfits = {rid: v for rid, (cm, at) in claims.items()
                       if ap in cm.aps and (v := self._misfit(rid, ap, cm, at, eta)) is not None}
            # every claim, confident or not, with its own covariance, against the posterior its
            # own map implies
            every: dict[str, tuple[CellMap, np.ndarray, Cov2]] = {
                rid: (cm, np.array([e.x, e.y]), e.cov_matrix()) for rid, (_, cm) in maps.items()
                if (e := gossip[rid].ap.get(ap)) is not None}
            every[self.robot] = (self.own_map, np.array([f.x, f.y]), f.cov2)
            chi2 = {rid: v for rid, (cm, at, cov) in every.items()
                    if ap in cm.aps and (v := self._claim_chi2(rid, ap, cm, at, cov, heads[rid])) is not None}
            verdicts = [(vals, out, unit) for vals, out, unit, least in
                        ((misfits, misfit_outliers(misfits), "dB", MIN_JUDGED),
                         (chi2, claim_outliers(chi2), "chi-square", CLAIM_MIN_JUDGED)) if len(vals) >= least]
            judged.update(set().union(*(vals.keys() for vals, _, _ in verdicts)))  # one count per AP judged
            here: dict[str, list[str]] = {}
            for vals, out, unit in verdicts:
                med = float(np.median(list(vals.values())))
                for rid, v in out.items():
                    here.setdefault(rid, []).append(f"{v:.1f} {unit} (median robot {med:.1f})")
            for rid, why in here.items():
                failed.setdefault(rid, []).append(f"{ap} {', '.join(why)}")
        for rid, why in failed.items():
            # one failure per map summary of the peer: judged again (a new map of someone else's
            # changes the median), the same map and claim are not new evidence
            if rid != self.robot and len(why) > judged[rid] / 2 and self._claim_failed_on.get(rid) != maps[rid][0]:
                self._claim_failed_on[rid] = maps[rid][0]
                self.trust.fail(rid, "ap_claim", f"AP estimates off its own map at {len(why)} of "
                                f"{judged[rid]} APs: {'; '.join(why[:3])}")

    def _map_post(self, rid: str, ap: str, cm: CellMap, heading: float) -> Gaussian2 | None:
        """:func:`map_posterior` of robot ``rid``'s map for ``ap`` in its frame (``heading``: its
        frame's), remembered per (robot, AP) while the map and the heading are the same."""
        hit = self._map_posts.get((rid, ap))
        if hit is None or hit[0] is not cm or hit[1] != heading:
            if not self.lockstep and self._map_post_bucket.refill(self.tick) <= 0.0:
                return None if hit is None else hit[2]  # an older map's posterior: honest, if less sharp
            t0 = self.clock()
            k = cm.aps.index(ap)
            box = arena_prior(np.array(self.estimator.cfg.box_half), heading, np.vstack([np.zeros((1, 2)), cm.P]))
            hit = self._map_posts[(rid, ap)] = (cm, heading, map_posterior(cm.P, cm.M[:, k], cm.N[:, k], box))
            self._map_post_bucket.left -= self.clock() - t0
        return hit[2]

    def _claim_chi2(self, rid: str, ap: str, cm: CellMap, at: np.ndarray, cov: Cov2, heading: float) -> float | None:
        """:func:`claim_chi2` of a claim (``cov``: its covariance) against the posterior of its own map."""
        post = self._map_post(rid, ap, cm, heading)
        return None if post is None else claim_chi2(post, at, cov)

    def _misfit(self, rid: str, ap: str, cm: CellMap, at: np.ndarray, eta: float) -> float | None:
        """:func:`map_misfit`, remembered per (robot, AP) while the map, the claim and ``eta`` are
        the same: at 50 robots some map is new almost every tick, and each judgement asks again for
        every robot's claims."""
        key = (float(at[0]), float(at[1]), round(eta, MISFIT_ETA_DECIMALS))
        hit = self._misfits.get((rid, ap))
        if hit is None or hit[0] != key or hit[1] is not cm:
            k = cm.aps.index(ap)
            hit = self._misfits[(rid, ap)] = (key, cm, map_misfit(cm.P, cm.M[:, k], cm.N[:, k], at, eta))
        return hit[2]

    def _neighbors(self, fixes: dict[str, RelativeFix], gossip: dict[str, Gossip], tick: int) -> dict[str, Neighbor]:
        """Every peer's relative position as sent, in one loop (49 of them every tick at 50
        robots): its covariance widened for the ticks since its pose was sent (it may have moved
        up to ``age * max_speed * dt`` in any direction: a uniform disc of that radius, r^2 / 4 per
        axis), then, for a peer named for an AP claim its own map contradicts, by the arena (it
        may be anywhere). Eq. 11 of validated, finite inputs is finite; a non-finite fix is
        dropped here rather than sent. Rounded for the wire (:func:`_wire_fix`, once per fix; the
        widening adds whole square micrometres): the logger writes 2,450 of them a tick at 50
        robots, and formatting 17-digit floats was a third of a core (RESULTS 0, session 29)."""
        step = self.sc.robots.max_speed * self.sc.dt
        anywhere = {rid for rid in self.trust.suspects if self.trust.named(rid, "ap_claim")}
        wire, widen = self._neighbor_wire, self._widen_um2
        out = {}
        for rid in sorted(fixes):
            f = fixes[rid]
            if not f.finite:
                continue
            hit = wire.get(rid)
            if hit is None or hit[0] is not f:
                hit = wire[rid] = _wire_fix(f)
            _, x, y, kxx, xy, kyy = hit
            age = max(tick - gossip[rid].tick, 0)
            k = widen.get(age)
            if k is None:
                k = widen[age] = math.ceil((age * step) ** 2 / 4.0 * UM2)
            if rid in anywhere:
                k += math.ceil(self.suspect_var * UM2)
            out[rid] = Neighbor(x=x, y=y, cov=(((kxx + k) / UM2, xy), (xy, (kyy + k) / UM2)), age_ticks=age)
        return out

    def _behave(self, neighbors: dict[str, Neighbor]) -> tuple[float, float]:
        behavior = self.sc.agent.behavior
        if behavior == "recorded":
            return 0.0, 0.0  # a played recording: the robot went where it went
        if behavior == "source_seek":
            fix = next((f for f in self.fixes.values() if f.ready), None)
            ap = (fix.x, fix.y, fix.var) if fix else None
            self.walk, lin, ang = source_seek(self.walk, self.pose, self.motion_rng, self.limits, ap)
        elif behavior == "explore" or (behavior == "rendezvous"
                                       and self.estimator.samples < RENDEZVOUS_EXPLORE_SAMPLES):
            # rendezvous explores first: Eq. 11 from a few dozen samples is metres off, and robots
            # that drive toward such estimates meet in the wrong place and stop there
            lin, ang = self._explore()
        elif behavior == "rendezvous":
            # neighbours relative to this robot (estimates are in its own frame, as its pose)
            rel = [(n.x - self.pose[0], n.y - self.pose[1], np.array(n.cov)) for n in neighbors.values()]
            if self.tick < self._detour_until or (rel and meeting(rel) == "unsure"):
                # the others seem near, but who knows (or the way is blocked): sharpen the estimates
                self._held = False
                lin, ang = self._explore()
            else:
                self.walk, lin, ang = rendezvous(self.walk, self.pose, self.motion_rng, self.limits, rel)
                self._held &= self.walk.converged
                if not self._held and self._pushing_in_vain(lin):
                    # met, closing in, and a neighbour stands on the meeting point: this is as close
                    # as it gets, so stand still (a detour here drove corner seed 1's met robots
                    # 0.5 m apart again); not met: the way is blocked, explore around it
                    if self.walk.converged:
                        self._held = True
                    else:
                        self._detour_until = self.tick + DETOUR_TICKS
                if self._held:
                    lin, ang = 0.0, 0.0
        else:
            self.walk, lin, ang = random_walk(self.walk, self.pose, self.motion_rng, self.limits)
        return lin, ang

    def _pushing_in_vain(self, lin: float) -> bool:
        """Whether the robot has driven forward for STALL_TICKS without moving STALL_MOVE_M (a
        wall, the arena's border or another robot in the way: two rendezvous robots heading for
        each other's estimates pushed against each other for 400 ticks); if so, its heading from
        here is remembered as blocked for the explore planner."""
        if lin <= 0.0:
            self._push = None
            return False
        x, y = self.pose[0], self.pose[1]
        if self._push is None or math.hypot(x - self._push[0], y - self._push[1]) > STALL_MOVE_M:
            self._push = (x, y, 0)
            return False
        self._push = (self._push[0], self._push[1], self._push[2] + 1)
        if self._push[2] <= STALL_TICKS:
            return False
        self._push = None
        self._blocked.append((x, y, self.pose[2]))
        return True

    def _belief(self) -> Belief | None:
        """The least-known AP's posterior, for the explore planner (None before the first fit)."""
        fits = [(f.var, a, f, f.posterior) for a, f in self.fixes.items() if f.ready and f.posterior is not None]
        if not fits:
            return None
        _, ap, f, post = max(fits, key=lambda v: (v[0], v[1]))
        h = self.estimator.hyper[ap]  # a fix with a posterior comes from a fit with these
        return Belief(np.array([f.x, f.y]), f.cov2, float(post.beta.mean[1]),
                      float(h.signal_var + h.noise_var))

    def _explore(self) -> tuple[float, float]:
        """Follow the planned goal; ask the worker for a new one when wanted (random walk until
        the first fit). Lockstep takes a plan exactly ``EXPLORE_LAG_TICKS`` after asking."""
        planned = None
        if self._plan is not None:
            asked, job = self._plan
            if (self.tick >= asked + EXPLORE_LAG_TICKS) if self.lockstep else job.done():
                planned = job.result()
                self._plan = None
        belief = self._belief()
        if belief is None:
            self.walk, lin, ang = random_walk(self.walk, self.pose, self.motion_rng, self.limits)
        else:
            self.walk, lin, ang, want = explore(self.walk, self.pose, self.limits, planned)
            if want and self._plan is None and planned is None:
                step = self.sc.robots.max_speed * self.sc.dt
                self._plan = (self.tick, self.estimator.run_async(plan_goal, self.pose, belief, step,
                                                                  tuple(self._blocked)))
        self._pushing_in_vain(lin)  # a way driven without moving is left out of the next plans
        return lin, ang

    def close(self) -> None:
        self.estimator.close()


def _same_heading(a: tuple[float, ...], b: tuple[float, ...]) -> bool:
    """Frame headings (mean, variance) equal for Eq. 11: a running circular mean changes in its
    last bits with every reading, which would recompute every peer's fix every tick."""
    return len(a) == len(b) == 2 and abs(a[0] - b[0]) <= HEADING_TOL_RAD and (
        abs(a[1] - b[1]) <= HEADING_VAR_TOL_REL * max(a[1], b[1]) + HEADING_VAR_TOL_ABS)


def _robot_index(rid: str) -> int:
    return int(rid[1:])


def _wire_fix(f: RelativeFix) -> tuple[RelativeFix, float, float, int, float, int]:
    """A fix's position to 0.1 mm and its covariance in square micrometres for the wire (short
    decimals): the variances rounded up (as integers, so the age's widening adds exactly), the
    covariance toward zero, so a PSD matrix stays PSD. Integer arithmetic: ``round(v, n)`` costs
    ten times as much, and an agent makes a dozen of these a tick."""
    (x, y), ((cxx, cxy), (_, cyy)) = f.position, f.cov
    return (f, round(x * WIRE_PER_M) / WIRE_PER_M, round(y * WIRE_PER_M) / WIRE_PER_M,
            math.ceil(cxx * UM2), int(cxy * UM2) / UM2, math.ceil(cyy * UM2))


def _sig(v: float) -> float:
    return float(f"{v:.4g}")


def _psd_round(c: tuple[float, float, float]) -> tuple[float, float, float]:
    """4 significant digits, the off-diagonal shrunk until the rounded matrix is still PSD
    (a receiver rejects anything else)."""
    xx, yy = _sig(c[0]), _sig(c[2])
    xy = c[1]
    for _ in range(PSD_ROUND_TRIES):
        xy = _sig(xy * (1.0 - 1e-3))
        if xx * yy - xy * xy > 0:
            break
        xy *= 0.99
    else:
        xy = 0.0
    return xx, xy, yy
