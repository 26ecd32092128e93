"""``--sense ros2``'s feed: ROS 2 samples become senses; bad ones are dropped and counted."""

from __future__ import annotations

import json
from collections.abc import Iterator

import pytest
import zenoh

from swarm.ros2 import wire
from swarm.ros2.feed import SenseFeed
from swarm.ros2.node import Ros2Node
from swarm.scenario import Scenario, load_scenario
from swarm.transport import free_tcp_locator
from tests.conftest import SCENARIOS
from tests.procs import wait_until
from tests.swarm.ros2.conftest import until_matched

pytestmark = pytest.mark.serial  # real zenoh sessions on loopback ports: not beside other tests

WAIT_S = 30.0


def _conf(key: str, ep: str) -> zenoh.Config:
    c = zenoh.Config()
    c.insert_json5(key, json.dumps([ep]))
    c.insert_json5("scouting/multicast/enabled", "false")
    return c


@pytest.fixture
def pair() -> Iterator[tuple[zenoh.Session, zenoh.Session]]:
    ep = free_tcp_locator()
    with zenoh.open(_conf("listen/endpoints", ep)) as a, zenoh.open(_conf("connect/endpoints", ep)) as b:
        yield a, b


@pytest.fixture
def sc() -> Scenario:
    return load_scenario(SCENARIOS / "three_aps.yaml")


def test_rssi_heard_since_the_last_odometry_joins_its_tick(pair, sc: Scenario) -> None:
    a, b = pair
    feed = SenseFeed(a, sc, "r0", "/r0/odom", "/r0/rssi")
    until_matched(b, wire.topic_key(0, "/r0/odom", wire.ODOMETRY), WAIT_S)
    until_matched(b, wire.topic_key(0, f"/r0/rssi/{sc.access_points[-1].id}", wire.FLOAT32), WAIT_S)
    node = Ros2Node(b, 0, "", "driver")
    aps = [ap.id for ap in sc.access_points]
    t0 = 1_700_000_000 * wire.NS_PER_S  # a robot's wall clock: ticks count from its first stamp
    for k in range(3):
        for v in (-50.0 - k, -52.0 - k):
            node.publish(f"/r0/rssi/{aps[0]}", wire.FLOAT32, wire.float32(v))
        if k != 1:
            node.publish(f"/r0/rssi/{aps[1]}", wire.FLOAT32, wire.float32(-60.0))
        stamp = t0 + wire.stamp_ns_of(k * 2 * sc.dt)  # every other tick
        node.publish("/r0/odom", wire.ODOMETRY, wire.odometry(stamp, "r0", 0.5 * k, 0.0, 0.25))
    wait_until(lambda: feed.pending == 3, "three senses", WAIT_S)
    got = feed.take(None)
    assert [s.tick for s in got] == [0, 2, 4]
    assert [s.rssi for s in got] == [{aps[0]: -51.0, aps[1]: -60.0}, {aps[0]: -52.0}, {aps[0]: -53.0, aps[1]: -60.0}]
    assert [s.odom.x for s in got] == [0.0, 0.5, 1.0] and got[0].compass == pytest.approx(0.25)
    assert feed.origin_ns == t0
    feed.close()
    node.close()


def test_bad_samples_are_dropped_and_counted(pair, sc: Scenario) -> None:
    a, b = pair
    feed = SenseFeed(a, sc, "r0", "/r0/odom", "/r0/rssi")
    key = wire.topic_key(0, "/r0/odom", wire.ODOMETRY)
    until_matched(b, key, WAIT_S)
    node = Ros2Node(b, 0, "", "driver")
    good = wire.odometry(5 * wire.NS_PER_S, "r0", 0.0, 0.0, 0.0)
    node.publish("/r0/odom", wire.ODOMETRY, good)
    b.put(key, wire.encode(good, wire.ODOMETRY))  # no attachment: rmw_zenoh drops it too
    b.put(key, b"\x00\x01\x00\x00garbage", attachment=wire.attachment(1, 0, wire.gid("x")))
    node.publish("/r0/odom", wire.ODOMETRY, good)  # the same stamp again: not a new tick
    nan = wire.odometry(6 * wire.NS_PER_S, "r0", float("nan"), 0.0, 0.0)
    node.publish("/r0/odom", wire.ODOMETRY, nan)
    wait_until(lambda: feed.received >= 5, "five samples", WAIT_S)
    assert feed.pending == 1
    assert feed.rejected == {wire.ODOMETRY: 2, "late": 1, "sense": 1}
    feed.close()
    node.close()
