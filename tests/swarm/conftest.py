"""Shared fixtures of the runtime tests."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import SCENARIOS

PAPER = SCENARIOS / "paper_3robots.yaml"


def paper_args(out: Path, *sets: str) -> list[str]:
    """The command line of ``swarm run`` of the paper scenario into ``out`` (``--set`` each of ``sets``)."""
    args = [sys.executable, "-m", "swarm.cli", "run", str(PAPER), "--out", str(out), "--quiet"]
    for s in sets:
        args += ["--set", s]
    return args


def run_paper(out: Path, *sets: str, timeout: float = 400) -> subprocess.CompletedProcess[str]:
    """:func:`paper_args`' run, to its end."""
    return subprocess.run(paper_args(out, *sets), capture_output=True, text=True, timeout=timeout, check=False)


@pytest.fixture(scope="session")
def paper_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The run of README command 1 (the paper scenario: 300 ticks, seed 7, distributed lockstep),
    made once for the session: the tests that need a clean run read it, and none writes to it."""
    out = tmp_path_factory.mktemp("paper") / "run"
    res = run_paper(out)
    assert res.returncode == 0, res.stderr + res.stdout
    assert "relative RMSE" in res.stdout
    return out
