"""Scenario file schema (SPEC section 2) and its loader with ``--set`` overrides.

Every model is frozen and forbids unknown keys. :func:`load_scenario` turns any validation failure
into one :class:`~swarm.errors.ScenarioError` whose lines read
``field.path: expected ..., got ... (line N)``.
"""

from __future__ import annotations

import itertools
import math
import uuid
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from swarm.errors import ScenarioError

SCHEMA_VERSION = 1


class _Frozen(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=False)


Interval = tuple[float, float]
PositiveFloat = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
NonNegFloat = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]


class Arena(_Frozen):
    x: Interval = (-1.6, 1.6)
    y: Interval = (-1.0, 1.0)

    @field_validator("x", "y")
    @classmethod
    def _ordered(cls, v: Interval) -> Interval:
        if not all(math.isfinite(c) for c in v) or not v[0] < v[1]:
            raise ValueError(f"expected [low, high] with low < high, got {list(v)}")
        return v

    @property
    def width(self) -> float:
        return self.x[1] - self.x[0]

    @property
    def height(self) -> float:
        return self.y[1] - self.y[0]


class AccessPoint(_Frozen):
    id: Annotated[str, Field(pattern=r"^[A-Za-z0-9_-]+$")]
    position: tuple[float, float] = (0.0, 0.0)
    rssi_d0: Annotated[float, Field(allow_inf_nan=False, ge=-120.0, le=30.0)] = -20.0
    path_loss_exponent: Annotated[float, Field(gt=0.5, le=8.0)] = 3.0


Point = tuple[Annotated[float, Field(allow_inf_nan=False)], Annotated[float, Field(allow_inf_nan=False)]]


class Wall(_Frozen):
    """A straight wall from ``from`` to ``to`` (world frame, m); the signal crossing it loses
    ``loss_db`` (see :mod:`sim_world.walls` for the grazing and end-point conventions)."""

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)
    start: Point = Field(alias="from")
    end: Point = Field(alias="to")
    loss_db: NonNegFloat = 6.0

    @model_validator(mode="after")
    def _length(self) -> Wall:
        if self.start == self.end:
            raise ValueError(f"to: expected a point other than from, got {list(self.end)} for both")
        return self


class Radio(_Frozen):
    shadowing_std: NonNegFloat = 2.0
    shadowing_correlation: NonNegFloat = 0.0
    multipath_std: NonNegFloat = 2.0
    quantize: bool = False
    walls: Annotated[list[Wall], Field(max_length=1000)] = Field(default_factory=list)


StartPose = tuple[float, float, float]


class Robots(_Frozen):
    count: Annotated[int, Field(ge=1, le=200)] = 3
    start: Literal["random"] | list[StartPose] = "random"
    heading: Literal["same", "random"] = "same"
    max_speed: PositiveFloat = 0.2
    diameter: PositiveFloat = 0.11

    @model_validator(mode="after")
    def _start_matches_count(self) -> Robots:
        if isinstance(self.start, list) and len(self.start) != self.count:
            raise ValueError(
                f"start: expected {self.count} poses (robots.count), got {len(self.start)}"
            )
        return self

    @property
    def ids(self) -> list[str]:
        return [f"r{i}" for i in range(self.count)]


class Sensors(_Frozen):
    compass_std: NonNegFloat = 0.0
    odometry_drift_std: NonNegFloat = 0.0


class LogNormalConfig(_Frozen):
    """A log-normal prior: ``log v ~ N(log median, log_std^2)``."""

    median: Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
    log_std: Annotated[float, Field(gt=0.0, allow_inf_nan=False)]


class HyperPriorConfig(_Frozen):
    """Hyperpriors of the bayes mean's residual kernel: length scale (m), signal std (dB)."""

    length: LogNormalConfig | None = None
    signal_std: LogNormalConfig | None = None


class GPConfig(_Frozen):
    # auto: bayes picks its residual model by held-out score (agents.estimator.AUTO_MODELS);
    # the non-Bayesian means use RBF
    kernel: Literal["auto", "rbf", "matern12", "matern52"] = "auto"
    mean: Literal["bayes", "path_loss", "constant"] = "bayes"
    max_samples: Annotated[int, Field(ge=5, le=5000)] = 300
    retrain_every: Annotated[int, Field(ge=1)] = 10
    hyperprior: HyperPriorConfig | None = None


DEFAULT_RESOLUTIONS = (0.1, 0.05, 0.025, 0.0125)  # m per HGP level (the paper's)


class HGPConfig(_Frozen):
    levels: Annotated[int, Field(ge=1, le=12)] = 4
    resolutions: list[PositiveFloat] = Field(default_factory=lambda: list(DEFAULT_RESOLUTIONS))
    grid: Annotated[int, Field(ge=3, le=1000)] = 30

    @model_validator(mode="after")
    def _resolutions(self) -> HGPConfig:
        r = self.resolutions
        if len(r) != self.levels:
            raise ValueError(f"resolutions: expected {self.levels} values (levels), got {len(r)}")
        if any(b >= a for a, b in itertools.pairwise(r)):
            raise ValueError(f"resolutions: expected strictly decreasing, got {r}")
        return self


class AlignmentConfig(_Frozen):
    """Cooperative map alignment (README): each agent publishes its RSSI map summary every
    ``period_s`` seconds of run time (a whole multiple of it above 11 robots, so that an agent
    takes in at most 2 a second; up to ``bytes_per_s`` times the period in size), and multiplies
    the maps' evidence about a peer's frame offset with the Eq. 11 Gaussian."""

    enabled: bool = True
    period_s: PositiveFloat = 5.0
    bytes_per_s: PositiveFloat = 4000.0


class AgentConfig(_Frozen):
    # recorded: the robot cannot steer (a recording is played); set by ``world.recording``
    behavior: Literal["random_walk", "source_seek", "explore", "rendezvous", "recorded"] = "random_walk"
    warmup_samples: Annotated[int, Field(ge=3)] = 10
    gp: GPConfig = GPConfig()
    hgp: HGPConfig = HGPConfig()
    alignment: AlignmentConfig = AlignmentConfig()


class Metrics(_Frozen):
    warmup_ticks: Annotated[int, Field(ge=0)] = 30


RECORDING_NAMESPACE = uuid.UUID("6f1d3c2e-5b7a-4e8f-9a41-2c0d8e7b9f10")  # ours: ids of swarm recordings
PEER_MESH_MAX_ROBOTS = 5  # above: clients through a router by default (docs/RESULTS.md, load)


class Network(_Frozen):
    mode: Literal["peer", "client"] = "peer"
    listen: list[str] = Field(default_factory=lambda: ["tcp/127.0.0.1:0"])
    connect: list[str] = Field(default_factory=list)
    multicast: bool = False
    # zenoh key prefix swarm/<namespace>; null = the scenario name (two runs on one router keep apart)
    namespace: Annotated[str, Field(pattern=r"^[a-z0-9_-]+$", min_length=1, max_length=64)] | None = None

    @field_validator("listen", "connect")
    @classmethod
    def _locators(cls, v: list[str]) -> list[str]:
        for loc in v:
            proto, sep, rest = loc.partition("/")
            if not sep or proto not in {"tcp", "udp", "quic", "tls", "unixsock-stream", "ws"}:
                raise ValueError(f"expected a zenoh locator like tcp/127.0.0.1:7447, got {loc!r}")
            if not rest:
                raise ValueError(f"expected an address after {proto}/, got {loc!r}")
        return v


Probability = Annotated[float, Field(ge=0.0, le=1.0)]


class Byzantine(_Frozen):
    """A robot that lies with a valid certificate (compromised, or a broken radio), to test robust
    fusion: its agent alters its gossip as it leaves. ``d0_offset_db`` is added to every channel
    summary's ``d0``, ``ap_offset_m`` to every AP estimate's ``x`` (its own frame), and ``replay``
    sends, after each gossip, the one it made ``REPLAY_LAG_TICKS`` earlier again with a fresh seq.
    ``withhold_channel`` sends no channel summaries at all (no lie: the reference a filter that
    refuses every lie of this robot can at best reach, for the benchmark). ``eager_channel``
    sends its channel summary from its first fit on, before its AP posterior is tight enough for
    an honest robot to share one, so that a ``d0_offset_db`` lie goes out in every run."""

    robot: Annotated[str, Field(pattern=r"^r[0-9]{1,4}$")]
    d0_offset_db: Annotated[float, Field(allow_inf_nan=False)] = 0.0
    ap_offset_m: Annotated[float, Field(allow_inf_nan=False)] = 0.0
    replay: bool = False
    withhold_channel: bool = False
    eager_channel: bool = False


class Faults(_Frozen):
    """Link faults injected by the sending side, drawn from the run's seed (reproducible; see
    :mod:`sim_world.faults`): this kernel has no netem, and a reproducible fault is testable."""

    gossip_drop: Probability = 0.0  # a gossip message is not sent
    gossip_delay_ticks: Annotated[int, Field(ge=0, le=1000)] = 0  # gossip held back this many ticks
    sense_drop: Probability = 0.0  # a robot's sense sample is lost
    byzantine: Byzantine | None = None  # one robot whose gossip lies


class Restart(_Frozen):
    """Supervision by ``swarm run``: an agent, the world or the logger that dies is started again
    (up to ``max_per_process`` times each) and resumes from its checkpoint in the run folder; the
    world keeps each robot's last ``history_ticks`` sense samples for a restarted agent to fetch
    what it missed while it was down. The router is not restarted."""

    enabled: bool = True
    max_per_process: Annotated[int, Field(ge=0, le=100)] = 3
    history_ticks: Annotated[int, Field(ge=0, le=1_000_000)] = 3000


class Security(_Frozen):
    """``tls``: mutual TLS on every link, through a router that enforces per-role access control.
    ``certs``: the folder of ``swarm certs`` (null: ``swarm run`` issues a run's own under its folder)."""

    tls: bool = False
    certs: str | None = None


class RecordingConfig(_Frozen):
    """A recording (SPEC section 6) played by the world instead of the simulation: its robots,
    APs and length replace ``robots.count``, ``access_points`` and ``ticks``; ``starts`` and
    ``aps`` (optional) are the ground truth the logger scores against. Relative paths are from
    the scenario file's folder."""

    files: Annotated[list[str], Field(min_length=1)]
    starts: str | None = None
    aps: str | None = None


class WorldConfig(_Frozen):
    recording: RecordingConfig | None = None


class Ros2Config(_Frozen):
    """ROS 2 through rmw_zenoh's wire format, no bridge (SPEC section 7): every agent also
    publishes its odometry, AP and neighbour estimates as ROS 2 topics under ``/<namespace>``
    (null: the scenario's key-space name, ``-`` -> ``_``) in ROS domain ``domain_id``."""

    enabled: bool = False
    domain_id: Annotated[int, Field(ge=0, le=232)] = 0  # ROS_DOMAIN_ID's range
    namespace: Annotated[str, Field(pattern=r"^[A-Za-z_][A-Za-z0-9_]*$", max_length=64)] | None = None


class Scenario(_Frozen):
    name: Annotated[str, Field(pattern=r"^[a-z0-9_-]+$", min_length=1, max_length=64)]
    seed: Annotated[int, Field(ge=0, lt=2**63)] = 7
    ticks: Annotated[int, Field(ge=1, le=1_000_000)] = 300
    dt: PositiveFloat = 0.033
    clock: Literal["lockstep", "realtime"] = "lockstep"
    speed: PositiveFloat = 1.0
    arena: Arena = Arena()
    access_points: Annotated[list[AccessPoint], Field(min_length=1)] = Field(
        default_factory=lambda: [AccessPoint(id="ap0")]
    )
    radio: Radio = Radio()
    robots: Robots = Robots()
    sensors: Sensors = Sensors()
    agent: AgentConfig = AgentConfig()
    metrics: Metrics = Metrics()
    network: Network = Network()
    faults: Faults = Faults()
    restart: Restart = Restart()
    security: Security = Security()
    world: WorldConfig = WorldConfig()
    ros2: Ros2Config = Ros2Config()

    @model_validator(mode="before")
    @classmethod
    def _topology(cls, data: object) -> object:
        """``network.mode`` left out: a peer mesh up to ``PEER_MESH_MAX_ROBOTS`` robots, clients
        through a router above (a mesh of N processes keeps N(N-1)/2 links); and clients whenever
        ``security.tls`` is on (the router is where access control is enforced)."""
        if not isinstance(data, dict):
            return data
        net, robots, sec = data.get("network", {}), data.get("robots", {}), data.get("security", {})
        if isinstance(net, dict) and "mode" not in net and isinstance(robots, dict):
            count = robots.get("count", Robots.model_fields["count"].default)
            tls = isinstance(sec, dict) and sec.get("tls") is True
            if tls or (isinstance(count, int) and count > PEER_MESH_MAX_ROBOTS):
                return {**data, "network": {**net, "mode": "client"}}
        return data

    @model_validator(mode="after")
    def _cross_checks(self) -> Scenario:
        if self.security.tls and self.network.mode != "client":
            raise ValueError("security.tls: expected network.mode client (a zenoh ACL applies only on the "
                             f"router that enforces it), got {self.network.mode}")
        byz = self.faults.byzantine
        if byz is not None and byz.robot not in self.robots.ids:
            raise ValueError(f"faults.byzantine.robot: expected one of {self.robots.ids}, got {byz.robot!r}")
        ids = [ap.id for ap in self.access_points]
        if len(set(ids)) != len(ids):
            raise ValueError(f"access_points: expected unique ids, got {ids}")
        if self.metrics.warmup_ticks >= self.ticks:
            raise ValueError(
                f"metrics.warmup_ticks: expected < ticks ({self.ticks}), "
                f"got {self.metrics.warmup_ticks}"
            )
        if isinstance(self.robots.start, list):
            for i, (x, y, _) in enumerate(self.robots.start):
                if not (self.arena.x[0] < x < self.arena.x[1] and self.arena.y[0] < y < self.arena.y[1]):
                    raise ValueError(
                        f"robots.start.{i}: expected inside arena x {list(self.arena.x)} "
                        f"y {list(self.arena.y)}, got [{x}, {y}]"
                    )
        return self

    @property
    def namespace(self) -> str:
        return f"swarm/{self.ns_name}"

    @property
    def recording_id(self) -> str:
        """The rerun recording id every process of a run derives by itself (from the key namespace
        and the seed), so ``.rrd`` parts written on different hosts open as one recording."""
        return str(uuid.uuid5(RECORDING_NAMESPACE, f"{self.ns_name}/{self.seed}"))

    @property
    def ns_name(self) -> str:
        """The key space's name: ``network.namespace``, or the scenario's name."""
        return self.network.namespace or self.name

    @property
    def ros2_namespace(self) -> str:
        """The ROS 2 namespace of the run's topics (without the leading ``/``)."""
        from swarm.ros2.names import ros_name  # the ROS 2 layer only where it is asked for

        return self.ros2.namespace or ros_name(self.ns_name)

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.model_dump(mode="json", by_alias=True), sort_keys=False)


# ----------------------------------------------------------------------------- loading


def _yaml_lines(text: str) -> dict[tuple[str, ...], int]:
    """Map each dotted path of a YAML document to its 1-based line number."""
    lines: dict[tuple[str, ...], int] = {}
    try:
        root = yaml.compose(text)
    except yaml.YAMLError:
        return lines

    def walk(node: yaml.Node | None, path: tuple[str, ...]) -> None:
        if node is None:
            return
        lines[path] = node.start_mark.line + 1
        if isinstance(node, yaml.MappingNode):
            for k, v in node.value:
                walk(v, (*path, str(k.value)))
                lines[(*path, str(k.value))] = k.start_mark.line + 1
        elif isinstance(node, yaml.SequenceNode):
            for i, v in enumerate(node.value):
                walk(v, (*path, str(i)))

    walk(root, ())
    return lines


def apply_override(data: dict[str, Any], assignment: str) -> None:
    """Apply one ``dotted.key=value`` override in place; the value is parsed as YAML."""
    key, sep, raw = assignment.partition("=")
    if not sep or not key:
        raise ScenarioError(f"--set: expected KEY=VALUE, got {assignment!r}")
    try:
        value = yaml.safe_load(raw) if raw != "" else ""
    except yaml.YAMLError as exc:
        raise ScenarioError(f"--set {key}: expected a YAML value, got {raw!r} ({exc})") from exc
    parts = key.split(".")
    node: Any = data
    for i, part in enumerate(parts):
        last = i == len(parts) - 1
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise ScenarioError(
                    f"--set {key}: expected an index below {len(node)} at "
                    f"{'.'.join(parts[: i + 1])}, got {part!r}"
                )
            if last:
                node[int(part)] = value
            else:
                node = node[int(part)]
        elif isinstance(node, dict):
            if last:
                node[part] = value
            else:
                if node.get(part) is None:  # a section left out or null (e.g. faults.byzantine)
                    node[part] = {}
                node = node[part]
        else:
            raise ScenarioError(
                f"--set {key}: expected a mapping at {'.'.join(parts[:i])}, got {node!r}"
            )


def _format_errors(exc: ValidationError, lines: dict[tuple[str, ...], int]) -> list[str]:
    out = []
    for err in exc.errors():
        loc = tuple(str(p) for p in err["loc"] if not str(p).startswith(("function-", "literal[")))
        loc = tuple(p for p in loc if p not in {"tuple[float, float, float]", "list[tuple[float, float, float]]"})
        field = ".".join(loc) or "<scenario>"
        actual = err.get("input")
        if err["type"] == "extra_forbidden":
            msg = f"{field}: unknown key (expected one of the schema's keys), got {actual!r}"
        elif err["type"] == "missing":
            msg = f"{field}: expected a value, got nothing (required)"
        else:
            text = err["msg"].removeprefix("Value error, ").replace("Input should be", "expected")
            msg = f"{field}: {text}" if "got" in text else f"{field}: {text}, got {actual!r}"
        line = None
        for n in range(len(loc), -1, -1):
            if loc[:n] in lines:
                line = lines[loc[:n]]
                break
        if line is not None:
            msg += f" (line {line})"
        if msg not in out:
            out.append(msg)
    return out


def parse_scenario(text: str, overrides: list[str] | None = None, source: str = "<string>",
                   base_dir: Path | None = None) -> Scenario:
    """Parse and validate a scenario from YAML text plus ``KEY=VALUE`` overrides; a
    ``world.recording`` is read (paths relative to ``base_dir``, default the working folder) and
    gives the robots, the APs and the ticks."""
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{source}: expected valid YAML, got a parse error: {exc}") from exc
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ScenarioError(f"<scenario>: expected a mapping at the top level, got {type(data).__name__}")
    for assignment in overrides or []:
        apply_override(data, assignment)
    try:
        sc = Scenario.model_validate(data)
    except ValidationError as exc:
        raise ScenarioError(_format_errors(exc, _yaml_lines(text))) from None
    if sc.world.recording is not None:
        from swarm.recordings import recorded_scenario  # only scenarios that name a recording read one

        sc = recorded_scenario(sc, base_dir)
    return sc


def load_scenario(path: str | Path, overrides: list[str] | None = None) -> Scenario:
    """Read a scenario file; raise :class:`ScenarioError` naming every bad field."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(f"scenario: expected a readable file, got {str(p)!r} ({exc.strerror})") from exc
    return parse_scenario(text, overrides, source=str(p), base_dir=p.resolve().parent)
