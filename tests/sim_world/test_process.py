"""``swarm world`` as a real OS process, driven by a test client over a real zenoh session on loopback.

The client plays the agents: it declares their liveliness tokens, subscribes to ``NS/world/**``,
checks every message against SPEC section 4, and sends commands (good and hostile) itself, so the
lockstep rules are observed from outside: the world waits for every live agent, a silent one costs
exactly one deadline miss, a dead one is not waited for, and every bad command is counted.
"""

from __future__ import annotations

import contextlib
import json
import math
import queue
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from swarm.keys import KeySpace
from swarm.messages import Cmd, Sense, Truth, decode, encode
from swarm.proc import Liveliness
from swarm.transport import Endpoints, declare_pub, free_tcp_locator, open_session
from tests.conftest import SCENARIOS

pytestmark = pytest.mark.integration
NAME = "paper-3robots"
KEYS = KeySpace(NAME)


class WorldClient:
    """Subscribes to everything the world publishes; plays agents r0 and r1."""

    def __init__(self, session: zenoh.Session) -> None:
        self.session = session
        self.q: queue.Queue[tuple[str, bytes, str]] = queue.Queue()
        self.sub = session.declare_subscriber(KEYS.world_all, self._on)
        self.tokens = {r: session.liveliness().declare_token(KEYS.alive("agent", r)) for r in ("r0", "r1")}
        self.pubs = {r: declare_pub(session, KEYS.cmd(r)) for r in ("r0", "r1", "r9")}
        self.seen: dict[int, dict[str, object]] = {}

    def _on(self, sample: zenoh.Sample) -> None:
        self.q.put((str(sample.key_expr), sample.payload.to_bytes(), str(sample.encoding)))

    def _ingest(self, key: str, payload: bytes, encoding: str) -> None:
        assert encoding.startswith("application/json"), encoding
        if key == KEYS.truth:
            t = decode(payload, Truth)
            self.seen.setdefault(t.tick, {})["truth"] = t
        else:
            robot = KEYS.robot_of(key, "sense")
            s = decode(payload, Sense)
            assert s.robot == robot, (key, s.robot)
            self.seen.setdefault(s.tick, {})[robot] = s

    def wait_tick(self, tick: int, timeout: float = 60.0) -> dict[str, object]:
        """Block until truth and both senses of ``tick`` arrived; return them."""
        end = time.monotonic() + timeout
        while not {"truth", "r0", "r1"} <= set(self.seen.get(tick, {})):
            left = end - time.monotonic()
            assert left > 0, f"tick {tick} incomplete after {timeout} s: {sorted(self.seen.get(tick, {}))}"
            try:
                self._ingest(*self.q.get(timeout=min(left, 0.2)))
            except queue.Empty:
                pass
        return self.seen[tick]

    def quiet_for(self, seconds: float) -> set[int]:
        """Ingest for ``seconds``; return the ticks seen meanwhile."""
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            try:
                self._ingest(*self.q.get(timeout=left))
            except queue.Empty:
                break
        return set(self.seen)

    def cmd(self, robot: str, tick: int, linear: float = 0.1, angular: float = 0.5) -> None:
        self.pubs[robot].put(encode(Cmd(v=1, robot=robot, tick=tick, linear=linear, angular=angular)))

    def raw(self, robot: str, payload: bytes) -> None:
        self.pubs[robot].put(payload)


@contextlib.contextmanager
def _world(tmp: Path, loc: str, *sets: str, deadline: float = 3.0) -> Iterator[subprocess.Popen[str]]:
    """``swarm world`` on ``loc`` as a child process, killed and reaped whatever the test does."""
    args = [sys.executable, "-m", "swarm.cli", "world", str(SCENARIOS / "paper_3robots.yaml"),
            "--listen", loc, "--deadline", str(deadline), "--stats", str(tmp / "world.stats.json"),
            "--log", str(tmp / "world.log"), "--set", "robots.count=2", "--set", "metrics.warmup_ticks=1"]
    for s in sets:
        args += ["--set", s]
    proc = subprocess.Popen(args, text=True)
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait()


def _client_endpoints(loc: str) -> Endpoints:
    return Endpoints(mode="peer", listen=(), connect=(loc,), multicast=False)


def _in_start_frame(t0: Truth, t: Truth, robot: str) -> tuple[float, float, float]:
    p0, p = t0.robots[robot], t.robots[robot]
    c, s = math.cos(-p0.theta), math.sin(-p0.theta)
    dx, dy = p.x - p0.x, p.y - p0.y
    return c * dx - s * dy, s * dx + c * dy, math.remainder(p.theta - p0.theta, math.tau)


def test_world_lockstep_over_loopback(tmp_path: Path) -> None:
    loc = free_tcp_locator()
    with _world(tmp_path, loc, "ticks=5") as proc:
        with open_session(_client_endpoints(loc)) as session:
            c = WorldClient(session)
            t0 = c.wait_tick(0)
            truth0 = t0["truth"]
            assert isinstance(truth0, Truth)
            assert set(truth0.robots) == {"r0", "r1"} and truth0.t == 0.0
            assert (truth0.access_points["ap0"].x, truth0.access_points["ap0"].y) == (0.0, 0.0)
            for r in ("r0", "r1"):
                s = t0[r]
                assert isinstance(s, Sense)
                assert (s.odom.x, s.odom.y, s.odom.theta) == (0.0, 0.0, 0.0)  # origin of its own frame
                assert -120.0 < s.rssi["ap0"] < 0.0
                assert s.compass == pytest.approx(truth0.robots[r].theta)  # compass_std 0

            # six hostile or broken commands, each rejected and counted exactly once
            c.raw("r0", b"{not json")
            c.raw("r0", b'{"v":1,"robot":"r0","tick":0,"linear":NaN,"angular":0.0}')
            c.raw("r0", encode(Cmd(v=1, robot="r1", tick=0, linear=0.1, angular=0.0)))  # body names another robot
            c.cmd("r9", 0)  # no such robot in this run
            c.cmd("r0", 3)  # a tick from the future
            c.cmd("r0", 0, linear=100.0)  # absurd: 500x the speed limit
            c.cmd("r0", 0, linear=0.2, angular=0.0)
            # r1 is alive and has not answered: tick 1 must not come
            assert 1 not in c.quiet_for(1.0)
            c.cmd("r1", 0, linear=1.5, angular=-20.0)  # beyond the limits but not absurd: clamped
            t1 = c.wait_tick(1, timeout=30)
            truth1 = t1["truth"]
            assert isinstance(truth1, Truth)
            for r in ("r0", "r1"):
                s1 = t1[r]
                assert isinstance(s1, Sense)
                expect = _in_start_frame(truth0, truth1, r)  # odometry = truth in the start frame (no drift)
                assert (s1.odom.x, s1.odom.y, s1.odom.theta) == pytest.approx(expect, abs=1e-9)
            moved = {r: math.hypot(t1[r].odom.x, t1[r].odom.y) for r in ("r0", "r1")}  # type: ignore[union-attr]
            assert 0.0 < moved["r0"] <= 0.2 * 0.033 + 1e-12
            assert moved["r1"] <= 0.2 * 0.033 + 1e-12  # clamped to max_speed
            assert abs(t1["r1"].odom.theta) <= 3.7 * 0.033  # type: ignore[union-attr]

            # tick 1: r1 stays silent -> one deadline miss, then the world moves on
            c.cmd("r0", 1)
            c.wait_tick(2, timeout=30)
            # tick 2: r1's token goes away -> the world waits only for r0; a stale re-send is a duplicate
            c.tokens["r1"].undeclare()
            time.sleep(0.3)
            c.cmd("r0", 0)
            c.cmd("r0", 2)
            c.wait_tick(3, timeout=30)
            c.cmd("r0", 3)
            c.wait_tick(4, timeout=30)
            c.cmd("r0", 4)
            assert proc.wait(timeout=30) == 0
            stats = json.loads((tmp_path / "world.stats.json").read_text())
            assert stats["ticks_completed"] == 5
            assert stats["rejected"] == 6, stats
            assert stats["deadline_misses"] == 1, stats
            assert stats["duplicates"] == 1, stats
            assert stats["sent"] == 5 * 3 + 1  # truth and two senses a tick, then the end mark
            assert sorted(c.seen) == [0, 1, 2, 3, 4]


def test_world_stops_cleanly_on_sigterm(tmp_path: Path) -> None:
    loc = free_tcp_locator()
    with _world(tmp_path, loc, "ticks=100") as proc:
        with open_session(_client_endpoints(loc)) as session:
            c = WorldClient(session)
            c.wait_tick(0)
            c.cmd("r0", 0)
            c.cmd("r1", 0)
            c.wait_tick(1, timeout=30)
            proc.send_signal(signal.SIGTERM)
            assert proc.wait(timeout=5) == 130  # interrupted before the last tick
            stats = json.loads((tmp_path / "world.stats.json").read_text())
            assert 1 <= stats["ticks_completed"] < 100


def test_world_stops_on_sigterm_while_waiting_for_agents(tmp_path: Path) -> None:
    """No agent ever appears: SIGTERM still ends the world promptly, with zero ticks done."""
    loc = free_tcp_locator()
    with _world(tmp_path, loc, "ticks=5") as proc, open_session(_client_endpoints(loc)) as session:
        # its token is declared once its signal handlers are in place, before it waits for agents
        alive = Liveliness(session, KEYS)
        t0 = time.monotonic()
        while "w0" not in alive.alive("world") and time.monotonic() - t0 < 60:
            time.sleep(0.05)
        assert "w0" in alive.alive("world")
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=5) == 130
        assert json.loads((tmp_path / "world.stats.json").read_text())["ticks_completed"] == 0
