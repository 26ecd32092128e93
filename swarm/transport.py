"""zenoh session setup: a :class:`zenoh.Config` from the scenario's ``network`` section.

The topology is configuration only: ``mode: peer`` (a mesh: every process connects to the entry
endpoint and gossip-scouting links the rest) or ``mode: client`` (everything through a router).
A user's JSON5 zenoh config file, when given, is the base and the scenario's values are applied
on top of it.
"""

from __future__ import annotations

import json
import logging
import random
import socket
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from swarm.certs import NodeFiles
from swarm.errors import InputError
from swarm.messages import MAX_PAYLOAD_BYTES
from swarm.scenario import Network

log = logging.getLogger(__name__)

# Control traffic must not be lost silently under load (zenoh's default is DROP).
CONGESTION = zenoh.CongestionControl.BLOCK
RELIABILITY = zenoh.Reliability.RELIABLE
JSON = zenoh.Encoding.APPLICATION_JSON


@dataclass(frozen=True)
class Endpoints:
    """Where one process listens and what it connects to, plus its zenoh mode."""

    mode: str = "peer"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    multicast: bool = False
    config_file: str | None = None
    extra: dict[str, object] = field(default_factory=dict)
    tls: NodeFiles | None = None  # mutual TLS with these files; tcp/ locators become tls/


def endpoints_from(
    network: Network,
    *,
    mode: str | None = None,
    listen: list[str] | None = None,
    connect: list[str] | None = None,
    config_file: str | None = None,
) -> Endpoints:
    """Scenario ``network`` section with command-line overrides applied (None = keep)."""
    return Endpoints(
        mode=mode or network.mode,
        listen=tuple(network.listen if listen is None else listen),
        connect=tuple(network.connect if connect is None else connect),
        multicast=network.multicast,
        config_file=config_file,
    )


# zenoh's buffers per link, bounded in bytes (README "The logger loses nothing"): out, at most 18 batches of 64 KiB
# queued over the priorities (zenoh 1.x's defaults, pinned here); in, one message of at most
# 2 MiB reassembled (1 GiB by default; 8x the largest payload a receiver accepts)
LINK_BATCH_BYTES = 65535
LINK_BUFFERS: dict[str, object] = {
    "transport/link/tx/batch_size": LINK_BATCH_BYTES,
    "transport/link/tx/queue/size": {"control": 1, "real_time": 1, "interactive_high": 1, "interactive_low": 1,
                                     "data_high": 2, "data": 4, "data_low": 4, "background": 4},
    "transport/link/rx/max_message_size": 8 * MAX_PAYLOAD_BYTES,
}
# A link silent for LEASE_MS closes its session (keep-alives every quarter of it), and a client
# tries its endpoints again every RETRY_MS: a host whose cable is out for 5 s reconnects within a
# quarter second of its return and heals from the histories. zenoh's defaults (10 s, and retries
# backing off from 1 s to 4 s) kept the session open through the cut, and TCP's retransmission
# backoff then held the agent 1.8-2.3 s after the link came back (README "Cut links").
LEASE_MS = 3000
RETRY_MS = 250
LINK_TIMING: dict[str, object] = {
    "transport/link/tx/lease": LEASE_MS,
    "connect/retry": {"period_init_ms": RETRY_MS, "period_max_ms": RETRY_MS, "period_increase_factor": 2},
}


def make_config(ep: Endpoints) -> zenoh.Config:
    """Build the zenoh configuration of one process."""
    if ep.config_file:
        path = Path(ep.config_file)
        if not path.is_file():
            raise InputError(f"--zenoh-config: expected a JSON5 file, got {str(path)!r} (not found)")
        try:
            conf = zenoh.Config.from_file(str(path))
        except zenoh.ZError as exc:
            raise InputError(f"--zenoh-config: expected a valid zenoh config, got {exc}") from exc
    else:
        conf = zenoh.Config()
        # zenoh's shared-memory transport puts every message above 3 KB in the sender's 16 MB pool,
        # which every local receiver maps: at 50 robots the router and the logger held all 50
        # pools (1 GB resident each) for no gain at our message sizes, and robots on their own
        # hosts never share memory. A user's config file decides for itself.
        conf.insert_json5("transport/shared_memory/enabled", "false")
        for key, value in (LINK_BUFFERS | LINK_TIMING).items():
            conf.insert_json5(key, json.dumps(value))
    if ep.mode not in {"peer", "client", "router"}:
        raise InputError(f"mode: expected peer, client or router, got {ep.mode!r}")
    conf.insert_json5("mode", json.dumps(ep.mode))
    conf.insert_json5("listen/endpoints", json.dumps([as_tls(x) if ep.tls else x for x in ep.listen]))
    conf.insert_json5("connect/endpoints", json.dumps([as_tls(x) if ep.tls else x for x in ep.connect]))
    if ep.tls is not None:
        _tls(conf, ep.tls)
    conf.insert_json5("scouting/multicast/enabled", json.dumps(ep.multicast))
    # Retry connecting forever (at RETRY_MS unless a config file says otherwise): the entry node
    # may start after us.
    conf.insert_json5("connect/timeout_ms", "-1")
    conf.insert_json5("connect/exit_on_failure", "false")
    for key, value in ep.extra.items():
        conf.insert_json5(key, json.dumps(value))
    return conf


def as_tls(locator: str) -> str:
    """``tcp/HOST:PORT`` as ``tls/HOST:PORT`` (other locators unchanged)."""
    return "tls/" + locator[4:] if locator.startswith("tcp/") else locator


def _tls(conf: zenoh.Config, files: NodeFiles) -> None:
    """Mutual TLS both ways: this node presents its certificate when it listens and when it
    connects, trusts only the run's CA, and checks the peer's name against the endpoint's host."""
    for f in (files.ca, files.cert, files.key):
        if not f.is_file():
            raise InputError(f"security.certs: expected {f.name} (made by `swarm certs`), got no file {str(f)!r}")
    tls = {"root_ca_certificate": str(files.ca), "listen_certificate": str(files.cert),
           "listen_private_key": str(files.key), "connect_certificate": str(files.cert),
           "connect_private_key": str(files.key), "enable_mtls": True, "verify_name_on_connect": True}
    for key, value in tls.items():
        conf.insert_json5(f"transport/link/tls/{key}", json.dumps(value))


def open_session(ep: Endpoints) -> zenoh.Session:
    """Open a zenoh session; use it in a ``with`` block."""
    zenoh.try_init_log_from_env()
    return zenoh.open(make_config(ep))


# Listening ports are picked below the kernel's ephemeral range: a port 0 resolution gives one
# inside it, and between the pick and the listen an outgoing connection could take it as its
# source port (seen: a world's three restarts all "Address already in use")
LISTEN_PORT_LOW = 20000
EPHEMERAL_RANGE = Path("/proc/sys/net/ipv4/ip_local_port_range")
PORT_TRIES = 50
_RNG = random.SystemRandom()  # not the seeded module state: concurrent runs must not pick alike


def _ephemeral_low() -> int:
    try:
        return int(EPHEMERAL_RANGE.read_text().split()[0])
    except (OSError, ValueError, IndexError):  # not Linux: the IANA dynamic range
        return 49152


def free_tcp_locator(host: str = "127.0.0.1") -> str:
    """A ``tcp/host:port`` locator on a port that is free right now, below the ephemeral range
    when there is room (else port 0 resolution)."""
    high = _ephemeral_low()
    for _ in range(PORT_TRIES if high > LISTEN_PORT_LOW else 0):
        port = _RNG.randrange(LISTEN_PORT_LOW, high)
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            try:
                s.bind((host, port))
            except OSError:
                continue
            return f"tcp/{host}:{port}"
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return f"tcp/{host}:{s.getsockname()[1]}"


def resolve_port_zero(locators: list[str] | tuple[str, ...]) -> list[str]:
    """Replace ``tcp/HOST:0`` by a concrete free port so the endpoint can be advertised."""
    out = []
    for loc in locators:
        if loc.startswith("tcp/") and loc.endswith(":0"):
            host = loc[4:].rsplit(":", 1)[0].strip("[]")
            out.append(free_tcp_locator(host))
        else:
            out.append(loc)
    return out


FIFO_CAPACITY = 100_000  # samples a pulled subscriber holds; full, zenoh waits (nothing is dropped)


def declare_pulled(session: zenoh.Session, key: str, capacity: int = FIFO_CAPACITY,
                   remote_only: bool = False) -> zenoh.Subscriber:
    """A subscriber whose samples wait in zenoh's FIFO until pulled (``try_recv``): no Python
    callback thread per sample (see :meth:`swarm.inbox.Inbox.pull`). ``remote_only``: not this
    session's own publications (an agent's own gossip)."""
    origin = zenoh.Locality.REMOTE if remote_only else zenoh.Locality.ANY
    return session.declare_subscriber(key, zenoh.handlers.FifoChannel(capacity), allowed_origin=origin)


def declare_pub(session: zenoh.Session, key: str, encoding: zenoh.Encoding = JSON) -> zenoh.Publisher:
    """A reliable, blocking publisher, JSON unless told (control traffic: never dropped silently)."""
    return session.declare_publisher(
        key, encoding=encoding, congestion_control=CONGESTION, reliability=RELIABILITY
    )


HISTORY_QUERY_S = 10.0  # how long a restarted process waits for the history replies


def query_all(session: zenoh.Session, selector: str, timeout: float = HISTORY_QUERY_S) -> list[tuple[str, bytes]]:
    """Every reply of a query as ``(key, payload)``, errors skipped. Consolidation is off: many
    replies share one key (the default would keep only the last one per key)."""
    replies = session.get(selector, consolidation=zenoh.ConsolidationMode.NONE, timeout=timeout)
    return [(str(r.ok.key_expr), r.ok.payload.to_bytes()) for r in replies if r.ok is not None]
