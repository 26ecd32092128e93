"""The ``swarm`` command's own flags."""

from __future__ import annotations

from importlib.metadata import version

import pytest

from swarm.cli import main
from tests.swarm.conftest import PAPER


def test_version_prints_the_installed_version(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"swarm {version('swarm-hgprl')}"


@pytest.mark.parametrize(("flag", "value", "want"), [("--gossip-budget", "0", "> 0"), ("--refit-budget", "-1", "> 0"),
                                                     ("--first-fit-spread", "0", ">= 1")])
def test_an_agent_refuses_a_budget_it_cannot_keep(capsys, flag: str, value: str, want: str) -> None:
    """Exit 2 naming the flag, expected against actual, before any session opens."""
    code = main(["agent", str(PAPER), "--robot", "r0", "--connect", "tcp/127.0.0.1:9", "--listen-none", flag, value])
    assert code == 2
    assert capsys.readouterr().err.strip().endswith(f"{flag}: expected {want}, got {float(value) if 'budget' in flag else value}")
