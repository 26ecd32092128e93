"""``swarm run`` of a recording (scenario ``world.recording``): the world plays the readings into
zenoh, the agents are the usual processes, and the final estimates equal ``swarm replay``'s."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from swarm.experiments.replay import replay
from swarm.scenario import load_scenario
from tests.conftest import BLE_DATA

pytestmark = pytest.mark.integration
TRACKS = ("straight_04", "rectangular_with_rotation", "zigzagging_without_rotation")
ROWS = 330  # about 30 packets a track: a short real recording


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("rec")
    for t in TRACKS:
        lines = (BLE_DATA / "tracks" / f"{t}.csv").read_text().splitlines()[: ROWS + 1]
        (d / f"{t}.csv").write_text("\n".join(lines) + "\n")
    files = ", ".join(f"{t}.csv" for t in TRACKS)
    (d / "ble.yaml").write_text(f"""name: ble-short
dt: 0.2
arena: {{x: [0.0, 18.0], y: [0.0, 18.0]}}
metrics: {{warmup_ticks: 5}}
world:
  recording: {{files: [{files}], starts: {BLE_DATA / 'starts.csv'}, aps: {BLE_DATA / 'aps.csv'}}}
""")
    out = d / "run"
    res = subprocess.run([sys.executable, "-m", "swarm.cli", "run", str(d / "ble.yaml"), "--out", str(out), "--quiet"],
                         capture_output=True, text=True, timeout=600, check=False)
    assert res.returncode == 0, res.stderr[-3000:] + res.stdout[-3000:]
    return out


def _rows(p: Path) -> list[dict[str, str]]:
    with p.open() as f:
        return list(csv.DictReader(f))


@pytest.mark.timeout(900)
def test_recorded_run_final_estimates_equal_replay(recorded: Path) -> None:
    sc = load_scenario(recorded / "scenario.yaml")
    assert sc.robots.count == 3 and len(sc.access_points) == 12 and sc.agent.behavior == "recorded"
    res = replay(sc)
    names = dict(zip([f"r{k}" for k in range(3)], sorted(TRACKS), strict=True))
    last: dict[tuple[str, str], dict[str, str]] = {}
    for r in _rows(recorded / "ap_estimates.csv"):
        last[(r["robot"], r["ap"])] = r  # canonical order: the last row of a pair is its last tick
    assert len(last) == 3 * 12
    for (rid, ap), r in last.items():
        want = res.robots[names[rid]]["aps"][ap]
        # the wire rounds positions to 0.1 mm and covariances to 4 significant digits
        assert float(r["x"]) == pytest.approx(want["x"], abs=1e-4)
        assert float(r["y"]) == pytest.approx(want["y"], abs=1e-4)
        assert float(r["cov_xx"]) == pytest.approx(want["cov"][0], rel=1e-3)
    assert res.robots[names["r0"]]["samples"] == json.loads((recorded / "logs" / "agent-r0.stats.json").read_text())["samples"]


def test_recorded_run_truth_is_start_plus_odometry(recorded: Path) -> None:
    starts = {r["robot"]: (float(r["x_m"]), float(r["y_m"])) for r in _rows(BLE_DATA / "starts.csv")}
    truth = _rows(recorded / "truth.csv")
    sc = load_scenario(recorded / "scenario.yaml")
    assert {int(r["tick"]) for r in truth} == set(range(sc.ticks))  # every tick
    first = {r["robot"]: r for r in truth if r["tick"] == "0"}
    for k, name in enumerate(sorted(TRACKS)):
        assert (float(first[f"r{k}"]["x"]), float(first[f"r{k}"]["y"])) == pytest.approx(starts[name], abs=1e-3)
    summary = json.loads((recorded / "summary.json").read_text())
    assert summary["ticks_completed"] == sc.ticks and summary["deadline_misses"] == 0
    assert 0.0 <= summary["ap_coverage95"] <= 1.0  # scored (not NaN): the APs are known
