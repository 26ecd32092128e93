"""ROS 2 names of a run (SPEC section 7): topics, frames, name mangling. Pure and light (no
rosbags), so the scenario can name its namespace without loading the message types."""

from __future__ import annotations

import re
from dataclasses import dataclass

_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def mangle(name: str) -> str:
    """A ROS name inside one liveliness key chunk: every ``/`` becomes ``%``."""
    return name.replace("/", "%")


def ros_name(text: str) -> str:
    """A valid ROS 2 name token from a scenario name (``-`` -> ``_``, no leading digit)."""
    name = text.replace("-", "_")
    return name if _NAME.match(name) else f"swarm_{name}"


def odom_frame(robot: str) -> str:
    return f"{robot}/odom"


def base_frame(robot: str) -> str:
    return f"{robot}/base_link"


@dataclass(frozen=True)
class Topics:
    """The topics of a run under its ROS 2 namespace ``/<namespace>``."""

    namespace: str

    def odom(self, robot: str) -> str:
        return f"/{self.namespace}/{robot}/odom"

    def ap(self, robot: str, ap: str) -> str:
        return f"/{self.namespace}/{robot}/ap/{ap}"

    def neighbor(self, robot: str, target: str) -> str:
        return f"/{self.namespace}/{robot}/neighbors/{target}"


def default_odom_topic(robot: str) -> str:
    return f"/{robot}/odom"


def default_rssi_prefix(robot: str) -> str:
    return f"/{robot}/rssi"
