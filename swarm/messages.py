"""Wire messages (SPEC section 4) as frozen msgspec structs with strict JSON encode/decode.

:func:`decode` is the one place inbound bytes become typed messages: any failure (bad UTF-8, bad
JSON, wrong version, missing or extra field, wrong type, NaN/inf) raises :class:`MessageError`
and nothing else. msgspec (compiled) rather than pydantic: an agent decodes N-1 gossip messages a
tick, and at 50 robots on two cores pydantic's decoding alone was a fifth of the CPU budget (#22).
The same schema and strictness as the pydantic models they replace (``tests/swarm/test_codec.py``
keeps the old models as an oracle: both accept and reject the same payloads): ``"1"`` is not 1, ``true`` is not 1, an
integer is a float, ``[a, b]`` is a tuple, NaN, Infinity and overflowing numbers are invalid.
Constructors do not type-check (code builds messages from its own values); ``__post_init__``
checks (PSD covariances, shapes) run on construction and on decode alike.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal, TypeVar

import msgspec
from msgspec import Meta

from swarm.errors import MessageError

WIRE_VERSION = 1
MAX_PAYLOAD_BYTES = 256 * 1024  # far above any legitimate message; bounds hostile input

RobotId = Annotated[str, Meta(pattern=r"^r[0-9]{1,4}$")]
ApId = Annotated[str, Meta(pattern=r"^[A-Za-z0-9_-]{1,32}$", max_length=32)]
Finite = float  # JSON has no NaN or Infinity, and msgspec refuses numbers that overflow to inf
Tick = Annotated[int, Meta(ge=0, lt=2**53)]
NonNeg = Annotated[float, Meta(ge=0.0)]


class _Msg(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """Every wire message: immutable, unknown fields refused (each class repeats the options for
    the type checker; msgspec would inherit them)."""


class Pose(_Msg, frozen=True, forbid_unknown_fields=True):
    x: Finite
    y: Finite
    theta: Finite


class Point(_Msg, frozen=True, forbid_unknown_fields=True):
    x: Finite
    y: Finite


Sym2 = tuple[tuple[float, float], tuple[float, float]]


def sym2(upper: tuple[float, float, float]) -> Sym2:
    """The symmetric 2x2 matrix of an upper triangle ``[xx, xy, yy]``."""
    xx, xy, yy = upper
    return ((xx, xy), (xy, yy))


def _check_psd(xx: float, xy: float, yy: float, name: str) -> None:
    if xx < 0 or yy < 0 or xx * yy - xy * xy < -1e-12 * max(xx * yy, 1e-300):
        raise ValueError(f"{name}: expected a positive semi-definite [xx, xy, yy], got {[xx, xy, yy]}")


class ApEstimate(_Msg, frozen=True, forbid_unknown_fields=True):
    x: Finite
    y: Finite
    var: NonNeg
    cov: tuple[Finite, Finite, Finite] | None = None  # upper triangle [xx, xy, yy], m^2

    def __post_init__(self) -> None:
        if self.cov is not None:
            _check_psd(*self.cov, "cov")

    def cov_matrix(self) -> Sym2:
        """The 2x2 covariance; an isotropic ``var`` when the sender gave none."""
        return sym2(self.cov if self.cov is not None else (self.var, 0.0, self.var))


class ChannelSummary(_Msg, frozen=True, forbid_unknown_fields=True, omit_defaults=True):
    """One robot's own evidence about an AP's channel (cooperative calibration): its posterior of
    the weights ``(d0, eta)`` from its own samples under the common base prior, as a mean and an
    information matrix (upper triangle), once it has located the AP; and ``room``: whether its own
    residual fit shows a room-scale field there (a building's walls: the swarm's evidence for the
    room-scale discrepancy). Either all of ``d0``, ``eta``, ``info`` or none (then ``room`` is true)."""

    d0: Finite | None = None
    eta: Finite | None = None
    info: tuple[Finite, Finite, Finite] | None = None
    room: bool = False

    def __post_init__(self) -> None:
        _check_channel(self.d0, self.eta, self.info, self.room)

    @property
    def located(self) -> bool:
        """Whether it carries the ``(d0, eta)`` evidence (else only the room verdict)."""
        return self.info is not None


def _check_channel(d0: float | None, eta: float | None, info: tuple[float, float, float] | None,
                   room: bool) -> None:
    given = [k for k, v in (("d0", d0), ("eta", eta), ("info", info)) if v is not None]
    if given and len(given) < 3:
        raise ValueError(f"channel: expected all of d0, eta, info or none, got only {given}")
    if not given and not room:
        raise ValueError("channel: expected d0, eta and info, or room: true, got neither")
    if info is not None:
        _check_psd(*info, "info")
        if info[0] <= 0 or info[2] <= 0:
            raise ValueError(f"info: expected positive definite, got {list(info)}")


class Versioned(_Msg, frozen=True, forbid_unknown_fields=True):
    v: Literal[1]


class Sense(Versioned, frozen=True, forbid_unknown_fields=True):
    robot: RobotId
    tick: Tick
    t: NonNeg
    odom: Pose
    compass: Finite
    rssi: Annotated[dict[ApId, Finite], Meta(max_length=64)]


class Truth(Versioned, frozen=True, forbid_unknown_fields=True):
    tick: Tick
    t: NonNeg
    robots: Annotated[dict[RobotId, Pose], Meta(max_length=1000)]
    access_points: Annotated[dict[ApId, Point], Meta(max_length=64)]


class Cmd(Versioned, frozen=True, forbid_unknown_fields=True):
    robot: RobotId
    tick: Tick
    linear: Finite
    angular: Finite


class Gossip(Versioned, frozen=True, forbid_unknown_fields=True):
    robot: RobotId
    seq: Tick
    tick: Tick
    ap: Annotated[dict[ApId, ApEstimate], Meta(max_length=64)]
    pose: Pose
    frame_heading: Finite
    channel: Annotated[dict[ApId, ChannelSummary], Meta(max_length=64)] | None = None


class Neighbor(_Msg, frozen=True, forbid_unknown_fields=True):
    x: Finite
    y: Finite
    cov: tuple[tuple[Finite, Finite], tuple[Finite, Finite]]
    age_ticks: Annotated[int, Meta(ge=0)]


class Timing(_Msg, frozen=True, forbid_unknown_fields=True):
    hgp_ms: NonNeg
    cycle_ms: NonNeg


class Estimate(Versioned, frozen=True, forbid_unknown_fields=True):
    robot: RobotId
    tick: Tick
    ap: Annotated[dict[ApId, ApEstimate], Meta(max_length=64)]
    neighbors: Annotated[dict[RobotId, Neighbor], Meta(max_length=1000)]
    timing: Timing
    samples: Annotated[int, Meta(ge=0)]

    def __post_init__(self) -> None:
        if self.robot in self.neighbors:
            raise ValueError(f"neighbors: expected other robots than {self.robot}, got itself")


MAX_MAP_CELLS = 4000


class MapSummary(Versioned, frozen=True, forbid_unknown_fields=True):
    """A robot's RSSI map summary in its own frame (cooperative map alignment, README): per cell
    its position ``x``, ``y``, and per AP of ``aps`` the mean RSSI ``m`` (null: not heard there)
    and the readings behind it ``n``."""

    robot: RobotId
    tick: Tick
    cell_m: Annotated[float, Meta(gt=0.0, le=100.0)]
    aps: Annotated[list[ApId], Meta(max_length=64)]
    x: Annotated[list[Finite], Meta(max_length=MAX_MAP_CELLS)]
    y: Annotated[list[Finite], Meta(max_length=MAX_MAP_CELLS)]
    m: Annotated[list[list[Finite | None]], Meta(max_length=MAX_MAP_CELLS)]
    n: Annotated[list[list[NonNeg]], Meta(max_length=MAX_MAP_CELLS)]

    def __post_init__(self) -> None:
        k, a = len(self.x), len(self.aps)
        if len(self.y) != k or len(self.m) != k or len(self.n) != k:
            lengths = [len(self.x), len(self.y), len(self.m), len(self.n)]
            raise ValueError(f"cells: expected x, y, m, n of one length, got {lengths}")
        if any(len(r) != a for r in self.m) or any(len(r) != a for r in self.n):
            raise ValueError(f"m, n: expected {a} values per cell (one per AP), got another count")
        if len(set(self.aps)) != a:
            raise ValueError(f"aps: expected unique ids, got {self.aps}")


class End(Versioned, frozen=True, forbid_unknown_fields=True):
    """The world's end-of-run mark (``NS/world/end``): published after the last tick's truth and
    senses, so a subscriber that has it has everything the world sent before it."""

    ticks_completed: Tick


Message = Sense | Truth | Cmd | Gossip | Estimate | End | MapSummary
M = TypeVar("M", Sense, Truth, Cmd, Gossip, Estimate, End, MapSummary)

_KIND: dict[str, type[_Msg]] = {
    "sense": Sense,
    "truth": Truth,
    "cmd": Cmd,
    "gossip": Gossip,
    "estimate": Estimate,
    "end": End,
    "map": MapSummary,
}


_ENCODER = msgspec.json.Encoder()
_DECODERS: dict[type, msgspec.json.Decoder[Any]] = {}


def encode(msg: Message) -> bytes:
    """Serialize a message to compact UTF-8 JSON."""
    return _ENCODER.encode(msg)


# numbers at their longest in JSON (24 and 23 characters): a message built of them is as long
# as any valid message of its shape
_LONG = -1.2345678901234567e-100
_LONG_POS = 1.2345678901234567e-100
_LONG_INT = 2**53 - 1


def largest_bytes(kind: str, robots: list[str], aps: list[str]) -> int:
    """The encoded size of the longest valid ``kind`` message (``sense``, ``truth``,
    ``estimate``, ``end``) of a run with these robot and AP ids: what a bound in bytes on
    queued messages is counted in."""
    pose = Pose(x=_LONG, y=_LONG, theta=_LONG)
    me = min(robots, key=len)  # the estimate's sender: the others' ids are then the longest
    others = [r for r in robots if r != me]
    msg: Message
    if kind == "sense":
        msg = Sense(v=1, robot=max(robots, key=len), tick=_LONG_INT, t=_LONG_POS, odom=pose, compass=_LONG,
                    rssi=dict.fromkeys(aps, _LONG))
    elif kind == "truth":
        msg = Truth(v=1, tick=_LONG_INT, t=_LONG_POS, robots=dict.fromkeys(robots, pose),
                    access_points=dict.fromkeys(aps, Point(x=_LONG, y=_LONG)))
    elif kind == "estimate":
        ap = ApEstimate(x=_LONG, y=_LONG, var=_LONG_POS, cov=(_LONG_POS, _LONG / 10, _LONG_POS))
        nb = Neighbor(x=_LONG, y=_LONG, cov=((_LONG_POS, _LONG), (_LONG, _LONG_POS)), age_ticks=_LONG_INT)
        msg = Estimate(v=1, robot=me, tick=_LONG_INT, ap=dict.fromkeys(aps, ap), neighbors=dict.fromkeys(others, nb),
                       timing=Timing(hgp_ms=_LONG_POS, cycle_ms=_LONG_POS), samples=_LONG_INT)
    elif kind == "end":
        msg = End(v=1, ticks_completed=_LONG_INT)
    else:
        raise MessageError(f"largest_bytes: expected sense, truth, estimate or end, got {kind!r}")
    return len(encode(msg))


def to_builtins(msg: Message) -> dict[str, Any]:
    """The message as JSON-ready builtins (dicts, lists, numbers), e.g. for a journal line."""
    out: dict[str, Any] = msgspec.to_builtins(msg)
    return out


def _decoder(kind: type[M]) -> msgspec.json.Decoder[M]:
    dec = _DECODERS.get(kind)
    if dec is None:
        dec = _DECODERS[kind] = msgspec.json.Decoder(kind)
    return dec


def decode(payload: bytes | bytearray | memoryview | str, kind: type[M]) -> M:
    """Decode one message of type ``kind``; raise :class:`MessageError` on any problem."""
    if isinstance(payload, str):
        payload = payload.encode("utf-8")
    raw = bytes(payload)
    if len(raw) > MAX_PAYLOAD_BYTES:
        raise MessageError(f"payload: expected <= {MAX_PAYLOAD_BYTES} bytes, got {len(raw)}")
    try:
        raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise MessageError(f"payload: expected UTF-8 JSON, got {exc}") from None
    try:
        return _decoder(kind).decode(raw)
    except msgspec.ValidationError as exc:
        raise MessageError(_where(kind, str(exc))) from None
    except msgspec.DecodeError as exc:
        raise MessageError(f"payload: expected UTF-8 JSON, got {exc}") from None


def _where(kind: type, text: str) -> str:
    """msgspec's ``Expected `int`, got `str` - at `$.tick``` as ``cmd.tick: Expected `int`, got
    `str```; a wrong version as ``v: expected 1, got ...``."""
    msg, _, at = text.rpartition(" - at `")
    if not msg:
        msg, at = text, "$`"
    field = at.rstrip("`").removeprefix("$").lstrip(".")
    if field == "v":
        return f"v: expected {WIRE_VERSION}, {msg.split(', ', 1)[-1] if ', got' in msg else msg}"
    name = kind.__name__.lower()
    return f"{name}.{field}: {msg}" if field else f"{name}: {msg}"


def kind_of(name: str) -> type[_Msg]:
    return _KIND[name]


def is_finite_pose(x: float, y: float, theta: float) -> bool:
    return all(math.isfinite(c) for c in (x, y, theta))
