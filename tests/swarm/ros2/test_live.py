"""ROS 2 out and in, live (SPEC section 7): real processes on loopback through ``swarm router``,
and outside zenoh sessions that know nothing of the agents' code but rmw_zenoh's wire format."""

from __future__ import annotations

import threading
from collections import defaultdict
from pathlib import Path

import pytest
import zenoh

from swarm.ros2 import wire
from swarm.transport import Endpoints, make_config
from tests.procs import start, stop_all
from tests.swarm.ros2.conftest import DT, NS2, PAPER, SETS, TICKS, client, read_rows, wait_alive

pytestmark = [pytest.mark.integration, pytest.mark.timeout(600)]
class Probe:
    """An outside client of the router: every ROS 2 sample of domain 0 and every rmw_zenoh
    liveliness token, as heard."""

    def __init__(self, entry: str) -> None:
        self.session = zenoh.open(make_config(Endpoints("client", (), (entry,), False)))
        self.samples: dict[str, list[tuple[bytes, bytes | None]]] = defaultdict(list)
        self.tokens: set[str] = set()
        self._lock = threading.Lock()
        self._sub = self.session.declare_subscriber("0/**", self._on)
        self._lv = self.session.liveliness().declare_subscriber("@ros2_lv/0/**", self._on_token, history=True)

    def _on(self, s: zenoh.Sample) -> None:
        with self._lock:
            att = s.attachment.to_bytes() if s.attachment is not None else None
            self.samples[str(s.key_expr)].append((s.payload.to_bytes(), att))

    def _on_token(self, s: zenoh.Sample) -> None:
        if s.kind == zenoh.SampleKind.PUT:
            with self._lock:
                self.tokens.add(str(s.key_expr))

    def close(self) -> None:
        self._sub.undeclare()
        self._lv.undeclare()
        self.session.close()


def test_agents_publish_rmw_zenoh_topics_an_outside_session_decodes(router: str, tmp_path: Path) -> None:
    probe = Probe(router)
    out = tmp_path / "run"
    out.mkdir()
    scen = [str(PAPER), *SETS]
    procs = [start(["agent", *scen, "--robot", f"r{k}", *client(router)], tmp_path / f"agent-r{k}.log")
             for k in range(3)]
    try:
        procs.append(start(["logger", *scen, "--out", str(out), *client(router)], tmp_path / "logger.log"))
        world = start(["world", *scen, *client(router), "--wait-logger"], tmp_path / "world.log")
        procs.append(world)
        assert world.wait(timeout=400) == 0, (tmp_path / "world.log").read_text()[-2000:]
        for p in procs:
            assert p.wait(timeout=120) == 0
    finally:
        stop_all(procs)
        probe.close()
    topic = f"/{NS2}/r0/neighbors/r1"
    key = ("0/paper_3robots/r0/neighbors/r1/geometry_msgs::msg::dds_::PoseWithCovarianceStamped_/"
           "RIHS01_26432f9803e43727d3c8f668d1fdb3c630f548af631e2f4e31382371bfea3b6e")
    assert wire.topic_key(0, topic, wire.POSE_COV) == key
    got = probe.samples[key]
    rows = [r for r in read_rows(out / "estimates.csv") if r["observer"] == "r0" and r["target"] == "r1"]
    assert len(got) == len(rows) > TICKS // 2
    seqs, gids = [], set()
    for (payload, att), row in zip(got, rows, strict=True):
        assert payload[:4] == b"\x00\x01\x00\x00"
        assert att is not None and len(att) == 33 and att[16] == 16
        seq, _, gid = wire.parse_attachment(att)
        seqs.append(seq)
        gids.add(gid)
        m = wire.decode(payload, wire.POSE_COV)
        tick = round((m.header.stamp.sec + m.header.stamp.nanosec / 1e9) / DT)
        assert tick == int(row["tick"]) and m.header.frame_id == "r0/odom"
        c = m.pose.covariance
        assert (m.pose.pose.position.x, m.pose.pose.position.y) == (float(row["x"]), float(row["y"]))
        assert (c[0], c[1], c[6], c[7]) == (float(row["cov_xx"]), float(row["cov_xy"]), float(row["cov_xy"]),
                                            float(row["cov_yy"]))
        assert c[35] == wire.UNKNOWN_VAR
    assert seqs == list(range(1, len(rows) + 1)) and len(gids) == 1
    # odometry and every AP estimate too, one sample per tick of the run
    assert len(probe.samples[wire.topic_key(0, f"/{NS2}/r2/odom", wire.ODOMETRY)]) == TICKS
    aps = [r for r in read_rows(out / "ap_estimates.csv") if r["robot"] == "r1"]
    assert len(probe.samples[wire.topic_key(0, f"/{NS2}/r1/ap/ap0", wire.POSE_COV)]) == len(aps)
    nodes = [t for t in probe.tokens if t.endswith(f"/NN/%/%{NS2}/r0")]
    assert len(nodes) == 1
    zid = nodes[0].split("/")[2]
    assert nodes[0] == f"@ros2_lv/0/{zid}/0/0/NN/%/%{NS2}/r0"
    pubs = [t for t in probe.tokens if f"/MP/%/%{NS2}/r0/%{NS2}%r0%neighbors%r1/" in t]
    assert len(pubs) == 1 and pubs[0].startswith(f"@ros2_lv/0/{zid}/0/")
    assert pubs[0].endswith(f"/{wire.dds_type(wire.POSE_COV)}/{wire.type_hash(wire.POSE_COV)}/{wire.DEFAULT_QOS}")


def _play_sense_csv(session: zenoh.Session, sense_csv: Path) -> None:
    """A run's ``sense.csv`` as a robot's ROS 2 drivers would publish it: per tick and robot each
    AP's RSSI (Float32), the compass (Float32) and then the odometry stamped tick x dt."""
    from swarm.ros2.node import Ros2Node

    by_tick: dict[int, dict[str, list[dict[str, str]]]] = defaultdict(lambda: defaultdict(list))
    for r in read_rows(sense_csv):
        by_tick[int(r["tick"])][r["robot"]].append(r)
    nodes: dict[str, Ros2Node] = {}
    for tick in sorted(by_tick):
        for robot, rows in sorted(by_tick[tick].items()):
            node = nodes.setdefault(robot, Ros2Node(session, 0, "", f"{robot}_driver"))
            for r in rows:
                node.publish(f"/{robot}/rssi/{r['ap']}", wire.FLOAT32, wire.float32(float(r["rssi"])))
            node.publish(f"/{robot}/heading", wire.FLOAT32, wire.float32(float(rows[0]["compass"])))
            o = rows[0]
            node.publish(f"/{robot}/odom", wire.ODOMETRY, wire.odometry(
                wire.stamp_ns_of(tick * DT), robot, float(o["odom_x"]), float(o["odom_y"]), float(o["odom_theta"])))
    for n in nodes.values():
        n.close()


def test_agents_fed_only_through_ros2_topics_give_the_runs_ap_estimates(router: str, tmp_path: Path) -> None:
    from swarm.experiments.offline import simulate
    from swarm.scenario import load_scenario

    ref = tmp_path / "ref"
    ref.mkdir()
    simulate(load_scenario(PAPER, [s for s in SETS if s != "--set"]), ref)
    probe = Probe(router)
    scen = [str(PAPER), *SETS]
    robots = ["r0", "r1", "r2"]
    procs = [start(["agent", *scen, "--robot", r, *client(router), "--sense", "ros2", "--heading-topic",
                    f"/{r}/heading"], tmp_path / f"agent-{r}.log") for r in robots]
    try:
        wait_alive(probe.session, robots)
        _play_sense_csv(probe.session, ref / "sense.csv")
        for r, p in zip(robots, procs, strict=True):
            assert p.wait(timeout=400) == 0, (tmp_path / f"agent-{r}.log").read_text()[-2000:]
    finally:
        stop_all(procs)
        probe.close()
    worst = 0.0
    for r in robots:
        want = [row for row in read_rows(ref / "ap_estimates.csv") if row["robot"] == r]
        got = probe.samples[wire.topic_key(0, f"/{NS2}/{r}/ap/ap0", wire.POSE_COV)]
        assert len(got) == len(want) > TICKS // 2
        for (payload, _), row in zip(got, want, strict=True):
            m = wire.decode(payload, wire.POSE_COV)
            assert round((m.header.stamp.sec + m.header.stamp.nanosec / 1e9) / DT) == int(row["tick"])
            worst = max(worst, abs(m.pose.pose.position.x - float(row["x"])), abs(m.pose.pose.position.y - float(row["y"])))
    # equal: Float32 RSSI (ROS 2's message) moves a reading by < 1e-5 dB, and an estimate goes out
    # rounded to 0.1 mm (deterministic for the seed)
    assert worst == 0.0, worst
