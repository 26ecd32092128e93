"""``swarm status --connect ENDPOINT [SCENARIO]``: the live processes of a run, like ``ros2 node list``.

Liveliness says who is up; each process also answers a status queryable,
``NS/status/<role>/<id>``, with its host, pid, current tick and uptime (:func:`serve`). Without a
scenario every run reachable through the endpoint is listed (``swarm/*``).
"""

from __future__ import annotations

import json
import os
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass

import zenoh

from swarm.errors import ProcessFailure
from swarm.keys import KeySpace
from swarm.transport import JSON, Endpoints, open_session, query_all

STATUS_QUERY_S = 3.0
ROLE_ORDER = {"router": 0, "world": 1, "logger": 2, "agent": 3}


def serve(session: zenoh.Session, keys: KeySpace, role: str, ident: str,
          tick: Callable[[], int | None]) -> zenoh.Queryable:
    """Answer ``NS/status/<role>/<id>`` (read from zenoh's thread: ``tick`` must be cheap)."""
    started = time.monotonic()
    host, pid = socket.gethostname(), os.getpid()

    def on_query(query: zenoh.Query) -> None:
        body = {"v": 1, "role": role, "id": ident, "host": host, "pid": pid, "tick": tick(),
                "up_s": round(time.monotonic() - started, 1)}
        query.reply(keys.status(role, ident), json.dumps(body), encoding=JSON)

    return session.declare_queryable(keys.status(role, ident), on_query)


@dataclass(frozen=True)
class Node:
    namespace: str
    role: str
    ident: str
    alive: bool
    host: str = "?"
    pid: int | None = None
    tick: int | None = None
    up_s: float | None = None


def _int_or_none(v: object) -> int | None:
    """A status reply's integer field (a peer's JSON: anything else shows as unknown)."""
    return v if isinstance(v, int) and not isinstance(v, bool) else None


def _float_or_none(v: object) -> float | None:
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else None


def collect(session: zenoh.Session, ns: str, timeout: float = STATUS_QUERY_S) -> list[Node]:
    """Every process with a liveliness token under ``ns`` (``swarm/<name>`` or ``swarm/*``),
    with what its status queryable says (a process that does not answer is listed as ``?``)."""
    tokens = set()
    for r in session.liveliness().get(f"{ns}/alive/*/*", timeout=timeout):
        if r.ok is not None:
            parts = str(r.ok.key_expr).split("/")
            tokens.add(("/".join(parts[:-3]), parts[-2], parts[-1]))
    details: dict[tuple[str, str, str], dict[str, object]] = {}
    for key, payload in query_all(session, f"{ns}/status/*/*", timeout):
        parts = key.split("/")
        try:
            details[("/".join(parts[:-3]), parts[-2], parts[-1])] = json.loads(payload)
        except ValueError:
            continue  # not ours: skipped, as any malformed message
    nodes = []
    for k in sorted(tokens | set(details), key=lambda k: (k[0], ROLE_ORDER.get(k[1], 9), _num(k[2]))):
        d = details.get(k, {})
        nodes.append(Node(k[0], k[1], k[2], k in tokens, str(d.get("host", "?")),
                          _int_or_none(d.get("pid")), _int_or_none(d.get("tick")), _float_or_none(d.get("up_s"))))
    return nodes


def _num(ident: str) -> tuple[str, int]:
    head = ident.rstrip("0123456789")
    return head, int(ident[len(head):] or 0)


def table(nodes: list[Node]) -> str:
    from rich.console import Console
    from rich.table import Table

    t = Table("namespace", "role", "id", "host", "pid", "tick", "up (s)", "alive")
    for n in nodes:
        t.add_row(n.namespace, n.role, n.ident, n.host, str(n.pid or "?"),
                  "" if n.tick is None else str(n.tick), "" if n.up_s is None else f"{n.up_s:.1f}",
                  "yes" if n.alive else "no (answered, no token)")
    console = Console(width=120, record=True)
    with console.capture() as cap:
        console.print(t)
    return cap.get()


def main(ep: Endpoints, ns: str, as_json: bool) -> int:
    try:
        with open_session(ep) as session:
            nodes = collect(session, ns)
    except zenoh.ZError as exc:
        raise ProcessFailure("status", f"expected a zenoh node at {', '.join(ep.connect)}, got: {exc}") from exc
    if as_json:
        print(json.dumps([n.__dict__ for n in nodes], indent=1))
    else:
        print(table(nodes) if nodes else f"no live swarm process under {ns}")
    return 0 if nodes else 1
