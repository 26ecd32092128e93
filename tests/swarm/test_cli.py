"""The ``swarm`` command's own flags."""

from __future__ import annotations

from importlib.metadata import version

import pytest

from swarm.cli import main


def test_version_prints_the_installed_version(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"swarm {version('swarm-hgprl')}"
