"""The run folder's CSV files (SPEC section 5): headers and the rows each message contributes.

Pure (no zenoh, no rerun): the logger process and the in-process simulation
(:mod:`swarm.experiments.offline`) write through this one module, so their files are comparable row for row.
"""

from __future__ import annotations

import contextlib
import csv
import heapq
import io
import itertools
import re
from collections.abc import Callable
from pathlib import Path
from typing import IO, ClassVar

from swarm.errors import DiskError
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


def _fast_key(name: str, header: list[str]) -> Callable[[list[str]], tuple[object, ...]]:
    t, a = header.index("tick"), header.index(SORT_COLUMNS[name][1])
    if len(SORT_COLUMNS[name]) == 2:
        return lambda r: (int(r[t]), int(r[a][1:]))
    b = header.index(SORT_COLUMNS[name][2])
    if SORT_COLUMNS[name][2] == "target":
        return lambda r: (int(r[t]), int(r[a][1:]), int(r[b][1:]))
    return lambda r: (int(r[t]), int(r[a][1:]), r[b])


CANON_CHUNK_ROWS = 100_000  # rows sorted in memory at once: canonical order in bounded memory at any run length
SortKey = Callable[[list[str]], tuple[object, ...]]


def _sorted_runs(path: Path, width: int, key: SortKey) -> tuple[list[Path], list[list[str]]]:
    """The file's rows after its header cut into runs of CANON_CHUNK_ROWS, each sorted: every run
    but the last in a temporary file beside it, the last (for most files the only one) kept in
    memory. A row torn by a killed writer (fewer than ``width`` fields, or a bad tick) is dropped.
    Raises ValueError if ``key`` does not apply to some row."""
    runs: list[Path] = []
    tail: list[list[str]] = []
    try:
        with path.open(newline="", encoding="utf-8") as f:
            reader = csv.reader(f)
            next(reader, None)
            while chunk := list(itertools.islice(reader, CANON_CHUNK_ROWS)):
                if tail:  # a run before the last: to its file
                    runs.append(path.with_suffix(f".csv.run{len(runs)}"))
                    with runs[-1].open("w", newline="", encoding="utf-8") as out:
                        csv.writer(out).writerows(tail)
                tail = [r for r in chunk if len(r) == width and r[0].isdigit()]
                tail.sort(key=lambda r: (key(r), r))  # the whole row last: exact duplicates meet
    except BaseException:
        for r in runs:
            r.unlink(missing_ok=True)
        raise
    return runs, tail


def canonicalize(path: Path) -> int:
    """Rewrite one run-folder CSV in canonical order, dropping exact duplicate rows (a re-sent
    message recorded twice); returns the number of data rows. An external merge sort: memory
    stays bounded by CANON_CHUNK_ROWS rows whatever the file's size."""
    with path.open(newline="", encoding="utf-8") as f:
        header = next(csv.reader(f), None)
    if header is None:
        return 0
    idx = [header.index(c) for c in SORT_COLUMNS[path.name] if c in header]
    key: SortKey = _fast_key(path.name, header)  # integer ticks, robot ids r<k>, the AP id as text
    try:
        runs, tail = _sorted_runs(path, len(header), key)
    except ValueError:  # anything else: natural order field by field
        def key(r: list[str]) -> tuple[object, ...]:
            return tuple(_natural(r[i]) for i in idx)
        runs, tail = _sorted_runs(path, len(header), key)
    tmp, n, last = path.with_suffix(".csv.tmp"), 0, None
    with contextlib.ExitStack() as stack:
        readers = [csv.reader(stack.enter_context(r.open(newline="", encoding="utf-8"))) for r in runs]
        with tmp.open("w", newline="", encoding="utf-8") as f:
            w = csv.writer(f)
            w.writerow(header)
            for row in heapq.merge(*readers, tail, key=lambda r: (key(r), r)):
                if row != last:
                    w.writerow(row)
                    n, last = n + 1, row
    for r in runs:
        r.unlink()
    tmp.replace(path)
    return n


def canonicalize_run(out: Path) -> None:
    """Every CSV of a run folder in canonical order."""
    for name in SORT_COLUMNS:
        if (out / name).exists():
            canonicalize(out / name)


def _last_byte(path: Path) -> bytes:
    with path.open("rb") as f:
        f.seek(-1, 2)
        return f.read(1)


FLUSH_BYTES = 1 << 20  # rows held in memory per file before they are written anyway


class CsvSet:
    """The run's CSV files, opened once, written on every tick boundary. Rows collect in memory
    and go to each file in one write at :meth:`flush`; if a write fails (disk full, read-only,
    gone) every file is cut back to its last flushed byte, so each holds whole rows only, and
    :class:`~swarm.errors.DiskError` names the file."""

    HEADERS: ClassVar[dict[str, list[str]]] = {
        "truth.csv": ["tick", "robot", "x", "y", "theta"],
        "sense.csv": ["tick", "robot", "ap", "rssi", "odom_x", "odom_y", "odom_theta", "compass"],
        "estimates.csv": ["tick", "observer", "target", "x", "y", "cov_xx", "cov_xy", "cov_yy"],
        "ap_estimates.csv": ["tick", "robot", "ap", "x", "y", "var", "cov_xx", "cov_xy", "cov_yy"],
        "timing.csv": ["tick", "robot", "hgp_ms", "cycle_ms", "samples"],
    }

    def __init__(self, out: Path, append: bool = False) -> None:
        self.out = out
        self._files: dict[str, IO[bytes]] = {}
        self._good: dict[str, int] = {}  # bytes known written whole, per file
        self._buf: dict[str, io.StringIO] = {}
        self.writers = {}
        self.failed: DiskError | None = None
        for name, header in self.HEADERS.items():
            path = out / name
            try:
                had = append and path.exists() and path.stat().st_size > 0
                if had and _last_byte(path) != b"\n":
                    with path.open("ab") as torn:
                        torn.write(b"\n")  # a row cut short by a kill stays alone on its line
                f = path.open("ab" if had else "wb", buffering=0)
            except OSError as exc:
                raise DiskError(path, exc) from None
            self._files[name] = f
            self._good[name] = f.seek(0, io.SEEK_END)
            self._buf[name] = io.StringIO(newline="")
            self.writers[name] = csv.writer(self._buf[name])
            if not had:
                self.writers[name].writerow(header)
        self.flush()

    def _rows(self, name: str, rows: list[Row]) -> None:
        self.writers[name].writerows(rows)
        if self._buf[name].tell() > FLUSH_BYTES:  # a writer that never flushes keeps memory bounded
            self.flush()

    def row(self, name: str, values: Row) -> None:
        self._rows(name, [values])

    def truth(self, m: Truth) -> None:
        self._rows("truth.csv", truth_rows(m))

    def sense(self, m: Sense) -> None:
        self._rows("sense.csv", sense_rows(m))

    def estimate(self, m: Estimate) -> None:
        for name, rows in estimate_rows(m).items():
            self._rows(name, rows)

    def flush(self) -> None:
        """Hand every collected row to the OS; on a failure cut every file back to whole rows."""
        if self.failed is not None:
            raise self.failed
        for name, f in self._files.items():
            data = self._buf[name].getvalue().encode("utf-8")
            if not data:
                continue
            try:
                view = memoryview(data)
                while view:  # a raw write may take part of the buffer
                    view = view[f.write(view) or 0:]
            except OSError as exc:
                self._cut_back()
                self.failed = DiskError(self.out / name, exc)
                raise self.failed from None
            self._good[name] += len(data)
            self._buf[name].seek(0)
            self._buf[name].truncate()

    def _cut_back(self) -> None:
        for name, f in self._files.items():
            with contextlib.suppress(OSError):  # truncating needs no free space
                f.truncate(self._good[name])

    def close(self) -> None:
        """Flush, close the files and rewrite them in canonical order (kept as they are when the
        disk has no room for the rewrite: every row is whole either way)."""
        try:
            self.flush()
        finally:
            for f in self._files.values():
                f.close()
        for name in self._files:
            try:
                canonicalize(self.out / name)
            except OSError as exc:
                (self.out / name).with_suffix(".csv.tmp").unlink(missing_ok=True)
                raise DiskError(self.out / name, exc) from None
