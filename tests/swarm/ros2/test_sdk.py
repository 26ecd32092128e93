"""An independent rmw_zenoh implementation in the loop: ``zenoh-ros2-sdk`` (PyPI; its own keys,
attachments, liveliness tokens and type hashes from message definition files) feeds three agents
with a run's ``sense.csv`` and subscribes to their estimates. Message definitions are given as a
local folder (the SDK would fetch them from git otherwise, and this machine has no git remote)."""

from __future__ import annotations

import threading
import types
from collections import defaultdict
from pathlib import Path
from typing import Any

import pytest
import zenoh

from swarm.experiments.offline import simulate
from swarm.ros2 import wire
from swarm.scenario import load_scenario
from swarm.transport import Endpoints, make_config
from tests.procs import start, stop_all, wait_until
from tests.swarm.ros2.conftest import NS2, PAPER, SETS, TICKS, client, read_rows, until_matched, wait_alive

sdk = pytest.importorskip("zenoh_ros2_sdk")
# zenoh-ros2-sdk 0.1.8 maps reliable QoS to blocking congestion control through ``zenoh.qos``, which
# zenoh-python 1.x does not have: its publishers fall back to zenoh's DROP default and lose odometry
# when the test feeds a run faster than a loaded machine forwards it (CI, 2026-12-21). Give it the
# namespace it looks for, so its own mapping (as rmw_zenoh's: reliable -> BLOCK) applies.
if getattr(zenoh, "qos", None) is None:
    zenoh.qos = types.SimpleNamespace(CongestionControl=zenoh.CongestionControl)  # type: ignore[attr-defined]
pytestmark = [pytest.mark.integration, pytest.mark.timeout(600)]
TYPES = (wire.ODOMETRY, wire.POSE_COV, wire.FLOAT32)
SEPARATOR = "=" * 80


def _write_definitions(folder: Path) -> None:
    """``<pkg>/msg/<Name>.msg`` of every type the test needs and their dependencies."""
    for msgtype in TYPES:
        text, _ = wire.STORE.generate_msgdef(msgtype, ros_version=2)
        parts = text.split(f"{SEPARATOR}\n")
        bodies = {msgtype: parts[0]}
        for part in parts[1:]:
            head, _, body = part.partition("\n")
            pkg, name = head.removeprefix("MSG: ").split("/")
            bodies[f"{pkg}/msg/{name}"] = body
        for name, body in bodies.items():
            pkg, _, leaf = name.split("/")
            path = folder / pkg / "msg" / f"{leaf}.msg"
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(body)


class Heard:
    def __init__(self) -> None:
        self.msgs: dict[str, list[Any]] = defaultdict(list)
        self.lock = threading.Lock()

    def on(self, topic: str):
        def cb(msg: Any) -> None:
            with self.lock:
                self.msgs[topic].append(msg)
        return cb


def test_the_sdk_feeds_the_agents_and_hears_their_estimates(router: str, tmp_path: Path) -> None:
    msgdir = tmp_path / "msgs"
    _write_definitions(msgdir)
    sdk.get_registry(str(msgdir))  # the SDK's registry is process-wide: our folder, before any use
    ref = tmp_path / "ref"
    ref.mkdir()
    simulate(load_scenario(PAPER, [s for s in SETS if s != "--set"]), ref)
    host, port = router[4:].rsplit(":", 1)
    kw = {"router_ip": host, "router_port": int(port), "domain_id": 0}
    heard = Heard()
    topics = [f"/{NS2}/r0/ap/ap0", f"/{NS2}/r0/neighbors/r1", f"/{NS2}/r2/neighbors/r0"]
    subs = [sdk.ROS2Subscriber(t, wire.POSE_COV, heard.on(t), **kw) for t in topics]
    robots = ["r0", "r1", "r2"]
    scen = [str(PAPER), *SETS]
    procs = [start(["agent", *scen, "--robot", r, *client(router), "--sense", "ros2", "--heading-topic",
                    f"/{r}/heading"], tmp_path / f"agent-{r}.log") for r in robots]
    plain = zenoh.open(make_config(Endpoints("client", (), (router,), False)))
    pubs: dict[tuple[str, str], Any] = {}
    try:
        for t in topics:  # the SDK's subscriptions reached the router
            until_matched(plain, wire.topic_key(0, t, wire.POSE_COV))
        wait_alive(plain, robots)
        reg = sdk.get_registry()
        T = {n: reg.get_message_class(n) for n in ("std_msgs/msg/Header", "builtin_interfaces/msg/Time",
                                                   "geometry_msgs/msg/PoseWithCovariance", "geometry_msgs/msg/Pose",
                                                   "geometry_msgs/msg/Point", "geometry_msgs/msg/Quaternion",
                                                   "geometry_msgs/msg/TwistWithCovariance", "geometry_msgs/msg/Twist",
                                                   "geometry_msgs/msg/Vector3")}
        import math

        import numpy as np

        def pub(robot: str, topic: str, msgtype: str) -> Any:
            if (robot, topic) not in pubs:
                pubs[(robot, topic)] = sdk.ROS2Publisher(topic, msgtype, node_name=f"{robot}_driver", **kw)
            return pubs[(robot, topic)]

        by_tick: dict[int, dict[str, list[dict[str, str]]]] = defaultdict(lambda: defaultdict(list))
        for row in read_rows(ref / "sense.csv"):
            by_tick[int(row["tick"])][row["robot"]].append(row)
        for r in robots:  # declare every publisher first: each declaration reaches the agents before data
            pub(r, f"/{r}/rssi/ap0", wire.FLOAT32)
            pub(r, f"/{r}/heading", wire.FLOAT32)
            pub(r, f"/{r}/odom", wire.ODOMETRY)
        for p in pubs.values():  # each SDK publisher's zenoh publisher sees its agent's subscription
            assert p.pub.congestion_control == zenoh.CongestionControl.BLOCK  # reliable: nothing dropped
            wait_until(lambda p=p: p.pub.matching_status.matching, "an agent subscribed to every SDK topic")
        for tick in sorted(by_tick):
            for r, rows in sorted(by_tick[tick].items()):
                for row in rows:
                    pub(r, f"/{r}/rssi/{row['ap']}", wire.FLOAT32).publish(data=float(row["rssi"]))
                pub(r, f"/{r}/heading", wire.FLOAT32).publish(data=float(rows[0]["compass"]))
                th = float(rows[0]["odom_theta"])
                sec, nsec = divmod(wire.stamp_ns_of(tick * 0.033), 10**9)
                vec = T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
                pub(r, f"/{r}/odom", wire.ODOMETRY).publish(
                    header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec),
                                                    frame_id=f"{r}/odom"),
                    child_frame_id=f"{r}/base_link",
                    pose=T["geometry_msgs/msg/PoseWithCovariance"](
                        pose=T["geometry_msgs/msg/Pose"](
                            position=T["geometry_msgs/msg/Point"](x=float(rows[0]["odom_x"]), y=float(rows[0]["odom_y"]),
                                                                  z=0.0),
                            orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(th / 2),
                                                                          w=math.cos(th / 2))),
                        covariance=np.zeros(36)),
                    twist=T["geometry_msgs/msg/TwistWithCovariance"](
                        twist=T["geometry_msgs/msg/Twist"](linear=vec, angular=vec), covariance=np.zeros(36)))
        for r, p in zip(robots, procs, strict=True):
            assert p.wait(timeout=400) == 0, (tmp_path / f"agent-{r}.log").read_text()[-2000:]
        n_ap = sum(row["robot"] == "r0" for row in read_rows(ref / "ap_estimates.csv"))
        wait_until(lambda: len(heard.msgs[topics[0]]) >= n_ap, f"all {n_ap} AP estimates at the SDK's subscriber",
                   seen=lambda: len(heard.msgs[topics[0]]))
    finally:
        stop_all(procs)
        for p in pubs.values():
            p.close()
        for s in subs:
            s.close()
        plain.close()
    want_ap = [(row["x"], row["y"]) for row in read_rows(ref / "ap_estimates.csv") if row["robot"] == "r0"]
    got_ap = [(repr(m.pose.pose.position.x), repr(m.pose.pose.position.y)) for m in heard.msgs[topics[0]]]
    assert got_ap == want_ap and len(want_ap) > TICKS // 2
    for topic, (obs, tgt) in zip(topics[1:], [("r0", "r1"), ("r2", "r0")], strict=True):
        want = [(int(row["tick"]), float(row["x"]), float(row["y"]), float(row["cov_xx"]))
                for row in read_rows(ref / "estimates.csv") if row["observer"] == obs and row["target"] == tgt]
        got = [(round((m.header.stamp.sec * 10**9 + m.header.stamp.nanosec) / 1e9 / 0.033), m.pose.pose.position.x,
                m.pose.pose.position.y, m.pose.covariance[0]) for m in heard.msgs[topic]]
        # the AP estimates above go out rounded to 0.1 mm and are equal; the Eq. 11 estimates use the
        # agent's own unrounded fix, which Float32 RSSI moves by ~1e-7 m
        assert [g[0] for g in got] == [w[0] for w in want] and len(want) > TICKS // 2
        assert [float(v) for g in got for v in g[1:]] == pytest.approx([v for w in want for v in w[1:]], abs=1e-5,
                                                                       rel=1e-6)
