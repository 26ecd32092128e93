"""The run folder's CSV files (SPEC section 5): headers and the rows each message contributes.

Pure (no zenoh, no rerun): the logger process and the in-process simulation
(:mod:`swarm.experiments.offline`) write through this one module, so their files are comparable row for row.
"""

from __future__ import annotations

import csv
import re
from collections.abc import Callable
from pathlib import Path
from typing import IO, ClassVar

from swarm.messages import Estimate, Sense, Truth

Row = list[object]


def truth_rows(m: Truth) -> list[Row]:
    return [[m.tick, rid, p.x, p.y, p.theta] for rid, p in m.robots.items()]


def sense_rows(m: Sense) -> list[Row]:
    return [[m.tick, m.robot, ap, v, m.odom.x, m.odom.y, m.odom.theta, m.compass] for ap, v in m.rssi.items()]


def estimate_rows(m: Estimate) -> dict[str, list[Row]]:
    """Rows of ``timing.csv``, ``ap_estimates.csv`` and ``estimates.csv`` from one estimate."""
    return {
        "timing.csv": [[m.tick, m.robot, m.timing.hgp_ms, m.timing.cycle_ms, m.samples]],
        "ap_estimates.csv": [[m.tick, m.robot, ap, e.x, e.y, e.var, *(e.cov or (e.var, 0.0, e.var))]
                             for ap, e in sorted(m.ap.items())],
        "estimates.csv": [[m.tick, m.robot, tgt, n.x, n.y, n.cov[0][0], n.cov[0][1], n.cov[1][1]]
                          for tgt, n in sorted(m.neighbors.items())],
    }


# Canonical order (SPEC section 5): by tick, then robot / observer, target, AP.
SORT_COLUMNS: dict[str, tuple[str, ...]] = {
    "truth.csv": ("tick", "robot"),
    "sense.csv": ("tick", "robot", "ap"),
    "estimates.csv": ("tick", "observer", "target"),
    "ap_estimates.csv": ("tick", "robot", "ap"),
    "timing.csv": ("tick", "robot"),
}
_DIGITS = re.compile(r"([0-9]+)")


def _natural(value: str) -> tuple[object, ...]:
    """``r2`` before ``r10``; ticks as numbers (fast paths for the two, the regex otherwise)."""
    if value.isdigit():
        return (int(value),)
    if value[:1] == "r" and value[1:].isdigit():
        return ("r", int(value[1:]))
    return tuple(int(p) if p.isdigit() else p for p in _DIGITS.split(value))


def _fast_key(name: str, header: list[str]) -> Callable[[tuple[str, ...]], tuple[object, ...]]:
    t, a = header.index("tick"), header.index(SORT_COLUMNS[name][1])
    if len(SORT_COLUMNS[name]) == 2:
        return lambda r: (int(r[t]), int(r[a][1:]))
    b = header.index(SORT_COLUMNS[name][2])
    if SORT_COLUMNS[name][2] == "target":
        return lambda r: (int(r[t]), int(r[a][1:]), int(r[b][1:]))
    return lambda r: (int(r[t]), int(r[a][1:]), r[b])


def canonicalize(path: Path) -> int:
    """Rewrite one run-folder CSV in canonical order, dropping exact duplicate rows (a re-sent
    message recorded twice); returns the number of data rows."""
    with path.open(newline="", encoding="utf-8") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        rows = list(reader)
    if header is None:
        return 0
    idx = [header.index(c) for c in SORT_COLUMNS[path.name] if c in header]
    # a row torn by a killed writer has too few fields (or a bad number): dropped
    unique = [r for r in dict.fromkeys(map(tuple, rows)) if len(r) == len(header) and r[0].isdigit()]
    try:  # the common case, fast: integer ticks, robot ids r<k>, then the AP id as text
        unique.sort(key=_fast_key(path.name, header))
    except ValueError:  # anything else: natural order field by field
        unique.sort(key=lambda r: [_natural(r[i]) for i in idx])
    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(unique)
    tmp.replace(path)
    return len(unique)


def canonicalize_run(out: Path) -> None:
    """Every CSV of a run folder in canonical order."""
    for name in SORT_COLUMNS:
        if (out / name).exists():
            canonicalize(out / name)


def _last_byte(path: Path) -> bytes:
    with path.open("rb") as f:
        f.seek(-1, 2)
        return f.read(1)


class CsvSet:
    """The run's CSV files, opened once, flushed on every tick boundary."""

    HEADERS: ClassVar[dict[str, list[str]]] = {
        "truth.csv": ["tick", "robot", "x", "y", "theta"],
        "sense.csv": ["tick", "robot", "ap", "rssi", "odom_x", "odom_y", "odom_theta", "compass"],
        "estimates.csv": ["tick", "observer", "target", "x", "y", "cov_xx", "cov_xy", "cov_yy"],
        "ap_estimates.csv": ["tick", "robot", "ap", "x", "y", "var", "cov_xx", "cov_xy", "cov_yy"],
        "timing.csv": ["tick", "robot", "hgp_ms", "cycle_ms", "samples"],
    }

    def __init__(self, out: Path, append: bool = False) -> None:
        self.out = out
        self._files: dict[str, IO[str]] = {}
        self.writers = {}
        for name, header in self.HEADERS.items():
            path = out / name
            had = append and path.exists() and path.stat().st_size > 0
            if had and _last_byte(path) != b"\n":
                with path.open("a", encoding="utf-8") as torn:
                    torn.write("\n")  # a row cut short by a kill stays alone on its line
            f = path.open("a" if had else "w", newline="", encoding="utf-8")
            self._files[name] = f
            w = csv.writer(f)
            if not had:
                w.writerow(header)
            self.writers[name] = w

    def row(self, name: str, values: Row) -> None:
        self.writers[name].writerow(values)

    def truth(self, m: Truth) -> None:
        self.writers["truth.csv"].writerows(truth_rows(m))

    def sense(self, m: Sense) -> None:
        self.writers["sense.csv"].writerows(sense_rows(m))

    def estimate(self, m: Estimate) -> None:
        for name, rows in estimate_rows(m).items():
            self.writers[name].writerows(rows)

    def flush(self) -> None:
        for f in self._files.values():
            f.flush()

    def close(self) -> None:
        """Close the files and rewrite them in canonical order."""
        for f in self._files.values():
            f.close()
        for name in self._files:
            canonicalize(self.out / name)
