"""Append-only JSON-lines files: the checkpoints of the agents and of the world.

Each record is one line, written with one ``write`` on a line-buffered file, so a SIGKILL loses at
most the line being written; :func:`read_records` skips (and counts) a line that does not parse.
Pure file IO, no zenoh.
"""

from __future__ import annotations

import contextlib
import json
from pathlib import Path
from typing import IO, Any

from swarm.errors import DiskError


class JsonLines:
    """The writing side: one JSON object per line, each handed to the OS as it is written. A write
    that fails (disk full, read-only) cuts the file back to its last whole line and raises
    :class:`~swarm.errors.DiskError` naming it."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._f: IO[bytes] = open(self.path, "ab", buffering=0)
        except OSError as exc:
            raise DiskError(self.path, exc) from None
        self._good = self._f.seek(0, 2)

    def write(self, record: dict[str, Any]) -> None:
        self.write_line((json.dumps(record, separators=(",", ":")) + "\n").encode("utf-8"))

    def write_line(self, data: bytes) -> None:
        """One line already encoded (a JSON object and its newline)."""
        try:
            view = memoryview(data)
            while view:
                view = view[self._f.write(view) or 0:]
        except OSError as exc:
            with contextlib.suppress(OSError):
                self._f.truncate(self._good)
            raise DiskError(self.path, exc) from None
        self._good += len(data)

    def close(self) -> None:
        self._f.close()


def read_records(path: str | Path) -> tuple[list[dict[str, Any]], int]:
    """Every record of the file (none if it does not exist) and the number of lines that did not
    parse as a JSON object (a write cut short by a kill)."""
    p = Path(path)
    if not p.exists():
        return [], 0
    records, torn = [], 0
    for line in p.read_bytes().splitlines():
        try:
            rec = json.loads(line)
        except ValueError:
            torn += 1
            continue
        if isinstance(rec, dict):
            records.append(rec)
        else:
            torn += 1
    return records, torn
