from __future__ import annotations

from pathlib import Path

import pytest

from swarm.heap import keep_large_blocks
from swarm.scenario import Scenario, load_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
LAB_DATA = ROOT / "tests" / "data" / "hgprl-lab"  # a copy of ../shared/data/hgprl-lab (see its README)
BLE_DATA = ROOT / "tests" / "data" / "ble-tracks"  # a copy of ../shared/data/ble-tracks (CC0, see its README)


@pytest.fixture
def paper() -> Scenario:
    return load_scenario(SCENARIOS / "paper_3robots.yaml")


# the suite refits as the agents do: with their heap thresholds (swarm.heap)
keep_large_blocks()
