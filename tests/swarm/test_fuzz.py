"""Hostile input during a real run: a fuzzer publishes malformed, oversized, stale and forged
payloads into every key of a lockstep run. No process crashes, the rejects are counted, and the
estimates are byte-identical to a clean run's."""

from __future__ import annotations

import json
import math
import random
import subprocess
import threading
import time
from pathlib import Path

import pytest
import zenoh
from msgspec.structs import replace

from swarm.keys import KeySpace
from swarm.messages import Cmd, Pose, Sense, encode
from swarm.transport import Endpoints, make_config
from tests.swarm.conftest import paper_args

pytestmark = pytest.mark.integration
# long enough that the fuzzer's session (opened once the run's endpoint file exists) is sending
# well before the end on a loaded machine: at 60 ticks it once had not sent a single message
TICKS = 150
SETS = [f"ticks={TICKS}", "metrics.warmup_ticks=5"]
# a round of every kind into every key each ROUND_S, the 1 MB one every HUGE_EVERY rounds: hostile
# enough to exercise every check, not a flood that stalls a loaded 2-core machine past the
# agents' 5 s peer deadline (a missed deadline changes the estimates, which this test compares)
ROUND_S = 0.02
HUGE_EVERY = 10
KINDS = ("random", "empty", "huge", "nan", "version", "types", "other_robot", "replay")


def _payloads(rng: random.Random, robot: str, replay: list[bytes]) -> dict[str, bytes]:
    """One of each hostile kind for a key of ``robot``."""
    good = Sense(v=1, robot=robot, tick=0, t=0.0, odom=Pose(x=0.0, y=0.0, theta=0.0), compass=0.0,
                 rssi={"ap0": -40.0})
    body = json.loads(encode(good))
    nan = encode(good).replace(b"-40.0", b"NaN")
    other = encode(replace(good, robot="r9" if robot != "r9" else "r8"))
    wrong_types = json.dumps({**body, "tick": "twelve", "rssi": [1, 2]}).encode()
    return {
        "random": bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 300))),
        "empty": b"",
        "huge": b"{" + b" " * (1024 * 1024) + b"}",
        "nan": nan,
        "version": json.dumps({**body, "v": 2}).encode(),
        "types": wrong_types,
        "other_robot": other,  # a valid body that names another robot than the key does
        "replay": replay[rng.randrange(len(replay))] if replay else encode(
            Cmd(v=1, robot=robot, tick=0, linear=0.0, angular=0.0)),
    }


class Fuzzer(threading.Thread):
    """Publishes every hostile kind into every robot's keys, round after round, until stopped; it
    keeps real gossip it overhears to replay it later (stale sequence numbers)."""

    def __init__(self, endpoint: str, keys: KeySpace, robots: list[str]) -> None:
        super().__init__(daemon=True)
        self.endpoint, self.keys, self.robots = endpoint, keys, robots
        self.stop = threading.Event()
        self.sent: dict[str, int] = dict.fromkeys(KINDS, 0)
        self.replay: list[bytes] = []

    def _keys(self, robot: str) -> list[str]:
        k = self.keys
        return [k.sense(robot), k.cmd(robot), k.gossip(robot), k.estimate(robot), k.truth, k.end]

    def run(self) -> None:
        rng = random.Random(0)
        conf = make_config(Endpoints("peer", (), (self.endpoint,), False))
        with zenoh.open(conf) as session:
            sub = session.declare_subscriber(self.keys.all_gossip,
                                             lambda s: self.replay.append(s.payload.to_bytes()))
            rounds = 0
            while not self.stop.is_set():
                for robot in self.robots:
                    for key in self._keys(robot):
                        for kind, payload in _payloads(rng, robot, self.replay[:-30]).items():
                            if kind == "huge" and rounds % HUGE_EVERY:
                                continue
                            session.put(key, payload)
                            self.sent[kind] += 1
                rounds += 1
                time.sleep(ROUND_S)
            sub.undeclare()


def test_hostile_traffic_changes_nothing(tmp_path: Path) -> None:
    clean, fuzzed = tmp_path / "clean", tmp_path / "fuzzed"
    res = subprocess.run(paper_args(clean, *SETS), capture_output=True, text=True, timeout=400, check=False)
    assert res.returncode == 0, res.stderr
    proc = subprocess.Popen(paper_args(fuzzed, *SETS), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not (fuzzed / "endpoint").exists():
        assert time.monotonic() < deadline and proc.poll() is None
        time.sleep(0.05)
    fuzzer = Fuzzer((fuzzed / "endpoint").read_text().strip(), KeySpace("paper-3robots"), ["r0", "r1", "r2"])
    fuzzer.start()
    try:
        _, err = proc.communicate(timeout=400)
    finally:
        fuzzer.stop.set()
        fuzzer.join(timeout=30)
    assert proc.returncode == 0, err  # no process crashed
    assert all(n > 0 for n in fuzzer.sent.values()), fuzzer.sent
    summary = json.loads((fuzzed / "summary.json").read_text())
    print("fuzz sent", fuzzer.sent, "messages", summary["messages"])
    # estimates are compared byte for byte, which holds only if no tick waited past its deadline
    assert json.loads((clean / "summary.json").read_text())["deadline_misses"] == 0
    assert summary["deadline_misses"] == 0, "a peer deadline passed under the fuzz load: the machine stalled"
    assert summary["messages"]["rejected"] > 100, summary["messages"]
    assert summary["ticks_completed"] == TICKS and math.isfinite(summary["rel_rmse_m"])
    for name in ("estimates.csv", "ap_estimates.csv", "truth.csv", "sense.csv"):
        assert (fuzzed / name).read_bytes() == (clean / name).read_bytes(), name
