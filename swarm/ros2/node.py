"""A ROS 2 node on an existing zenoh session, in rmw_zenoh's wire format (SPEC section 7).

Runtime layer: the only module of :mod:`swarm.ros2` that touches zenoh for output. A node declares
its liveliness token at once and each publisher's (with the publisher) on its first message, so
``ros2 node list`` / ``ros2 topic list`` through rmw_zenoh see exactly what is published.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import zenoh

from swarm.messages import Estimate, Pose
from swarm.ros2 import wire
from swarm.ros2.names import Topics, odom_frame
from swarm.scenario import Scenario
from swarm.transport import declare_pub

CDR = zenoh.Encoding.APPLICATION_CDR


@dataclass
class _Publisher:
    pub: zenoh.Publisher
    token: Any
    gid: bytes
    seq: int = 0


class Ros2Node:
    """Publish ROS 2 messages under one node: ``publish(topic, type, msg)``."""

    def __init__(self, session: zenoh.Session, domain: int, namespace: str, name: str) -> None:
        self.session = session
        self.node = wire.NodeId(domain, str(session.info.zid()), 0, f"/{namespace}", name)
        self._token = session.liveliness().declare_token(self.node.token())
        self._pubs: dict[str, _Publisher] = {}
        self.sent = 0

    def _publisher(self, topic: str, msgtype: str) -> _Publisher:
        p = self._pubs.get(topic)
        if p is None:
            token = self.node.publisher_token(len(self._pubs) + 1, topic, msgtype)
            pub = declare_pub(self.session, wire.topic_key(self.node.domain, topic, msgtype), CDR)
            p = self._pubs[topic] = _Publisher(pub, self.session.liveliness().declare_token(token), wire.gid(token))
        return p

    def publish(self, topic: str, msgtype: str, msg: Any) -> int:
        """Send one message; its attachment carries the next seq (from 1) and the send time."""
        p = self._publisher(topic, msgtype)
        p.seq += 1
        payload = wire.encode(msg, msgtype)
        p.pub.put(payload, attachment=wire.attachment(p.seq, time.time_ns(), p.gid))
        self.sent += 1
        return len(payload)

    def close(self) -> None:
        for p in self._pubs.values():
            p.token.undeclare()
            p.pub.undeclare()
        self._token.undeclare()


class EstimatePublisher:
    """An agent's estimates as ROS 2 topics: odometry, AP estimates, neighbour estimates, all in
    frame ``<robot>/odom`` and stamped with the run's clock (``origin_ns`` + tick x dt)."""

    def __init__(self, session: zenoh.Session, sc: Scenario, robot: str) -> None:
        self.robot = robot
        self.dt = sc.dt
        self.topics = Topics(sc.ros2_namespace)
        self.node = Ros2Node(session, sc.ros2.domain_id, sc.ros2_namespace, robot)
        self.origin_ns = 0  # a ROS-fed agent's ticks count from its first odometry's stamp

    def stamp(self, tick: int) -> int:
        return self.origin_ns + wire.stamp_ns_of(tick * self.dt)

    def publish(self, est: Estimate, odom: Pose | None) -> None:
        r, ns, frame = self.robot, self.stamp(est.tick), odom_frame(self.robot)
        if odom is not None:
            self.node.publish(self.topics.odom(r), wire.ODOMETRY, wire.odometry(ns, r, odom.x, odom.y, odom.theta))
        for ap, e in sorted(est.ap.items()):
            (xx, xy), (_, yy) = e.cov_matrix()
            self.node.publish(self.topics.ap(r, ap), wire.POSE_COV, wire.pose_cov(ns, frame, e.x, e.y, (xx, xy, yy)))
        for tgt, n in sorted(est.neighbors.items()):
            cov = (n.cov[0][0], n.cov[0][1], n.cov[1][1])
            self.node.publish(self.topics.neighbor(r, tgt), wire.POSE_COV, wire.pose_cov(ns, frame, n.x, n.y, cov))

    def close(self) -> None:
        self.node.close()
