"""``swarm export``: a run folder as a rosbag2 (MCAP), read back by rosbags and by rerun."""

from __future__ import annotations

import csv
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest
from rosbags.rosbag2 import Reader

from swarm.cli import main
from swarm.experiments.offline import run_folder
from swarm.ros2 import wire
from swarm.scenario import load_scenario
from tests.conftest import SCENARIOS

TICKS = 40


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("run")
    run_folder(load_scenario(SCENARIOS / "paper_3robots.yaml", [f"ticks={TICKS}", "metrics.warmup_ticks=5"]), out)
    return out


@pytest.fixture(scope="module")
def bag(run: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("bag") / "bag"
    assert main(["export", str(run), "--out", str(out)]) == 0
    return out


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def test_one_pose_with_covariance_per_estimates_row(run: Path, bag: Path) -> None:
    rows = _rows(run / "estimates.csv")
    assert "storage_identifier: mcap" in (bag / "metadata.yaml").read_text()
    got: dict[str, list[tuple[int, object]]] = {}
    with Reader(bag) as reader:
        for conn, stamp, raw in reader.messages():
            got.setdefault(conn.topic, []).append((stamp, wire.STORE.deserialize_cdr(raw, conn.msgtype)))
            if conn.topic.startswith("/paper_3robots/"):
                assert conn.msgtype in (wire.POSE_COV, wire.ODOMETRY)
    by_topic: dict[str, list[dict[str, str]]] = {}
    for r in rows:
        by_topic.setdefault(f"/paper_3robots/{r['observer']}/neighbors/{r['target']}", []).append(r)
    assert len(rows) > 0
    for topic, want in by_topic.items():
        assert len(got[topic]) == len(want)
        for (stamp, m), r in zip(got[topic], want, strict=True):
            assert stamp == wire.stamp_ns_of(int(r["tick"]) * 0.033) == m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
            assert m.header.frame_id == f"{r['observer']}/odom"
            c = m.pose.covariance
            assert (m.pose.pose.position.x, m.pose.pose.position.y) == (float(r["x"]), float(r["y"]))
            assert (c[0], c[1], c[7]) == (float(r["cov_xx"]), float(r["cov_xy"]), float(r["cov_yy"]))
    assert len(got["/tf"]) == TICKS and len(got["/tf"][0][1].transforms) == 3
    assert {t.child_frame_id for t in got["/tf_static"][0][1].transforms} == {"r0/odom", "r1/odom", "r2/odom"}
    odom = Counter(t for t in got if t.endswith("/odom"))
    assert sorted(odom) == [f"/paper_3robots/r{k}/odom" for k in range(3)]
    assert all(len(got[t]) == TICKS for t in odom)
    assert len(got["/paper_3robots/r0/ap/ap0"]) == sum(r["robot"] == "r0" for r in _rows(run / "ap_estimates.csv"))
    stamps = [s for v in got.values() for s, _ in v]
    assert max(stamps) == wire.stamp_ns_of((TICKS - 1) * 0.033)


def test_rerun_checks_and_converts_the_bag(bag: Path, tmp_path: Path) -> None:
    from rerun.chunk import RrdReader

    rerun = str(Path(sys.executable).with_name("rerun"))
    mcap = next(bag.glob("*.mcap"))
    check = subprocess.run([rerun, "mcap", "check", str(mcap)], capture_output=True, text=True, timeout=120)
    assert check.returncode == 0, check.stderr
    assert "/paper_3robots/r0/neighbors/r1" in check.stdout and "error" not in check.stdout.lower()
    rrd = tmp_path / "bag.rrd"
    conv = subprocess.run([rerun, "mcap", "convert", str(mcap), "-o", str(rrd)], capture_output=True, text=True,
                          timeout=120)
    assert conv.returncode == 0, conv.stderr
    assert RrdReader(rrd).recordings()


def test_export_refuses_a_folder_that_is_not_a_run_or_an_existing_bag(run: Path, bag: Path, tmp_path: Path,
                                                                        capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["export", str(tmp_path)]) == 2
    assert "estimates.csv" in capsys.readouterr().err
    assert main(["export", str(run), "--out", str(bag)]) == 2
    assert "does not exist yet" in capsys.readouterr().err
