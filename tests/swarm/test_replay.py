"""``swarm replay`` (SPEC section 6): the JSON shape, scores against a hand-computed case, both
formats, channel shared between the robots, bad input exits 2."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from swarm.cli import main
from swarm.experiments.replay import ReplayResult, radius95, scores
from tests.conftest import BLE_DATA, LAB_DATA

FILES = sorted(LAB_DATA.glob("tb2_*.csv"))
LAB_BOX = ["--set", "arena.x=[-5,5]", "--set", "arena.y=[-6.5,6.5]"]
assert len(FILES) == 3, f"expected the three lab recordings in {LAB_DATA}, got {FILES}"


def _short_ble(tmp_path, tracks=("straight_04", "rectangular_with_rotation"), rows: int = 400) -> list[str]:
    """The first ``rows`` readings of some BLE tracks (a short, real, multi-AP recording)."""
    out = []
    for t in tracks:
        lines = (BLE_DATA / "tracks" / f"{t}.csv").read_text().splitlines()[: rows + 1]
        p = tmp_path / f"{t}.csv"
        p.write_text("\n".join(lines) + "\n")
        out.append(str(p))
    return out


def test_lab_json_is_spec_shaped_and_deterministic(capsys) -> None:
    assert main(["replay", *map(str, FILES), "--json", *LAB_BOX]) == 0
    first = json.loads(capsys.readouterr().out)
    assert set(first) == {"robots", "relative"}
    assert set(first["robots"]) == {"tb2_0", "tb2_1", "tb2_2"}
    for name, r in first["robots"].items():
        assert set(r) == {"samples", "aps"} and set(r["aps"]) == {"ap0"}
        e = r["aps"]["ap0"]
        assert set(e) == {"x", "y", "cov"} and len(e["cov"]) == 3 and e["cov"][0] > 0
        assert set(first["relative"][name]) == {"tb2_0", "tb2_1", "tb2_2"} - {name}
    assert first["robots"]["tb2_2"]["samples"] == 48
    assert main(["replay", *map(str, FILES), "--json", *LAB_BOX]) == 0
    assert json.loads(capsys.readouterr().out) == first
    # one AP, same headings: i's estimate of j's start is minus j's of i's (Eq. 11; the map
    # alignment pairs cells from either side, so it is only nearly antisymmetric)
    assert main(["replay", *map(str, FILES), "--json", *LAB_BOX, "--set", "agent.alignment.enabled=false"]) == 0
    plain = json.loads(capsys.readouterr().out)
    a, b = plain["relative"]["tb2_0"]["tb2_1"], plain["relative"]["tb2_1"]["tb2_0"]
    assert (a["x"], a["y"]) == pytest.approx((-b["x"], -b["y"]), abs=1e-9)
    assert plain["robots"] == first["robots"]  # alignment moves relative positions, never AP estimates


def test_scores_against_a_hand_computed_case() -> None:
    # two robots, starts (0,0,0) and (2,0,pi/2); one AP at (1,1)
    starts = {"a": (0.0, 0.0, 0.0), "b": (2.0, 0.0, math.pi / 2)}
    aps = {"ap0": (1.0, 1.0)}
    # truths: AP in a's frame (1,1); in b's frame R(-pi/2)(-1,1) = (1,1); b's start in a's frame
    # (2,0); a's start in b's frame R(-pi/2)(-2,0) = (0,2)
    res = ReplayResult(
        robots={"a": {"samples": 5, "aps": {"ap0": {"x": 1.3, "y": 1.4, "cov": [0.25, 0.0, 0.25]}}},
                "b": {"samples": 5, "aps": {"ap0": {"x": 1.0, "y": 4.0, "cov": [1.0, 0.0, 1.0]}}}},
        relative={"a": {"b": {"x": 2.0, "y": 0.0, "cov": [1.0, 0.0, 1.0]}},
                  "b": {"a": {"x": 3.0, "y": 6.0, "cov": [4.0, 0.0, 4.0]}}})
    s = scores(res, starts, aps)
    assert s["pairs"] == 2
    # AP errors 0.5 (inside: 0.25/0.25 * 4 = 1 <= 5.99) and 3 (9 > 5.99: outside)
    assert s["ap_rmse_m"] == pytest.approx(math.sqrt((0.25 + 9.0) / 2))
    assert s["ap_coverage95"] == pytest.approx(0.5)
    # relative errors 0 (inside) and 5 (25 / 4 > 5.99: outside)
    assert s["rel_rmse_m"] == pytest.approx(math.sqrt(25.0 / 2))
    assert s["rel_coverage95"] == pytest.approx(0.5)
    assert radius95([4.0, 0.0, 1.0]) == pytest.approx(math.sqrt(5.991464547107979 * 2.0))


def test_recording_format_scores_itself_and_shares_the_channel(tmp_path, capsys) -> None:
    files = _short_ble(tmp_path)
    args = ["replay", *files, "--truth", str(BLE_DATA / "starts.csv"), "--aps", str(BLE_DATA / "aps.csv"),
            "--set", "dt=0.2", "--set", "arena.x=[0,18]", "--set", "arena.y=[0,18]", "--json"]
    assert main(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"robots", "relative", "scores"}
    assert set(out["scores"]) == {"ap_rmse_m", "ap_coverage95", "rel_rmse_m", "rel_coverage95", "pairs"}
    assert out["scores"]["pairs"] == 2
    assert len(out["robots"]["straight_04"]["aps"]) == 12
    # real radio: metres off, and the ellipses must say so (not centimetres)
    for r in out["robots"].values():
        for e in r["aps"].values():
            assert radius95(e["cov"]) > 0.5
    assert np.isfinite(out["scores"]["ap_rmse_m"])


def _synthetic(tmp_path, robots: list[str]) -> list[str]:
    """Log-distance readings (1 dB noise) of one AP at (1, 0.5), robots circling near it."""
    rng = np.random.default_rng(3)
    files = []
    for k, r in enumerate(robots):
        rows = ["t_s,robot,x_m,y_m,theta_rad,ap,rssi_dbm"]
        start = np.array([0.6 * k, 0.0])
        for i in range(80):
            a = 0.15 * i
            p = np.array([0.4 * math.cos(a) - 0.4, 0.4 * math.sin(a)]) + 0.01 * i
            d = np.linalg.norm(start + p - [1.0, 0.5])
            rssi = -40.0 - 30.0 * math.log10(max(d, 0.05)) + rng.normal()
            rows.append(f"{i}.0,{r},{p[0]:.4f},{p[1]:.4f},0.0,ap0,{rssi:.2f}")
        f = tmp_path / f"{r}.csv"
        f.write_text("\n".join(rows) + "\n")
        files.append(str(f))
    return files


def test_the_channel_is_shared_as_in_a_live_run(tmp_path, capsys) -> None:
    files = _synthetic(tmp_path, ["ra", "rb", "rc"])
    box = ["--set", "dt=1.0", "--set", "arena.x=[-2,2]", "--set", "arena.y=[-2,2]", "--json"]
    assert main(["replay", *files, *box]) == 0
    together = json.loads(capsys.readouterr().out)["robots"]["rb"]["aps"]["ap0"]
    assert main(["replay", files[1], *box]) == 0
    alone = json.loads(capsys.readouterr().out)["robots"]["rb"]["aps"]["ap0"]
    # the peers' channel summaries enter rb's prior: same readings, another posterior
    assert together != alone
    truth = (1.0 - 0.6, 0.5)
    assert math.dist((together["x"], together["y"]), truth) < 0.5


def test_bad_rows_are_reported_and_bad_files_exit_2(tmp_path, capsys) -> None:
    lines = FILES[0].read_text().splitlines()
    lines[3] = "2,abc,0.4,33.0"
    lines[5] = "4,0.2,0.5,nan"
    bad = tmp_path / "tb2_0.csv"
    bad.write_text("\n".join(lines) + "\n")
    assert main(["replay", str(bad), "--json"]) == 0
    cap = capsys.readouterr()
    assert "tb2_0.csv:4" in cap.err and "tb2_0.csv:6" in cap.err
    assert json.loads(cap.out)["robots"]["tb2_0"]["samples"] == 106
    (tmp_path / "empty.csv").write_text("a,b\n")
    assert main(["replay", str(tmp_path / "empty.csv")]) == 2
    starts = tmp_path / "starts.csv"
    starts.write_text("robot,x_m,y_m,heading_rad\ntb2_0,0.0,zero,0.0\n")
    assert main(["replay", *map(str, FILES), "--truth", str(starts)]) == 2
    assert "starts.csv:2" in capsys.readouterr().err
    assert main(["replay", *map(str, FILES), "--aps", str(BLE_DATA / "aps.csv")]) == 2
