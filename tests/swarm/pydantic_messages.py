"""The wire messages as they were before msgspec (strict pydantic models), kept as the oracle of
``tests/swarm/test_codec.py``: the compiled codec must accept and reject exactly what these did.

(Original docstring: wire messages (SPEC section 4) as frozen pydantic models with JSON encode/decode.)

:func:`decode` is the one place inbound bytes become typed messages: any failure (bad UTF-8, bad
JSON, wrong version, missing or extra field, wrong type, NaN/inf) raises :class:`MessageError`
and nothing else.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal, TypeVar

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    SerializerFunctionWrapHandler,
    ValidationError,
    model_serializer,
    model_validator,
)

from swarm.errors import MessageError

WIRE_VERSION = 1
MAX_PAYLOAD_BYTES = 256 * 1024  # far above any legitimate message; bounds hostile input

RobotId = Annotated[str, Field(pattern=r"^r[0-9]{1,4}$")]
ApId = Annotated[str, Field(pattern=r"^[A-Za-z0-9_-]{1,32}$", max_length=32)]
Finite = Annotated[float, Field(allow_inf_nan=False)]
Tick = Annotated[int, Field(ge=0, lt=2**53)]


class _Msg(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)


class Pose(_Msg):
    x: Finite
    y: Finite
    theta: Finite


class Point(_Msg):
    x: Finite
    y: Finite


NonNeg = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]


Sym2 = tuple[tuple[float, float], tuple[float, float]]


def sym2(upper: tuple[float, float, float]) -> Sym2:
    """The symmetric 2x2 matrix of an upper triangle ``[xx, xy, yy]``."""
    xx, xy, yy = upper
    return ((xx, xy), (xy, yy))


def _check_psd(xx: float, xy: float, yy: float, name: str) -> None:
    if xx < 0 or yy < 0 or xx * yy - xy * xy < -1e-12 * max(xx * yy, 1e-300):
        raise ValueError(f"{name}: expected a positive semi-definite [xx, xy, yy], got {[xx, xy, yy]}")


class ApEstimate(_Msg):
    x: Finite
    y: Finite
    var: NonNeg
    cov: tuple[Finite, Finite, Finite] | None = None  # upper triangle [xx, xy, yy], m^2

    @model_validator(mode="after")
    def _psd(self) -> ApEstimate:
        if self.cov is not None:
            _check_psd(*self.cov, "cov")
        return self

    def cov_matrix(self) -> Sym2:
        """The 2x2 covariance; an isotropic ``var`` when the sender gave none."""
        return sym2(self.cov if self.cov is not None else (self.var, 0.0, self.var))


class ChannelSummary(_Msg):
    """One robot's own evidence about an AP's channel: ``(d0, eta)`` as a mean and an information
    matrix (all three or none) and the room-scale verdict ``room``."""

    d0: Finite | None = None
    eta: Finite | None = None
    info: tuple[Finite, Finite, Finite] | None = None
    room: bool = False

    @model_validator(mode="after")
    def _pd(self) -> ChannelSummary:
        given = [k for k in ("d0", "eta", "info") if getattr(self, k) is not None]
        if given and len(given) < 3:
            raise ValueError(f"channel: expected all of d0, eta, info or none, got only {given}")
        if not given and not self.room:
            raise ValueError("channel: expected d0, eta and info, or room: true, got neither")
        if self.info is not None:
            _check_psd(*self.info, "info")
            if self.info[0] <= 0 or self.info[2] <= 0:
                raise ValueError(f"info: expected positive definite, got {list(self.info)}")
        return self

    @model_serializer(mode="wrap")
    def _omit_defaults(self, handler: SerializerFunctionWrapHandler) -> dict[str, object]:
        # the msgspec struct leaves its defaults out of the wire form (omit_defaults)
        return {k: v for k, v in handler(self).items() if v != type(self).model_fields[k].default}


class Versioned(_Msg):
    v: Literal[1]


class Sense(Versioned):
    robot: RobotId
    tick: Tick
    t: Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
    odom: Pose
    compass: Finite
    rssi: Annotated[dict[ApId, Finite], Field(max_length=64)]


class Truth(Versioned):
    tick: Tick
    t: Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
    robots: Annotated[dict[RobotId, Pose], Field(max_length=1000)]
    access_points: Annotated[dict[ApId, Point], Field(max_length=64)]


class Cmd(Versioned):
    robot: RobotId
    tick: Tick
    linear: Finite
    angular: Finite


class Gossip(Versioned):
    robot: RobotId
    seq: Tick
    tick: Tick
    ap: Annotated[dict[ApId, ApEstimate], Field(max_length=64)]
    pose: Pose
    frame_heading: Finite
    channel: Annotated[dict[ApId, ChannelSummary], Field(max_length=64)] | None = None


class Neighbor(_Msg):
    x: Finite
    y: Finite
    cov: tuple[tuple[Finite, Finite], tuple[Finite, Finite]]
    age_ticks: Annotated[int, Field(ge=0)]


class Timing(_Msg):
    hgp_ms: Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
    cycle_ms: Annotated[float, Field(ge=0.0, allow_inf_nan=False)]


class Estimate(Versioned):
    robot: RobotId
    tick: Tick
    ap: Annotated[dict[ApId, ApEstimate], Field(max_length=64)]
    neighbors: Annotated[dict[RobotId, Neighbor], Field(max_length=1000)]
    timing: Timing
    samples: Annotated[int, Field(ge=0)]

    @model_validator(mode="after")
    def _not_self(self) -> Estimate:
        if self.robot in self.neighbors:
            raise ValueError(f"neighbors: expected other robots than {self.robot}, got itself")
        return self


MAX_MAP_CELLS = 4000


class MapSummary(Versioned):
    """A robot's RSSI map summary in its own frame (cooperative map alignment, README): per cell
    its position ``x``, ``y``, and per AP of ``aps`` the mean RSSI ``m`` (null: not heard there)
    and the readings behind it ``n``."""

    robot: RobotId
    tick: Tick
    cell_m: Annotated[float, Field(gt=0.0, le=100.0, allow_inf_nan=False)]
    aps: Annotated[list[ApId], Field(max_length=64)]
    x: Annotated[list[Finite], Field(max_length=MAX_MAP_CELLS)]
    y: Annotated[list[Finite], Field(max_length=MAX_MAP_CELLS)]
    m: Annotated[list[list[Finite | None]], Field(max_length=MAX_MAP_CELLS)]
    n: Annotated[list[list[NonNeg]], Field(max_length=MAX_MAP_CELLS)]

    @model_validator(mode="after")
    def _shape(self) -> MapSummary:
        k, a = len(self.x), len(self.aps)
        if len(self.y) != k or len(self.m) != k or len(self.n) != k:
            lengths = [len(self.x), len(self.y), len(self.m), len(self.n)]
            raise ValueError(f"cells: expected x, y, m, n of one length, got {lengths}")
        if any(len(r) != a for r in self.m) or any(len(r) != a for r in self.n):
            raise ValueError(f"m, n: expected {a} values per cell (one per AP), got another count")
        if len(set(self.aps)) != a:
            raise ValueError(f"aps: expected unique ids, got {self.aps}")
        return self


class End(Versioned):
    """The world's end-of-run mark (``NS/world/end``): published after the last tick's truth and
    senses, so a subscriber that has it has everything the world sent before it."""

    ticks_completed: Annotated[int, Field(ge=0, lt=2**53)]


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


def encode(msg: Message) -> bytes:
    """Serialize a message to compact UTF-8 JSON."""
    return msg.model_dump_json().encode("utf-8")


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
        # JSON mode of a strict model: "1" is not 1, [a, b] is a tuple, NaN/inf are rejected
        return kind.model_validate_json(raw)
    except ValidationError as exc:
        first = exc.errors()[0]
        field = ".".join(str(p) for p in first["loc"]) or kind.__name__.lower()
        if first["type"] == "json_invalid":
            raise MessageError(f"payload: expected UTF-8 JSON, got {first['msg']}") from None
        if field == "v":
            raise MessageError(f"v: expected {WIRE_VERSION}, got {first.get('input')!r}") from None
        raise MessageError(
            f"{kind.__name__.lower()}.{field}: {first['msg']}, got {first.get('input')!r}"
            f" ({exc.error_count()} problem(s))"
        ) from None


def kind_of(name: str) -> type[_Msg]:
    return _KIND[name]


def is_finite_pose(x: float, y: float, theta: float) -> bool:
    return all(math.isfinite(c) for c in (x, y, theta))
