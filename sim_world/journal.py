"""The world's checkpoint: one JSON line per tick with the state that tick starts from.

The state is small (every robot's world pose and odometry; all noise is counter-based, so there
is no generator to save), and floats written by ``repr`` read back bit for bit: a restarted world
resumes at the last tick it started, publishes that tick again (agents answer a repeated tick
idempotently) and goes on exactly as the dead one would have. Pure file IO, no zenoh.
"""

from __future__ import annotations

import json
from collections import deque
from pathlib import Path
from typing import IO

import numpy as np

from sim_world.core import WorldState


def _line(s: WorldState) -> str:
    return json.dumps({"tick": s.tick, "poses": s.poses.tolist(), "odom": s.odom.tolist()},
                      separators=(",", ":")) + "\n"


def load_states(path: str | Path, keep: int) -> list[WorldState]:
    """The last ``keep`` states of a journal in tick order (empty: no journal); a torn last line
    (a kill in the middle of a write) is skipped."""
    p = Path(path)
    if not p.exists():
        return []
    out: deque[WorldState] = deque(maxlen=max(keep, 1))
    for raw in p.read_bytes().splitlines():
        try:
            rec = json.loads(raw)
            out.append(WorldState(int(rec["tick"]), np.array(rec["poses"], float), np.array(rec["odom"], float)))
        except (ValueError, KeyError, TypeError):
            continue
    return list(out)


class StateJournal:
    """Appends each tick's starting state, line-buffered (one ``write`` per tick)."""

    def __init__(self, path: str | Path) -> None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        self._f: IO[str] = open(path, "a", buffering=1, encoding="utf-8")

    def write(self, s: WorldState) -> None:
        self._f.write(_line(s))

    def close(self) -> None:
        self._f.close()
