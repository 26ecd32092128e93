"""ROS 2's rmw_zenoh wire format (SPEC section 7), pure: no zenoh session, no rerun.

rmw_zenoh (Jazzy 0.2.4+, Kilted, Rolling 0.6.0+) maps a ROS 2 topic onto the zenoh key
``<domain>/<topic without its leading '/'>/<DDS type name>/<RIHS01 type hash>``; a sample's
payload is CDR little-endian behind the 4-byte encapsulation header ``00 01 00 00``, and its
attachment is ``<int64 seq><int64 source timestamp ns><varint 16><16-byte publisher gid>`` (what
zenoh-cpp's ``ext::Serializer`` writes for ``int64, int64, std::array<uint8_t, 16>``). Every node
and publisher announces itself with a liveliness token under ``@ros2_lv/<domain>/...`` (its
``docs/design.md``), which is how ``ros2 topic list`` finds them.

CDR and the type hashes come from ``rosbags`` (its typestore knows the ROS 2 message definitions
without ROS): nothing here serializes a message by hand.
"""

from __future__ import annotations

import functools
import hashlib
import math
import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_typestore

from swarm.errors import MessageError
from swarm.ros2.names import base_frame, mangle, odom_frame

STORE = get_typestore(Stores.ROS2_JAZZY)
ODOMETRY = "nav_msgs/msg/Odometry"
POSE_COV = "geometry_msgs/msg/PoseWithCovarianceStamped"
FLOAT32 = "std_msgs/msg/Float32"
TF = "tf2_msgs/msg/TFMessage"
CDR_HEADER = b"\x00\x01\x00\x00"  # CDR, little-endian, no options
GID_BYTES = 16
_ATTACHMENT = struct.Struct(f"<qqB{GID_BYTES}s")
ATTACHMENT_BYTES = _ATTACHMENT.size  # 33
UNKNOWN_VAR = 1e6  # covariance of the axes we do not estimate (z, roll, pitch, yaw), SPEC section 7
# rmw_zenoh's compact QoS for reliable, volatile, keep-last 10 (its defaults: empty fields)
DEFAULT_QOS = "::,10:,:,:,,"
ADMIN_SPACE = "@ros2_lv"
NS_PER_S = 1_000_000_000


def dds_type(msgtype: str) -> str:
    """``geometry_msgs/msg/PoseWithCovarianceStamped`` -> ``geometry_msgs::msg::dds_::PoseWithCovarianceStamped_``."""
    pkg, kind, name = msgtype.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


@functools.cache
def type_hash(msgtype: str) -> str:
    """The REP-2016 type hash (``RIHS01_<sha256>``) of a message type."""
    return str(STORE.hash_rihs01(msgtype))


def topic_key(domain: int, topic: str, msgtype: str) -> str:
    """The data key of a topic; the topic keeps its inner slashes."""
    return f"{domain}/{topic.strip('/')}/{dds_type(msgtype)}/{type_hash(msgtype)}"


def topic_key_any_hash(domain: int, topic: str, msgtype: str) -> str:
    """A subscription to a topic whatever the publisher's type hash (distributions before Jazzy
    send ``TypeHashNotSupported``): the type name still has to match."""
    return f"{domain}/{topic.strip('/')}/{dds_type(msgtype)}/*"


@dataclass(frozen=True)
class NodeId:
    """One ROS 2 node on one zenoh session: what its liveliness tokens are built from."""

    domain: int
    zid: str
    node_id: int
    namespace: str  # e.g. ``/NS2``
    name: str

    def token(self) -> str:
        return (f"{ADMIN_SPACE}/{self.domain}/{self.zid}/{self.node_id}/{self.node_id}/NN/%/"
                f"{mangle(self.namespace) or '%'}/{self.name}")

    def publisher_token(self, entity_id: int, topic: str, msgtype: str, qos: str = DEFAULT_QOS) -> str:
        return (f"{ADMIN_SPACE}/{self.domain}/{self.zid}/{self.node_id}/{entity_id}/MP/%/"
                f"{mangle(self.namespace) or '%'}/{self.name}/{mangle(topic)}/{dds_type(msgtype)}/"
                f"{type_hash(msgtype)}/{qos}")


def gid(token: str) -> bytes:
    """A publisher's 16-byte gid, a hash of its liveliness key (as rmw_zenoh derives it, with
    BLAKE2b in place of its XXH3: only uniqueness matters to a subscriber)."""
    return hashlib.blake2b(token.encode(), digest_size=GID_BYTES).digest()


def attachment(seq: int, stamp_ns: int, source_gid: bytes) -> bytes:
    if len(source_gid) != GID_BYTES:
        raise ValueError(f"gid: expected {GID_BYTES} bytes, got {len(source_gid)}")
    return _ATTACHMENT.pack(seq, stamp_ns, GID_BYTES, source_gid)


def parse_attachment(raw: bytes) -> tuple[int, int, bytes]:
    """``(seq, source timestamp ns, gid)``; :class:`MessageError` if it is not rmw_zenoh's layout."""
    if len(raw) != ATTACHMENT_BYTES:
        raise MessageError(f"attachment: expected {ATTACHMENT_BYTES} bytes, got {len(raw)}")
    seq, stamp, n, g = _ATTACHMENT.unpack(raw)
    if n != GID_BYTES:
        raise MessageError(f"attachment: expected a {GID_BYTES}-byte gid, got length {n}")
    return seq, stamp, g


# --- messages -------------------------------------------------------------------------------

_T = STORE.types


def _stamp(stamp_ns: int) -> Any:
    sec, nsec = divmod(int(stamp_ns), NS_PER_S)
    return _T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)


def stamp_ns_of(t_s: float) -> int:
    """The run's clock (seconds from its start) as a ROS 2 stamp in nanoseconds."""
    return round(t_s * NS_PER_S)


def _header(stamp_ns: int, frame: str) -> Any:
    return _T["std_msgs/msg/Header"](stamp=_stamp(stamp_ns), frame_id=frame)


def _quaternion(yaw: float) -> Any:
    return _T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))


def yaw_of(q: Any) -> float:
    """The heading of a quaternion (rotation about z; roll and pitch ignored)."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def _pose(x: float, y: float, yaw: float) -> Any:
    return _T["geometry_msgs/msg/Pose"](position=_T["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.0),
                                        orientation=_quaternion(yaw))


def covariance6(xx: float, xy: float, yy: float) -> Any:
    """The 6x6 row-major pose covariance with our x-y block and the other axes unknown."""
    c = np.zeros(36)
    c[[14, 21, 28, 35]] = UNKNOWN_VAR
    c[0], c[1], c[6], c[7] = xx, xy, xy, yy
    return c


def odometry(stamp_ns: int, robot: str, x: float, y: float, theta: float) -> Any:
    twist = _T["geometry_msgs/msg/TwistWithCovariance"](
        twist=_T["geometry_msgs/msg/Twist"](linear=_T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                                            angular=_T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)),
        covariance=np.zeros(36))
    pose = _T["geometry_msgs/msg/PoseWithCovariance"](pose=_pose(x, y, theta), covariance=np.zeros(36))
    return _T[ODOMETRY](header=_header(stamp_ns, odom_frame(robot)), child_frame_id=base_frame(robot),
                        pose=pose, twist=twist)


def pose_cov(stamp_ns: int, frame: str, x: float, y: float, cov: tuple[float, float, float]) -> Any:
    """A point estimate with its 2x2 covariance ``[xx, xy, yy]`` (heading unknown)."""
    pose = _T["geometry_msgs/msg/PoseWithCovariance"](pose=_pose(x, y, 0.0), covariance=covariance6(*cov))
    return _T[POSE_COV](header=_header(stamp_ns, frame), pose=pose)


def float32(value: float) -> Any:
    return _T[FLOAT32](data=float(value))


def tf(stamp_ns: int, poses: dict[str, tuple[float, float, float]], parent: str = "world",
       child: Callable[[str], str] = base_frame) -> Any:
    """One ``tf2_msgs/TFMessage`` with ``parent -> child(robot)`` (default ``<robot>/base_link``)
    for every robot."""
    out = []
    for robot, (x, y, theta) in poses.items():
        shift = _T["geometry_msgs/msg/Vector3"](x=float(x), y=float(y), z=0.0)
        tr = _T["geometry_msgs/msg/Transform"](translation=shift, rotation=_quaternion(theta))
        out.append(_T["geometry_msgs/msg/TransformStamped"](header=_header(stamp_ns, parent),
                                                            child_frame_id=child(robot), transform=tr))
    return _T[TF](transforms=out)


def encode(msg: Any, msgtype: str) -> bytes:
    return bytes(STORE.serialize_cdr(msg, msgtype))


def decode(payload: bytes, msgtype: str) -> Any:
    """A CDR payload of ``msgtype``; :class:`MessageError` on anything else."""
    if payload[:4] != CDR_HEADER:
        raise MessageError(f"{msgtype}: expected the CDR header {CDR_HEADER.hex()}, got {payload[:4].hex()}")
    try:
        return STORE.deserialize_cdr(payload, msgtype)
    except Exception as exc:  # rosbags raises several kinds on a truncated or garbled buffer
        raise MessageError(f"{msgtype}: expected a CDR {msgtype}, got {len(payload)} bytes ({exc})") from None
