"""Every zenoh key expression of the run (SPEC section 3), built in this one module."""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass

from swarm.errors import MessageError

ROLES = ("world", "agent", "logger", "router")
_ROBOT = re.compile(r"^r[0-9]{1,4}$")


@dataclass(frozen=True)
class KeySpace:
    """Key expressions under ``swarm/<scenario name>``."""

    name: str

    @property
    def ns(self) -> str:
        return f"swarm/{self.name}"

    def sense(self, robot: str) -> str:
        return f"{self.ns}/world/{robot}/sense"

    def history(self, robot: str) -> str:
        """The world's queryable of one robot's recent senses (``?since=<tick>``)."""
        return f"{self.ns}/world/{robot}/history"

    @property
    def all_history(self) -> str:
        return f"{self.ns}/world/*/history"

    @property
    def truth(self) -> str:
        return f"{self.ns}/world/truth"

    @property
    def truth_history(self) -> str:
        """The world's queryable of its recent truth messages (``?since=<tick>``)."""
        return f"{self.ns}/world/truth_history"

    @property
    def end(self) -> str:
        """The world's end-of-run mark."""
        return f"{self.ns}/world/end"

    def cmd(self, robot: str) -> str:
        return f"{self.ns}/agent/{robot}/cmd"

    def gossip(self, robot: str) -> str:
        return f"{self.ns}/agent/{robot}/gossip"

    def map(self, robot: str) -> str:
        """An agent's RSSI map summary (cooperative map alignment, README)."""
        return f"{self.ns}/agent/{robot}/map"

    @property
    def all_maps(self) -> str:
        return f"{self.ns}/agent/*/map"

    def estimate(self, robot: str) -> str:
        return f"{self.ns}/agent/{robot}/estimate"

    def estimate_history(self, robot: str) -> str:
        """An agent's queryable of its recent estimates (``?since=<tick>``)."""
        return f"{self.ns}/agent/{robot}/estimates"

    @property
    def all_estimate_history(self) -> str:
        return f"{self.ns}/agent/*/estimates"

    @property
    def all_cmds(self) -> str:
        return f"{self.ns}/agent/*/cmd"

    @property
    def all_gossip(self) -> str:
        return f"{self.ns}/agent/*/gossip"

    @property
    def all_estimates(self) -> str:
        return f"{self.ns}/agent/*/estimate"

    @property
    def world_all(self) -> str:
        return f"{self.ns}/world/**"

    def status(self, role: str, ident: str) -> str:
        """A process's status queryable (``swarm status``)."""
        return f"{self.ns}/status/{role}/{ident}"

    @property
    def all_status(self) -> str:
        return f"{self.ns}/status/*/*"

    def alive(self, role: str, ident: str) -> str:
        if role not in ROLES:
            raise ValueError(f"role: expected one of {ROLES}, got {role!r}")
        return f"{self.ns}/alive/{role}/{ident}"

    def alive_all(self, role: str | None = None) -> str:
        return f"{self.ns}/alive/{role}/*" if role else f"{self.ns}/alive/*/*"

    def robot_of(self, key: str, kind: str) -> str:
        """The robot id in ``NS/agent/<robot>/<kind>`` or ``NS/world/<robot>/<kind>`` (a run
        uses few keys: each is parsed once)."""
        return _robot_of(self.ns, str(key), kind)

    def role_of_alive(self, key: str) -> tuple[str, str]:
        parts = str(key).split("/")
        if len(parts) < 4 or parts[-3] != "alive":
            raise MessageError(f"key: expected {self.ns}/alive/<role>/<id>, got {key!r}")
        return parts[-2], parts[-1]


@functools.lru_cache(maxsize=4096)
def _robot_of(ns: str, key: str, kind: str) -> str:
    parts = key.split("/")
    base = ns.split("/")
    if (
        len(parts) != len(base) + 3
        or parts[: len(base)] != base
        or parts[-1] != kind
        or not _ROBOT.match(parts[-2])
    ):
        raise MessageError(f"key: expected {ns}/<role>/<robot>/{kind}, got {key!r}")
    return parts[-2]
