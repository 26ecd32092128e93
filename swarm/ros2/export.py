"""``swarm export RUN_DIR [--out DIR]``: a run folder as a rosbag2 in MCAP storage (SPEC section 7).

Every row of ``estimates.csv``, ``ap_estimates.csv`` and the odometry of ``sense.csv`` becomes the
message the live agents publish (:mod:`swarm.ros2.wire`, same topics, types and frames), stamped
with the run's clock (tick x dt); ``truth.csv`` becomes ``/tf`` (``world`` -> ``<robot>/base_link``)
and the true start poses ``/tf_static`` (``world`` -> ``<robot>/odom``), so RViz or Foxglove with
fixed frame ``world`` draws every estimate where it belongs. Written by ``rosbags`` (its rosbag2
writer, MCAP storage, ``metadata.yaml``), read back by ``ros2 bag play``, Foxglove and ``rerun``.
"""

from __future__ import annotations

import csv
import heapq
from collections import defaultdict
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, Literal

from rosbags.rosbag2 import StoragePlugin, Writer

from swarm.errors import InputError
from swarm.evaluation import RUN_FILES
from swarm.ros2 import wire
from swarm.ros2.names import Topics, odom_frame
from swarm.scenario import load_scenario

BAG_VERSION: Literal[9] = 9
TF_TOPIC, TF_STATIC_TOPIC = "/tf", "/tf_static"
Message = tuple[int, str, str, Any]


def _rows(path: Path) -> Iterator[dict[str, str]]:
    if not path.exists():
        return
    with path.open(newline="", encoding="utf-8") as f:
        yield from csv.DictReader(f)


def _ns(tick: str, dt: float) -> int:
    return wire.stamp_ns_of(int(tick) * dt)


def _odometry(run: Path, topics: Topics, dt: float) -> Iterator[Message]:
    seen: set[tuple[str, str]] = set()
    for r in _rows(run / "sense.csv"):  # one row per AP: the odometry once per tick and robot
        if (r["tick"], r["robot"]) not in seen:
            seen.add((r["tick"], r["robot"]))
            ns = _ns(r["tick"], dt)
            yield ns, topics.odom(r["robot"]), wire.ODOMETRY, wire.odometry(
                ns, r["robot"], float(r["odom_x"]), float(r["odom_y"]), float(r["odom_theta"]))


def _estimates(run: Path, name: str, dt: float, topic: Callable[[dict[str, str]], str],
               observer: str) -> Iterator[Message]:
    for r in _rows(run / name):
        ns, cov = _ns(r["tick"], dt), (float(r["cov_xx"]), float(r["cov_xy"]), float(r["cov_yy"]))
        yield ns, topic(r), wire.POSE_COV, wire.pose_cov(ns, odom_frame(r[observer]), float(r["x"]), float(r["y"]), cov)


def _tf(run: Path, dt: float) -> Iterator[Message]:
    """``truth.csv`` (in tick order) as one TFMessage per tick."""
    tick: str | None = None
    robots: dict[str, tuple[float, float, float]] = {}
    for r in [*_rows(run / "truth.csv"), None]:
        if r is None or (tick is not None and r["tick"] != tick):
            if tick is not None:
                yield _ns(tick, dt), TF_TOPIC, wire.TF, wire.tf(_ns(tick, dt), robots)
            robots = {}
        if r is not None:
            tick = r["tick"]
            robots[r["robot"]] = (float(r["x"]), float(r["y"]), float(r["theta"]))


def _messages(run: Path, topics: Topics, dt: float) -> Iterator[Message]:
    """``(stamp ns, topic, type, message)`` of every row in time order (each CSV is in tick order,
    SPEC section 5: merged, not sorted in memory)."""
    return heapq.merge(
        _odometry(run, topics, dt),
        _estimates(run, "ap_estimates.csv", dt, lambda r: topics.ap(r["robot"], r["ap"]), "robot"),
        _estimates(run, "estimates.csv", dt, lambda r: topics.neighbor(r["observer"], r["target"]), "observer"),
        _tf(run, dt), key=lambda m: m[0])


def _starts(run: Path) -> dict[str, tuple[float, float, float]]:
    """Each robot's first true pose: where its odometry frame sits in the world."""
    out: dict[str, tuple[float, float, float]] = {}
    for r in _rows(run / "truth.csv"):
        out.setdefault(r["robot"], (float(r["x"]), float(r["y"]), float(r["theta"])))
    return out


def export(run: Path, out: Path | None = None) -> tuple[Path, dict[str, int]]:
    """Write the bag; returns its folder and the message count per topic."""
    missing = [f for f in RUN_FILES if not (run / f).exists()]
    if missing:
        raise InputError(f"RUN_DIR: expected a run folder with {', '.join(RUN_FILES)}, "
                         f"got {str(run)!r} without {', '.join(missing)}")
    sc = load_scenario(run / "scenario.yaml", [])
    bag = out if out is not None else run / "rosbag2"
    if bag.exists():
        raise InputError(f"--out: expected a folder that does not exist yet (rosbag2 writes a new one), "
                         f"got {str(bag)!r}")
    topics = Topics(sc.ros2_namespace)
    counts: dict[str, int] = defaultdict(int)
    with Writer(bag, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP) as w:
        conns: dict[str, Any] = {}

        def put(stamp: int, topic: str, msgtype: str, msg: Any) -> None:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, msgtype, typestore=wire.STORE)
            w.write(conns[topic], stamp, wire.encode(msg, msgtype))
            counts[topic] += 1

        put(0, TF_STATIC_TOPIC, wire.TF, wire.tf(0, _starts(run), child=odom_frame))
        for stamp, topic, msgtype, msg in _messages(run, topics, sc.dt):
            put(stamp, topic, msgtype, msg)
    return bag, dict(counts)


def main(run: Path, out: Path | None) -> int:
    bag, counts = export(run, out)
    print(f"wrote {bag} ({sum(counts.values())} messages on {len(counts)} topics)")
    return 0
