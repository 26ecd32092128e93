from __future__ import annotations

from pathlib import Path

import pytest

from swarm.scenario import Scenario, load_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
SHARED_DATA = ROOT.parent / "shared" / "data" / "hgprl-lab"


@pytest.fixture
def paper() -> Scenario:
    return load_scenario(SCENARIOS / "paper_3robots.yaml")
