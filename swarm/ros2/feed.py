"""An agent's senses from ROS 2 topics instead of the world (``swarm agent --sense ros2``).

A real robot's drivers publish, through rmw_zenoh, its odometry (``nav_msgs/msg/Odometry``) and
one ``std_msgs/msg/Float32`` RSSI topic per AP. Each odometry message closes a tick: the RSSI
values heard since the previous one (their mean per AP) join its pose. Ticks count from the first
odometry stamp in steps of the scenario's ``dt``, so a feed that stamps tick k at k x dt (a replay
of ``sense.csv``) gives the agent the very ticks of the run it came from. The compass is the
odometry's yaw, or the newest value of a heading topic (Float32, radians) when one is given.

Runtime layer: zenoh callbacks decode and queue; the agent's main loop takes finished senses with
:meth:`SenseFeed.take`. A sample that does not decode, lacks rmw_zenoh's attachment, or would go
back in time is dropped and counted (rate-limited logs), never raised.
"""

from __future__ import annotations

import collections
import logging
import threading
from collections import Counter
from typing import Any

import zenoh

from swarm.errors import MessageError
from swarm.inbox import RateLimitedLog
from swarm.messages import Pose, Sense, decode, encode
from swarm.ros2 import wire
from swarm.scenario import Scenario

log = logging.getLogger(__name__)


class SenseFeed:
    """Senses of one robot assembled from ROS 2 topics."""

    def __init__(self, session: zenoh.Session, sc: Scenario, robot: str, odom_topic: str, rssi_prefix: str,
                 heading_topic: str | None = None) -> None:
        self.robot = robot
        self.dt_ns = wire.stamp_ns_of(sc.dt)
        self.origin_ns: int | None = None
        self.last_tick = -1
        self.rejected: Counter[str] = Counter()
        self.received = 0
        self._rssi: dict[str, list[float]] = {}
        self._heading: float | None = None
        self._ready: collections.deque[Sense] = collections.deque()
        self._lock = threading.Lock()
        self._warn = RateLimitedLog(log)
        d = sc.ros2.domain_id
        topics = [(odom_topic, wire.ODOMETRY, self._on_odom)]
        topics += [(f"{rssi_prefix.rstrip('/')}/{ap.id}", wire.FLOAT32, self._rssi_callback(ap.id))
                   for ap in sc.access_points]
        if heading_topic is not None:
            topics.append((heading_topic, wire.FLOAT32, self._on_heading))
        # called on zenoh's own thread (not one Python thread per subscriber, zenoh-python's
        # default): samples of different topics keep the order they were sent in, which is what
        # ties each RSSI reading to the odometry that follows it
        self._subs = [session.declare_subscriber(wire.topic_key_any_hash(d, topic, msgtype),
                                                 zenoh.handlers.Callback(fn, indirect=False))
                      for topic, msgtype, fn in topics]

    def _decode(self, sample: Any, msgtype: str) -> Any | None:
        self.received += 1
        try:
            att = sample.attachment
            if att is None:  # rmw_zenoh's subscribers drop these too
                raise MessageError(f"{msgtype}: expected rmw_zenoh's attachment, got none")
            wire.parse_attachment(att.to_bytes())
            return wire.decode(sample.payload.to_bytes(), msgtype)
        except MessageError as exc:
            self.rejected[msgtype] += 1
            self._warn.warning("rejected %s on %s: %s", msgtype, sample.key_expr, exc)
            return None

    def _rssi_callback(self, ap: str):
        def on_sample(sample: Any) -> None:
            msg = self._decode(sample, wire.FLOAT32)
            if msg is not None:
                with self._lock:
                    self._rssi.setdefault(ap, []).append(float(msg.data))

        return on_sample

    def _on_heading(self, sample: Any) -> None:
        msg = self._decode(sample, wire.FLOAT32)
        if msg is not None:
            with self._lock:
                self._heading = float(msg.data)

    def _on_odom(self, sample: Any) -> None:
        msg = self._decode(sample, wire.ODOMETRY)
        if msg is None:
            return
        stamp = msg.header.stamp.sec * wire.NS_PER_S + msg.header.stamp.nanosec
        with self._lock:
            if self.origin_ns is None:
                self.origin_ns = stamp
            tick = round((stamp - self.origin_ns) / self.dt_ns)
            if tick <= self.last_tick:
                self.rejected["late"] += 1
                self._warn.warning("odometry stamped %d ns: tick %d is not after tick %d, dropped", stamp, tick,
                                   self.last_tick)
                return
            rssi = {ap: sum(v) / len(v) for ap, v in self._rssi.items() if v}
            self._rssi = {}
            p = msg.pose.pose
            yaw = wire.yaw_of(p.orientation)
            try:  # through the wire codec: the same checks as any sense off the network
                s = decode(encode(Sense(v=1, robot=self.robot, tick=tick, t=tick * self.dt_ns / wire.NS_PER_S,
                                        odom=Pose(x=p.position.x, y=p.position.y, theta=yaw),
                                        compass=yaw if self._heading is None else self._heading, rssi=rssi)),
                           Sense)
            except MessageError as exc:
                self.rejected["sense"] += 1
                self._warn.warning("odometry at tick %d: not a valid sense (%s), dropped", tick, exc)
                return
            self.last_tick = tick
            self._ready.append(s)

    def take(self, limit: int | None) -> list[Sense]:
        """Up to ``limit`` (None: all) finished senses in tick order."""
        with self._lock:
            n = len(self._ready) if limit is None else min(limit, len(self._ready))
            return [self._ready.popleft() for _ in range(n)]

    @property
    def pending(self) -> int:
        return len(self._ready)

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
