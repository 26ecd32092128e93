"""Recordings (SPEC section 6): both formats, bad rows reported by line, bad files rejected."""

from __future__ import annotations

import pytest

from swarm.errors import DataFileError
from swarm.recordings import OLD_AP, read_aps, read_recording, read_starts, tick_of
from tests.conftest import BLE_DATA, LAB_DATA

HEADER = "t_s,robot,x_m,y_m,theta_rad,ap,rssi_dbm"


def _write(tmp_path, name: str, lines: list[str]):
    p = tmp_path / name
    p.write_text("\n".join(lines) + "\n")
    return p


def test_new_format_several_robots_and_aps(tmp_path) -> None:
    p = _write(tmp_path, "rec.csv", [HEADER, "0.0,a,0,0,0,ap1,-50", "0.05,b,1,0,0,ap2,-60",
                                     "0.1,a,0.1,0,0,ap2,-55", "0.15,a,0.2,0,0,ap2,-57", "0.3,b,1.1,0,0.1,ap1,-61"])
    rec = read_recording([p])
    assert rec.robots == ["a", "b"] and rec.ap_ids == ["ap1", "ap2"] and not rec.warnings
    assert not rec.has_compass and rec.ticks(0.2) == 2
    s = rec.senses(0.2)
    assert [(x.tick, x.robot) for x in s] == [(0, "a"), (0, "b"), (1, "b")]
    # a tick: the mean per AP, the odometry of its last reading
    assert s[0].rssi == {"ap1": -50.0, "ap2": -56.0} and s[0].pose == (0.2, 0.0, 0.0)


def test_compass_column_and_files_merged_in_time_order(tmp_path) -> None:
    a = _write(tmp_path, "a.csv", [HEADER + ",compass_rad", "0.0,a,0,0,0,ap0,-50,1.5", "0.4,a,0,0,0,ap0,-51,1.5",
                                   "0.8,a,0,0,0,ap0,-52,1.5"])
    b = _write(tmp_path, "b.csv", [HEADER, "0.2,b,0,0,0,ap0,-40", "0.3,b,0,0,0,ap0,-41", "0.5,b,0,0,0,ap0,-42"])
    rec = read_recording([a, b])
    assert [r.t for r in rec.readings] == [0.0, 0.2, 0.3, 0.4, 0.5, 0.8]
    assert rec.has_compass and rec.readings[0].compass == 1.5 and rec.readings[1].compass is None


def test_old_format_is_one_robot_named_by_the_file() -> None:
    rec = read_recording([LAB_DATA / "tb2_1.csv"], dt=0.5)
    assert rec.robots == ["tb2_1"] and rec.ap_ids == [OLD_AP]
    assert len(rec.readings) == 74 and rec.readings[3].t == pytest.approx(1.5)
    assert len(rec.senses(0.5)) == 74  # one reading a tick


def test_bad_rows_are_reported_by_line_and_skipped(tmp_path) -> None:
    p = _write(tmp_path, "rec.csv", [HEADER, "0.0,a,0,0,0,ap0,-50", "0.1,a,zero,0,0,ap0,-50",
                                     "0.2,a,0,0,0,ap0,nan", "0.3,a,0,0,0,ap0", "0.4,a,0,0,0,ap0,-900",
                                     "0.35,a,0,0,0,ap0,-50", "0.1,a,0,0,0,ap0,-50", "0.5,,0,0,0,ap0,-50",
                                     "0.6,a,0,0,0,ap0,-52", "0.7,a,0,0,0,ap0,-53"])
    rec = read_recording([p])
    lines = sorted(int(w.split(":")[1]) for w in rec.warnings)
    assert lines == [3, 4, 5, 6, 8, 9]  # line 7 (t 0.35) is in order; line 8 (t 0.1) goes back
    assert "expected 7 columns, got 6" in " ".join(rec.warnings)
    assert len(rec.readings) == 4


@pytest.mark.parametrize("lines, msg", [
    (["a,b,c"], "expected header"),
    ([], "expected header"),
    ([HEADER, "0.0,a,0,0,0,ap0,-50", "x,a,0,0,0,ap0,-50"], "expected at least 3 valid rows, got 1"),
])
def test_unusable_files_raise(tmp_path, lines, msg) -> None:
    p = _write(tmp_path, "bad.csv", lines)
    with pytest.raises(DataFileError, match=msg):
        read_recording([p])
    with pytest.raises(DataFileError, match="expected a readable CSV file"):
        read_recording([tmp_path / "missing.csv"])


def test_truth_files() -> None:
    starts = read_starts(BLE_DATA / "starts.csv")
    aps = read_aps(BLE_DATA / "aps.csv")
    assert len(starts) == 9 and starts["straight_03"] == (11.714, -0.144, 0.0)
    assert len(aps) == 12 and aps["sensor42"] == (12.76, 0.27)


def test_bad_truth_files_name_the_line(tmp_path) -> None:
    p = _write(tmp_path, "starts.csv", ["robot,x_m,y_m,heading_rad", "a,1,2,0", "b,1,two,0"])
    with pytest.raises(DataFileError, match=r"starts\.csv:3"):
        read_starts(p)
    p = _write(tmp_path, "aps.csv", ["name,x,y"])
    with pytest.raises(DataFileError, match="expected header ap,x_m,y_m"):
        read_aps(p)


def test_tick_of_is_exact_at_boundaries() -> None:
    assert tick_of(0.6, 0.2) == 3 and tick_of(0.5999, 0.2) == 2 and tick_of(0.0, 0.033) == 0
