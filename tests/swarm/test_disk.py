"""Disk faults: a run folder or checkpoint on a small tmpfs that fills, or on a read-only one.
Exit 1 naming the path and the process, never a torn CSV or journal line. Needs root (mount)."""

from __future__ import annotations

import csv
import os
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from swarm.errors import DiskError
from swarm.jsonl import JsonLines, read_records
from swarm.messages import Pose, Sense, to_builtins
from swarm.runfiles import CsvSet
from tests.conftest import SCENARIOS


@pytest.fixture
def tmpfs(tmp_path: Path) -> Iterator[Callable[[str, str], Path]]:
    """``mount(size, options)``: a fresh tmpfs under ``tmp_path``, unmounted afterwards."""
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    mounted: list[Path] = []

    def mount(size: str, options: str = "rw") -> Path:
        where = tmp_path / f"fs{len(mounted)}"
        where.mkdir()
        res = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size},{options}", "tmpfs", str(where)],
                             capture_output=True, text=True, check=False)
        if res.returncode != 0:
            pytest.skip(f"the kernel refused a tmpfs: {res.stderr}")
        mounted.append(where)
        return where

    yield mount
    for m in mounted:
        subprocess.run(["umount", "-l", str(m)], capture_output=True, check=False)


def _sense(tick: int) -> Sense:
    return Sense(v=1, robot="r0", tick=tick, t=0.1 * tick, odom=Pose(x=0.123456789 * tick, y=1.0, theta=0.0),
                 compass=0.0, rssi={f"ap{k}": -40.123456789 - k for k in range(20)})


def _whole_rows(path: Path) -> list[list[str]]:
    rows = list(csv.reader(path.open(newline="")))
    assert all(len(r) == len(rows[0]) and r[0].isdigit() for r in rows[1:]), path
    return rows


def test_a_full_disk_leaves_whole_csv_rows_and_names_the_file(tmpfs) -> None:
    out = tmpfs("64k")
    files = CsvSet(out)
    with pytest.raises(DiskError, match=r"\.csv: expected to write it, got No space left on device"):
        for tick in range(100_000):
            files.sense(_sense(tick))
            files.flush()
    with pytest.raises(DiskError):
        files.close()  # the fault stays: nothing more is written
    rows = _whole_rows(out / "sense.csv")
    assert 10 < len(rows) - 1 < 100_000 and (len(rows) - 1) % 20 == 0  # whole ticks, too
    assert [r[0] for r in rows[1:21]] == ["0"] * 20


def test_a_full_disk_leaves_whole_journal_lines(tmpfs) -> None:
    path = tmpfs("32k") / "checkpoints" / "agent-r0.jsonl"
    j = JsonLines(path)
    with pytest.raises(DiskError, match=r"agent-r0\.jsonl"):
        for tick in range(100_000):
            j.write({"sense": to_builtins(_sense(tick)), "seq": tick})
    j.close()
    records, torn = read_records(path)
    assert torn == 0 and len(records) > 5 and [r["seq"] for r in records] == list(range(len(records)))


def test_a_read_only_run_folder_exits_1_naming_it_and_starts_nothing(tmpfs) -> None:
    ro = tmpfs("1m", "ro")
    res = subprocess.run([sys.executable, "-m", "swarm.cli", "run", str(SCENARIOS / "paper_3robots.yaml"),
                          "--out", str(ro / "run"), "--quiet"], capture_output=True, text=True, timeout=120)
    assert res.returncode == 1
    assert f"{ro / 'run'}" in res.stderr and "launcher" in res.stderr and "Traceback" not in res.stderr


@pytest.mark.integration
@pytest.mark.timeout(400)
def test_a_run_folder_that_fills_mid_run_exits_1_and_its_csv_files_parse(tmpfs) -> None:
    out = tmpfs("700k") / "run"  # about a third of what the run writes
    res = subprocess.run([sys.executable, "-m", "swarm.cli", "run", str(SCENARIOS / "paper_3robots.yaml"),
                          "--out", str(out), "--quiet"], capture_output=True, text=True, timeout=300)
    assert res.returncode == 1, res.stderr[-2000:]
    assert f"run folder {out}: No space left on device" in res.stderr and "Traceback" not in res.stderr
    truth = _whole_rows(out / "truth.csv")
    assert 3 < len(truth) - 1 < 3 * 300  # written up to the fault, not to the end
    for name in ("sense.csv", "estimates.csv", "ap_estimates.csv", "timing.csv"):
        _whole_rows(out / name)
