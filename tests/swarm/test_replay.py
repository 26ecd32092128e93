"""``swarm replay`` on the shared lab data: output shape, determinism, bad-row handling."""

from __future__ import annotations

import json

import pytest

from swarm.cli import main
from tests.conftest import SHARED_DATA

FILES = sorted(SHARED_DATA.glob("tb2_*.csv"))
pytestmark = pytest.mark.skipif(not FILES, reason="shared lab data not present")


def test_replay_json_shape_and_determinism(capsys) -> None:
    assert main(["replay", *map(str, FILES), "--json"]) == 0
    first = json.loads(capsys.readouterr().out)
    assert set(first) == {"tb2_0", "tb2_1", "tb2_2"}
    for v in first.values():
        assert len(v["ap"]) == 2 and v["var"] >= 0
    assert main(["replay", *map(str, FILES), "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == first


def test_bad_rows_reported_with_line_and_skipped(tmp_path, capsys) -> None:
    lines = FILES[0].read_text().splitlines()
    lines[3] = "2,abc,0.4,33.0"
    lines[5] = "4,0.2,0.5,nan"
    lines[7] = "6,0.2,0.5,9999"
    bad = tmp_path / "tb2_0.csv"
    bad.write_text("\n".join(lines) + "\n")
    assert main(["replay", str(bad), "--json"]) == 0
    cap = capsys.readouterr()
    assert "tb2_0.csv:4" in cap.err and "tb2_0.csv:6" in cap.err and "tb2_0.csv:8" in cap.err
    assert "tb2_0" in json.loads(cap.out)
    (tmp_path / "empty.csv").write_text("a,b\n")
    assert main(["replay", str(tmp_path / "empty.csv")]) == 2
