"""Scenario schema: every shipped file validates; bad input exits 2 naming the field."""

from __future__ import annotations

import subprocess
import sys

import pytest
import yaml

from swarm.cli import main
from swarm.errors import ScenarioError
from swarm.scenario import load_scenario, parse_scenario
from tests.conftest import SCENARIOS


@pytest.mark.parametrize("path", sorted(SCENARIOS.glob("*.yaml")), ids=lambda p: p.name)
def test_every_scenario_validates(path) -> None:
    sc = load_scenario(path)
    assert sc.name
    assert parse_scenario(sc.to_yaml()) == sc  # the resolved scenario is itself valid


@pytest.mark.parametrize("path", sorted(SCENARIOS.glob("*.yaml")), ids=lambda p: p.name)
def test_no_scenario_carries_estimator_settings(path) -> None:
    """Issue #20: one default estimator everywhere; a shipped scenario states its world, not a fit."""
    agent = yaml.safe_load(path.read_text()).get("agent") or {}
    assert not {"gp", "hgp"} & set(agent), f"{path.name}: agent.{sorted({'gp', 'hgp'} & set(agent))}"


def test_defaults_are_the_papers() -> None:
    sc = parse_scenario("name: x")
    assert sc.robots.count == 3 and sc.dt == 0.033 and sc.ticks == 300
    assert sc.agent.hgp.resolutions == [0.1, 0.05, 0.025, 0.0125] and sc.agent.hgp.grid == 30
    assert sc.radio.shadowing_std == 2.0 and sc.radio.multipath_std == 2.0


@pytest.mark.parametrize(
    ("text", "overrides", "field", "fragment"),
    [
        ("name: x\nbogus: 1\n", [], "bogus", "unknown key"),
        ("name: x\nrobots: {count: many}\n", [], "robots.count", "many"),
        ("name: x\nticks: 0\n", [], "ticks", "got 0"),
        ("name: x\narena: {x: [1, -1]}\n", [], "arena.x", "low < high"),
        ("name: x\n", ["agent.hgp.resolutions=[0.1, 0.2, 0.05, 0.01]"], "agent.hgp", "strictly decreasing"),
        ("name: x\n", ["agent.hgp.grid=2"], "agent.hgp.grid", "got 2"),
        ("name: x\n", ["agent.gp.kernel=linear"], "agent.gp.kernel", "linear"),
        ("name: x\n", ["agent.gp.hyperprior={length: {median: 1.0, log_std: 0}}"],
         "agent.gp.hyperprior.length.log_std", "got 0"),
        ("name: x\n", ["agent.gp.hyperprior={signal_std: {median: 2.0}}"],
         "agent.gp.hyperprior.signal_std.log_std", "required"),
        ("name: x\n", ["nonsense"], "--set", "KEY=VALUE"),
        ("name: Bad Name\n", [], "name", "Bad Name"),
        ("name: x\n", ["faults.byzantine.robot=r9"], "faults.byzantine.robot", "r9"),
        ("name: x\n", ["faults.byzantine.robot=bob"], "faults.byzantine.robot", "bob"),
        ("name: x\n", ["faults.byzantine={robot: r1, d0_offset_db: .nan}"], "faults.byzantine.d0_offset_db", "nan"),
        ("name: x\n", ["ros2.domain_id=300"], "ros2.domain_id", "300"),
        ("name: x\n", ["ros2.namespace=9bad"], "ros2.namespace", "9bad"),
    ],
)
def test_invalid_scenario_names_field(text, overrides, field, fragment) -> None:
    with pytest.raises(ScenarioError) as exc:
        parse_scenario(text, overrides)
    msg = str(exc.value)
    assert field in msg and fragment in msg


def test_yaml_line_reported(tmp_path) -> None:
    f = tmp_path / "s.yaml"
    f.write_text("name: x\nseed: 1\nrobots:\n  count: -4\n")
    with pytest.raises(ScenarioError) as exc:
        load_scenario(f)
    assert "robots.count" in str(exc.value) and "(line 4)" in str(exc.value)


def test_validate_cli_exit_codes(tmp_path, capsys) -> None:
    good = SCENARIOS / "paper_3robots.yaml"
    assert main(["validate", str(good), "--set", "agent.gp.kernel=matern52"]) == 0
    assert "matern52" in capsys.readouterr().out
    assert main(["validate", str(good), "--set", "robots.count=zero"]) == 2
    err = capsys.readouterr().err
    assert "robots.count" in err and "zero" in err
    assert main(["validate", str(tmp_path / "missing.yaml")]) == 2


def test_validate_as_a_process_exits_2() -> None:
    res = subprocess.run([sys.executable, "-m", "swarm.cli", "validate", str(SCENARIOS / "paper_3robots.yaml"),
                          "--set", "unknown.key=1"], capture_output=True, text=True, check=False)
    assert res.returncode == 2 and "unknown" in res.stderr


def test_topology_default_follows_the_robot_count() -> None:
    from swarm.scenario import PEER_MESH_MAX_ROBOTS

    assert parse_scenario("name: x").network.mode == "peer"
    big = f"name: x\nrobots: {{count: {PEER_MESH_MAX_ROBOTS + 1}}}\n"
    assert parse_scenario(big).network.mode == "client"  # clients through a router above the threshold
    assert parse_scenario(big + "network: {mode: peer}\n").network.mode == "peer"  # an explicit choice stands
    assert parse_scenario("name: x", [f"robots.count={PEER_MESH_MAX_ROBOTS + 1}"]).network.mode == "client"


def test_namespace_defaults_to_the_scenario_name_and_keeps_runs_apart() -> None:
    from swarm.keys import KeySpace

    sc = parse_scenario("name: lab")
    assert sc.ns_name == "lab" and sc.namespace == "swarm/lab"
    other = parse_scenario("name: lab\nnetwork: {namespace: lab-b}\n")
    assert KeySpace(other.ns_name).gossip("r1") == "swarm/lab-b/agent/r1/gossip"
    with pytest.raises(ScenarioError, match=r"network\.namespace"):
        parse_scenario("name: lab\nnetwork: {namespace: 'Bad/Name'}\n")
    with pytest.raises(ScenarioError, match=r"faults\.gossip_drop"):
        parse_scenario("name: lab\nfaults: {gossip_drop: 1.5}\n")
