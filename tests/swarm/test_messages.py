"""Round trips and rejections of every wire message (SPEC section 4)."""

from __future__ import annotations

import json

import msgspec
import pytest

from swarm.errors import MessageError
from swarm.messages import (
    ApEstimate,
    ChannelSummary,
    Cmd,
    Estimate,
    Gossip,
    Neighbor,
    Point,
    Pose,
    Sense,
    Timing,
    Truth,
    decode,
    encode,
    largest_bytes,
)

P = Pose(x=0.5, y=-0.25, theta=1.5)
SAMPLES = [
    Sense(v=1, robot="r0", tick=12, t=0.396, odom=P, compass=1.57, rssi={"ap0": -43.0}),
    Truth(v=1, tick=12, t=0.396, robots={"r0": P, "r1": P}, access_points={"ap0": Point(x=0.0, y=0.0)}),
    Cmd(v=1, robot="r0", tick=12, linear=0.1, angular=0.3),
    Gossip(v=1, robot="r0", seq=12, tick=12, ap={"ap0": ApEstimate(x=0.1, y=0.2, var=0.01)}, pose=P,
           frame_heading=0.0),
    Estimate(v=1, robot="r0", tick=12, ap={"ap0": ApEstimate(x=0.1, y=0.2, var=0.01)},
             neighbors={"r1": Neighbor(x=1.0, y=2.0, cov=((0.1, 0.0), (0.0, 0.1)), age_ticks=0)},
             timing=Timing(hgp_ms=0.5, cycle_ms=2.0), samples=123),
]


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda m: type(m).__name__)
def test_round_trip(msg) -> None:
    assert decode(encode(msg), type(msg)) == msg
    assert json.loads(encode(msg))["v"] == 1


def _cmd(**kw) -> bytes:
    base = {"v": 1, "robot": "r0", "tick": 1, "linear": 0.1, "angular": 0.0}
    base.update(kw)
    return json.dumps({k: v for k, v in base.items() if v is not ...}).encode()


@pytest.mark.parametrize(
    "payload",
    [
        b"{not json",
        b"\xff\xfe\x00",
        b"[1, 2]",
        _cmd(v=2),
        _cmd(v=...),
        _cmd(linear=...),
        _cmd(linear="0.1"),
        _cmd(tick=1.5),
        b'{"v":1,"robot":"r0","tick":1,"linear":NaN,"angular":0}',
        b'{"v":1,"robot":"r0","tick":1,"linear":Infinity,"angular":0}',
        b'{"v":1,"robot":"r0","tick":1,"linear":1e999,"angular":0}',
        _cmd(extra=1),
        _cmd(robot="../etc"),
        _cmd(tick=-1),
        b"x" * 300_000,
    ],
    ids=["bad-json", "bad-utf8", "not-object", "wrong-version", "no-version", "missing-field",
         "wrong-type", "float-tick", "nan", "infinity", "overflow-inf", "extra-field", "bad-robot",
         "negative-tick", "oversize"],
)
def test_rejections_raise_only_message_error(payload: bytes) -> None:
    with pytest.raises(MessageError):
        decode(payload, Cmd)


def test_estimate_cannot_name_itself() -> None:
    bad = json.loads(encode(SAMPLES[4]))
    bad["neighbors"] = {"r0": bad["neighbors"]["r1"]}
    with pytest.raises(MessageError):
        decode(json.dumps(bad), Estimate)


def test_gossip_payload_under_300_bytes() -> None:
    """One AP with covariance and the channel summary, at the precision AgentCore rounds to."""
    g = Gossip(v=1, robot="r12", seq=123456, tick=123456,
               ap={"ap0": ApEstimate(x=-1.2345, y=0.9876, var=0.001234, cov=(0.001234, -0.0001234, 0.001234))},
               pose=Pose(x=-1.2345, y=0.5432, theta=-3.14159), frame_heading=-2.71828,
               channel={"ap0": ChannelSummary(d0=-21.123, eta=3.0123, info=(0.01234, -0.3321, 12.34))})
    assert len(encode(g)) <= 300
    c = g.channel["ap0"]  # type: ignore[index]  # built above
    roomy = msgspec.structs.replace(g, channel={"ap0": msgspec.structs.replace(c, room=True)})
    assert len(encode(roomy)) - len(encode(g)) == len(',"room":true')  # a building's verdict


def test_a_channel_entry_is_the_evidence_the_room_verdict_or_both() -> None:
    """``room`` alone is a verdict before the AP is located; ``d0``, ``eta``, ``info`` come
    together; an entry saying nothing is refused; ``room: false`` stays off the wire."""
    assert encode(ChannelSummary(room=True)) == b'{"room":true}'
    assert decode(b'{"room":true}', ChannelSummary) == ChannelSummary(room=True)
    full = ChannelSummary(d0=-20.0, eta=3.0, info=(1.0, 0.0, 1.0))
    assert b"room" not in encode(full) and decode(encode(full), ChannelSummary) == full
    for bad in ({}, {"room": False}, {"d0": -20.0, "room": True}, {"d0": -20.0, "eta": 3.0, "info": None}):
        with pytest.raises(MessageError, match="channel"):
            decode(json.dumps(bad), ChannelSummary)


def test_covariance_must_be_psd() -> None:
    with pytest.raises(MessageError, match="positive semi-definite"):
        decode(json.dumps({"x": 0, "y": 0, "var": 1.0, "cov": [1.0, 2.0, 1.0]}), ApEstimate)
    with pytest.raises(MessageError, match="positive"):
        decode(json.dumps({"d0": -20.0, "eta": 3.0, "info": [0.0, 0.0, 1.0]}), ChannelSummary)


def test_largest_bytes_bounds_every_valid_message_of_its_shape() -> None:
    """The size a byte bound on queued messages counts in: no valid message of the run's robot
    and AP ids is longer (numbers of every length, from 1 to 17 significant digits)."""
    import numpy as np

    robots, aps = [f"r{i}" for i in range(12)], ["ap0", "access_point_7"]
    rng = np.random.default_rng(3)

    def num() -> float:
        return float(rng.choice([-1.0, 1.0]) * rng.random() * 10.0 ** int(rng.integers(-300, 300)))

    def pos() -> float:
        return abs(num())

    for _ in range(200):
        pose = Pose(x=num(), y=num(), theta=num())
        ap = ApEstimate(x=num(), y=num(), var=pos(), cov=(1.0, rng.random() * 0.5, 1.0))
        nb = Neighbor(x=num(), y=num(), cov=((pos(), num()), (num(), pos())), age_ticks=int(rng.integers(0, 2**53)))
        msgs = {"sense": Sense(v=1, robot="r11", tick=int(rng.integers(0, 2**53)), t=pos(), odom=pose,
                               compass=num(), rssi={a: num() for a in aps}),
                "truth": Truth(v=1, tick=7, t=pos(), robots=dict.fromkeys(robots, pose),
                               access_points={a: Point(x=num(), y=num()) for a in aps}),
                "estimate": Estimate(v=1, robot="r0", tick=9, ap=dict.fromkeys(aps, ap),
                                     neighbors=dict.fromkeys(robots[1:], nb),
                                     timing=Timing(hgp_ms=pos(), cycle_ms=pos()), samples=int(rng.integers(0, 2**53)))}
        for kind, m in msgs.items():
            assert len(encode(m)) <= largest_bytes(kind, robots, aps), kind
    with pytest.raises(MessageError, match="gossip"):
        largest_bytes("gossip", robots, aps)
